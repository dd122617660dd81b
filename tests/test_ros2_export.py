"""``pdnav export ros2``: a pdnav recording as a ROS 2 bag, read back with ``rosbags``' reader and deserialised with
the message definitions stored in the bag itself (as a ROS 2 tool reads it): every message has the recorded
content, its header the wire stamp, and the bag the receive time."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from foxglove_samples import CALIBRATION, T, TRACKS, WAYPOINTS, messages
from pdnav.cli.main import main
from pdnav_core.foxglove.sink import FoxgloveRecordingWriter
from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.recording import RecordingWriter
from pdnav_core.schema import Frame, Keys, RobotPose, Tracks

KEYS = Keys(site="ros")
LATER = TRACKS[:1]
"""The second tracks message keeps only the first person: the markers must forget the second."""


def record(path) -> list[tuple[str, bytes, float]]:
    samples = [(key, payload, T + 0.01 * i) for i, (key, payload) in enumerate(messages(KEYS))]
    samples.append((KEYS.tracks, Tracks(T + 1, "cam0", 6, LATER).encode(), T + 1.05))
    samples.append((KEYS.pose, RobotPose(T + 1, 2.5, 1.2, -0.25).encode(), T + 1.06))
    with RecordingWriter(path, KEYS.root) as writer:
        for key, payload, t in samples:
            writer.write(key, payload, t)
    return samples


def read_bag(path) -> tuple[dict[str, list[tuple[int, object]]], dict[str, object]]:
    """Every message per topic as (bag time ns, message), deserialised with the bag's own definitions; and the
    connections by topic."""
    store = get_typestore(Stores.EMPTY)
    out: dict[str, list[tuple[int, object]]] = {}
    with Reader(path) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        conns = {c.topic: c for c in reader.connections}
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, store.deserialize_cdr(raw, conn.msgtype)))
    return out, conns


def stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_every_message_deserialises_to_the_recorded_content(tmp_path):
    source, bag = tmp_path / "rec.mcap", tmp_path / "bag"
    samples = record(source)
    assert main(["export", "ros2", str(source), "--out", str(bag)]) == 0
    got, conns = read_bag(bag)
    assert {c.msgtype for c in conns.values()} == {
        "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo", "people_msgs/msg/People",
        "visualization_msgs/msg/MarkerArray", "nav_msgs/msg/Path", "geometry_msgs/msg/PoseStamped",
        "tf2_msgs/msg/TFMessage"}
    assert (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap"))

    ((t, image),) = got["/pdnav/cam0/image/compressed"]
    frame = Frame.decode(samples[1][1])
    assert t == round(samples[1][2] * 1e9) and image.format == "jpeg" and image.header.frame_id == "cam0"
    assert bytes(image.data) == frame.data and stamp(image.header) == pytest.approx(T)

    cal = load_calibrations(CALIBRATION)["cam0"]
    ((_t, info),) = got["/pdnav/cam0/camera_info"]
    assert (info.width, info.height) == (cal.camera.width, cal.camera.height)
    np.testing.assert_allclose(info.k, [cal.camera.fx, 0, cal.camera.cx, 0, cal.camera.fy, cal.camera.cy, 0, 0, 1])
    ((_t, static),) = got["/tf_static"]
    (tf,) = static.transforms
    assert (tf.header.frame_id, tf.child_frame_id) == ("map", "cam0")
    q = tf.transform.rotation
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), cal.pose.rotation, atol=1e-9)
    np.testing.assert_allclose([tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z],
                               cal.pose.translation)
    assert conns["/tf_static"].ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL

    (_t0, first), (_t1, second) = got["/pdnav/people"]
    assert first.header.frame_id == "map" and stamp(first.header) == pytest.approx(T)
    for person, track in zip(first.people, TRACKS):
        assert person.name == str(track.id)
        assert (person.position.x, person.position.y, person.velocity.x, person.velocity.y) == pytest.approx(
            (track.x, track.y, track.vx, track.vy))
        tags = dict(zip(person.tagnames, person.tags))
        assert [float(tags[k]) for k in ("cov_xx", "cov_xy", "cov_yy")] == [track.cov[0, 0], track.cov[0, 1],
                                                                            track.cov[1, 1]]
    assert [p.name for p in second.people] == [str(t.id) for t in LATER]

    (_t0, markers), (_t1, later) = got["/pdnav/people/markers"]
    assert markers.markers[0].action == 3  # DELETEALL first: people who left disappear
    cylinders = [m for m in markers.markers if m.ns == "people"]
    assert [(m.id, m.type, m.pose.position.x, m.pose.position.y) for m in cylinders] == [
        (t.id, 3, pytest.approx(t.x), pytest.approx(t.y)) for t in TRACKS]
    assert sorted({m.id for m in later.markers if m.ns}) == [t.id for t in LATER]

    ((_t, path),) = got["/pdnav/plan"]
    assert path.header.frame_id == "map"
    np.testing.assert_allclose([[p.pose.position.x, p.pose.position.y] for p in path.poses], WAYPOINTS)

    poses = got["/pdnav/robot_pose"]
    assert [(p.pose.position.x, p.pose.position.y) for _t, p in poses] == [(2.0, 1.0), (2.5, 1.2)]
    q = poses[1][1].pose.orientation
    assert 2 * np.arctan2(q.z, q.w) == pytest.approx(-0.25)
    robot_tf = [m.transforms[0] for _t, m in got["/tf"]]
    assert [(r.header.frame_id, r.child_frame_id) for r in robot_tf] == [("map", "base_link")] * 2
    assert [t for t, _m in got["/tf"]] == [round(samples[4][2] * 1e9), round(T * 1e9 + 1.06e9)]


def test_export_refuses_an_existing_folder_and_a_foxglove_recording(tmp_path, capsys):
    source = tmp_path / "rec.mcap"
    record(source)
    (tmp_path / "bag").mkdir()
    assert main(["export", "ros2", str(source), "--out", str(tmp_path / "bag")]) == 2
    assert "exists already" in capsys.readouterr().err
    fox = tmp_path / "fox.mcap"
    with FoxgloveRecordingWriter(fox, KEYS.root) as writer:
        for key, payload in messages(KEYS):
            writer.write(key, payload, T)
    assert main(["export", "ros2", str(fox), "--out", str(tmp_path / "bag2")]) == 2
    err = capsys.readouterr().err
    assert str(fox) in err and "not a pdnav recording" in err and not (tmp_path / "bag2").exists()
