"""What the Foxglove tests publish (one of each wire message a Foxglove view shows) and the check that what came
out, decoded with the channels' own schemas, matches it: the live server's test and the recordings' share them."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from pdnav_core.foxglove import bridge
from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.schema import CameraInfo, Detections, Frame, Keys, Plan, RobotPose, ServiceStats, Track, Tracks
from pdnav.pipeline import DEMO_DIR

CALIBRATION = DEMO_DIR / "tud_stadtmitte_calibration.yaml"
MAP = DEMO_DIR / "tud_stadtmitte_map.yaml"
T = 1_700_000_000.0
BOXES = np.array([[101.0, 51.0, 40.0, 100.0, 31.5], [301.0, 81.0, 50.0, 120.0, 12.25]])
TRACKS = [Track(3, 6.0, 3.0, 0.8, -0.4, np.array([[0.09, 0.01], [0.01, 0.04]])),
          Track(11, 9.5, 5.5, 0.0, 0.0, np.diag([0.25, 0.16]))]
WAYPOINTS = np.array([[2.0, 1.0], [6.5, 4.0], [12.0, 8.0], [18.0, 12.0]])


def messages(keys: Keys) -> list[tuple[str, bytes]]:
    cal = load_calibrations(CALIBRATION)["cam0"]
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[100:200, 100:300] = (200, 120, 40)
    return [
        (keys.cam("cam0", "info"), CameraInfo.from_calibration("cam0", T, cal).encode()),
        (keys.cam("cam0", "frame"), Frame.from_rgb("cam0", 5, T, rgb).encode()),
        (keys.cam("cam0", "detections"), Detections("cam0", 5, T, 640, 480, BOXES).encode()),
        (keys.tracks, Tracks(T, "cam0", 5, TRACKS).encode()),
        (keys.pose, RobotPose(T, 2.0, 1.0, 0.5).encode()),
        (keys.plan, Plan(T, T, "ok", WAYPOINTS, 21.5, "goal changed", WAYPOINTS[-1:]).encode()),
        (keys.stats("tracker", "t0"), ServiceStats("tracker", "t0", T, 3.0, {"received": 9}, {"received": 3.0},
                                                   {}, {}).encode()),
    ]


TOPICS = [bridge.image_topic("cam0"), bridge.annotations_topic("cam0"), bridge.calibration_topic("cam0"),
          bridge.PEOPLE_TOPIC, bridge.ROBOT_TOPIC, bridge.PLAN_TOPIC, bridge.TF_TOPIC, bridge.MAP_TOPIC,
          bridge.STATS_TOPIC]
"""Every topic the samples make, the map included (given a floor map)."""


def check_decoded(decoded: dict[str, Any], keys: Keys) -> None:
    """The newest message of every topic, decoded, shows what ``messages`` published."""
    image = decoded[bridge.image_topic("cam0")]
    assert image.format == "jpeg" and image.frame_id == "cam0"
    assert bytes(image.data) == Frame.decode(messages(keys)[1][1]).data  # the wire's JPEG, not re-encoded

    ann = decoded[bridge.annotations_topic("cam0")]
    assert len(ann.points) == len(BOXES)
    for outline, (x, y, w, h, _s) in zip(ann.points, BOXES):
        xy = np.array([[p.x, p.y] for p in outline.points])
        np.testing.assert_allclose(xy, [[x - 0.5, y - 0.5], [x + w - 0.5, y - 0.5], [x + w - 0.5, y + h - 0.5],
                                        [x - 0.5, y + h - 0.5]])
    assert [t.text.split()[-1] for t in ann.texts] == ["31.5", "12.2"]
    np.testing.assert_allclose([[c.position.x, c.position.y] for c in ann.circles],
                               BOXES[:, :2] + [[w / 2 - 0.5, h - 0.5] for w, h in BOXES[:, 2:4]])

    people = decoded[bridge.PEOPLE_TOPIC]
    assert sorted(e.id for e in people.entities) == ["person/11", "person/3"]
    for entity, track in zip(sorted(people.entities, key=lambda e: int(e.id.split("/")[1])), TRACKS):
        assert entity.frame_id == "map" and entity.texts[0].text == str(track.id)
        pos = entity.cylinders[0].pose.position
        assert (pos.x, pos.y) == pytest.approx((track.x, track.y))
        assert len(entity.arrows) == (1 if track.vx or track.vy else 0)
        ring = np.array([[p.x, p.y] for p in entity.lines[0].points]) - [track.x, track.y]
        r2 = np.einsum("ni,ij,nj->n", ring, np.linalg.inv(track.cov), ring)  # Mahalanobis^2 on the 2-sigma ring
        np.testing.assert_allclose(r2, 4.0, rtol=1e-5)

    path = decoded[bridge.PLAN_TOPIC].entities[0]
    np.testing.assert_allclose([[p.x, p.y] for p in path.lines[0].points], WAYPOINTS)
    assert {kv.key: kv.value for kv in path.metadata}["status"] == "ok"

    robot = decoded[bridge.ROBOT_TOPIC].entities[0].cubes[0].pose.position
    assert (robot.x, robot.y) == pytest.approx((2.0, 1.0))
    frames = {(tf.parent_frame_id, tf.child_frame_id) for tf in decoded[bridge.TF_TOPIC].transforms}
    assert ("map", "base_link") in frames
    grid = decoded[bridge.MAP_TOPIC]
    assert grid.column_count > 0 and len(grid.data) % grid.column_count == 0
    assert decoded[bridge.STATS_TOPIC]["service"] == "tracker"
    cam = load_calibrations(CALIBRATION)["cam0"].camera
    calib = decoded[bridge.calibration_topic("cam0")]
    assert (calib.frame_id, calib.width, calib.height, calib.distortion_model) == ("cam0", 640, 480, "plumb_bob")
    np.testing.assert_allclose(calib.K, [cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1])
