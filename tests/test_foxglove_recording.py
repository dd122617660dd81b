"""Foxglove recordings: ``pdnav record --profile foxglove`` on a live router and ``pdnav convert`` of a pdnav
recording, read back with the ``mcap`` reader and every channel's own schema (protobuf FileDescriptorSet or JSON):
the same topics and content as the live server, each message at its receive time."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from foxglove_samples import CALIBRATION, MAP, T, TOPICS, TRACKS, check_decoded, messages
from pdnav.cli.main import main
from pdnav_core.foxglove.bridge import TF_TOPIC, FoxgloveBridge, scene_files
from pdnav_core.foxglove.decode import schema_decoder
from pdnav_core.foxglove.sink import FoxgloveRecordingWriter
from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.geometry.floor import foot_pixels
from pdnav_core.paths import PACKAGE_DIR
from pdnav_core.recording import RecordingWriter
from pdnav_core.schema import Detections, Keys, LimitError, SchemaError, Tracks
from services.common import free_port, open_router

KEYS = Keys(site="fxrec")


def read_back(path: Path) -> list[tuple[str, int, Any]]:
    """Every message of a Foxglove recording as (topic, log time ns, decoded with its channel's schema)."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            decode = schema_decoder(schema.name, schema.encoding, bytes(schema.data))
            out.append((channel.topic, message.log_time, decode(message.data)))
    return out


def newest(messages_: list[tuple[str, int, Any]]) -> dict[str, Any]:
    return {topic: msg for topic, _t, msg in messages_}


def check_camera_frame(messages_: list[tuple[str, int, Any]]) -> None:
    """A /tf message places cam0 under map where its calibration says."""
    cal = load_calibrations(CALIBRATION)["cam0"]
    tfs = [tf for topic, _t, m in messages_ if topic == TF_TOPIC for tf in m.transforms if tf.child_frame_id == "cam0"]
    assert tfs and tfs[0].parent_frame_id == "map"
    tr, q = tfs[0].translation, tfs[0].rotation
    np.testing.assert_allclose([tr.x, tr.y, tr.z], cal.pose.translation)
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), cal.pose.rotation, atol=1e-9)


def test_writer_output_reads_back_with_the_schemas_own_decoders(tmp_path):
    out = tmp_path / "fox.mcap"
    with FoxgloveRecordingWriter(out, KEYS.root, *scene_files(None, str(MAP))) as writer:
        for i, (key, payload) in enumerate(messages(KEYS)):
            writer.write(key, payload, T + 0.01 * i)
    got = read_back(out)
    assert {topic for topic, _t, _m in got} == set(TOPICS)
    check_decoded(newest(got), KEYS)
    check_camera_frame(got)
    with open(out, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert reader.get_header().library.startswith("foxglove")
    assert meta["pdnav"]["root"] == KEYS.root and meta["pdnav"]["profile"] == "foxglove"


def test_convert_keeps_every_message_at_its_recorded_time(tmp_path):
    source, out = tmp_path / "pdnav.mcap", tmp_path / "fox.mcap"
    with RecordingWriter(source, KEYS.root) as writer:
        for i, (key, payload) in enumerate(messages(KEYS)):
            writer.write(key, payload, T + 0.01 * i)
    assert main(["convert", str(source), "--out", str(out), "--map", str(MAP)]) == 0
    got = read_back(out)
    check_decoded(newest(got), KEYS)
    check_camera_frame(got)
    first = {topic: t for topic, t, _m in reversed(got)}
    assert first["/pdnav/cam0/image"] == round((T + 0.01) * 1e9)  # the frame was the second sample
    assert all(round(T * 1e9) <= t <= round((T + 0.06) * 1e9) for _topic, t, _m in got)


def test_convert_refuses_a_damaged_recording_before_writing(tmp_path, capsys):
    source, out = tmp_path / "bad.mcap", tmp_path / "fox.mcap"
    source.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 40)
    assert main(["convert", str(source), "--out", str(out)]) == 2
    assert str(source) in capsys.readouterr().err and not out.exists()


def test_record_profile_foxglove_on_a_live_router(tmp_path, capsys):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    out = tmp_path / "live.mcap"
    stop = threading.Event()

    def publish() -> None:
        pubs = {key: router.declare_publisher(key) for key, _ in messages(KEYS)}
        while not stop.wait(0.2):
            for key, payload in messages(KEYS):
                pubs[key].put(payload)

    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    try:
        assert main(["record", str(out), "--profile", "foxglove", "--map", str(MAP), "--duration", "3",
                     "--zenoh-mode", "client", "--connect", endpoint, "--site", KEYS.site, "--instance", "r0"]) == 0
    finally:
        stop.set()
        publisher.join()
        router.close()
    got = read_back(out)
    assert set(TOPICS) <= {topic for topic, _t, _m in got}
    check_decoded(newest([m for m in got if not _recorder_stats(m)]), KEYS)
    check_camera_frame(got)
    assert "recorded" in capsys.readouterr().out


def _recorder_stats(message: tuple[str, int, Any]) -> bool:
    """The recorder's own stats (also on /pdnav/stats), which the samples' check does not expect last."""
    return message[0] == "/pdnav/stats" and message[2]["service"] == "recorder"


@pytest.mark.parametrize("args", [["--profile", "foxglove", "--encoding", "json"], ["--map", str(MAP)]])
def test_record_refuses_options_of_the_other_profile(tmp_path, args, capsys):
    assert main(["record", str(tmp_path / "x.mcap"), *args]) == 2
    assert "profile" in capsys.readouterr().err


def test_bridge_refuses_bad_input_naming_it():
    bridge = FoxgloveBridge(KEYS, max_cameras=1)
    with pytest.raises(SchemaError, match="not a pdnav key"):
        bridge.on_sample("elsewhere/tracks", messages(KEYS)[3][1], T)
    with pytest.raises(SchemaError):
        bridge.on_sample(KEYS.tracks, b"\x93garbage", T)
    frame = messages(KEYS)[1][1]
    bridge.on_sample(KEYS.cam("cam0", "frame"), frame, T)
    with pytest.raises(LimitError, match="too_many_cameras|already 1 cameras"):
        bridge.on_sample(KEYS.cam("cam1", "frame"), frame.replace(b"cam0", b"cam1"), T)
    with pytest.raises(SchemaError, match="camera"):
        bridge.on_sample(KEYS.cam("cam1", "frame"), frame, T)  # the key names another camera than the message


def test_people_who_leave_are_deleted_from_the_scene():
    bridge = FoxgloveBridge(KEYS)
    tracks = [p for k, p in messages(KEYS) if k == KEYS.tracks][0]
    bridge.on_sample(KEYS.tracks, tracks, T)
    empty = Tracks(T + 1, "cam0", 6, []).encode()
    ((topic, update),) = [o for o in bridge.on_sample(KEYS.tracks, empty, T + 1) if o[0] == "/pdnav/people"]
    decoded = schema_decoder("foxglove.SceneUpdate", "protobuf", bytes(type(update).get_schema().data))(update.encode())
    assert sorted(d.id for d in decoded.deletions) == ["person/11", "person/3"] and not decoded.entities


def test_layout_opens_every_topic_the_bridge_sends():
    layout = json.loads((PACKAGE_DIR.parent / "deploy" / "foxglove_layout.json").read_text())
    panels = layout["configById"]

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    image = panels["Image!pdnav-cam0"]["imageMode"]
    shown = {image["imageTopic"], image["calibrationTopic"], *image["annotations"], *panels["3D!pdnav-scene"]["topics"],
             panels["RawMessages!pdnav-stats"]["topicPath"]}
    shown |= {p["value"].split("{")[0] for p in panels["Plot!pdnav-rates"]["paths"]}
    assert shown == set(TOPICS) - {TF_TOPIC}  # the 3D panel reads /tf by itself


def test_a_box_at_a_tracks_feet_is_labelled_with_its_id():
    cal = load_calibrations(CALIBRATION)["cam0"]
    feet = foot_pixels(cal, [t.id for t in TRACKS], np.array([[t.x, t.y] for t in TRACKS]))
    assert 3 in feet
    u, v = feet[3]
    w, h = 30.0, 80.0
    boxes = np.array([[u + 1 - w / 2, v + 1 - h, w, h, 40.0], [5.0, 5.0, 20.0, 50.0, 9.0]])  # 1-based box corners
    bridge = FoxgloveBridge(KEYS)
    sample = dict(messages(KEYS))
    bridge.on_sample(KEYS.cam("cam0", "info"), sample[KEYS.cam("cam0", "info")], T)
    bridge.on_sample(KEYS.tracks, sample[KEYS.tracks], T)
    det = Detections("cam0", 5, T, 640, 480, boxes).encode()
    ((_topic, ann),) = [o for o in bridge.on_sample(KEYS.cam("cam0", "detections"), det, T) if "annotations" in o[0]]
    decoded = schema_decoder("foxglove.ImageAnnotations", "protobuf", bytes(type(ann).get_schema().data))(ann.encode())
    assert [t.text for t in decoded.texts] == ["#3 40.0", "9.0"]
    assert (decoded.circles[0].position.x, decoded.circles[0].position.y) == pytest.approx((u + 0.5, v + 0.5))


def test_proposals_and_goals_give_nothing_and_unknown_camera_kinds_are_refused():
    bridge = FoxgloveBridge(KEYS)
    bridge.repeat(T)  # nothing due afterwards within REPEAT_S
    assert bridge.on_sample(KEYS.cam("cam0", "proposals"), b"", T) == []
    assert bridge.on_sample(KEYS.goal, b"", T) == []
    with pytest.raises(SchemaError, match="camera key"):
        bridge.on_sample(f"{KEYS.root}/cam/cam0/goal", b"", T)
