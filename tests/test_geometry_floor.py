"""Floor projection of box bottoms: exactness, distortion, covariance, rejections, robot mount."""

from __future__ import annotations

import cv2
import numpy as np

from pdnav_core.geometry import CameraModel, Calibration, FloorNoise, look_at, planar_pose, project_boxes
from pdnav_core.tracking.synthetic import ceiling_camera, render_boxes, robot_camera


def test_bottom_middle_lands_on_the_person():
    cal = ceiling_camera((0.0, -5.0, 3.0), (0.0, 3.0, 0.0))
    truth = np.array([[0.0, 2.0], [-1.5, 4.0], [2.0, 6.0]])
    boxes, seen = render_boxes(cal, cal.pose, truth, np.full(3, 1.8))
    assert seen.all()
    fp = project_boxes(cal.camera, cal.pose, boxes[:, :4])
    assert fp.valid.all()
    np.testing.assert_allclose(fp.xy, truth, atol=1e-9)


def test_distortion_is_removed():
    cam = CameraModel(fx=450, fy=450, cx=320, cy=240, width=640, height=480, distortion=np.array([-0.25, 0.08, 0.001, -0.001, 0.0]))
    pose = look_at((0.0, -4.0, 2.5), (0.0, 3.0, 0.0))
    truth = np.array([[1.5, 1.0], [-2.0, 2.5], [0.2, 5.0]])
    cam_pts = pose.inverse().apply(np.column_stack([truth, np.zeros(3)]))
    pix, _ = cv2.projectPoints(cam_pts, np.zeros(3), np.zeros(3), cam.matrix, cam.distortion)
    pix = pix.reshape(-1, 2)
    boxes = np.column_stack([pix[:, 0] - 20, pix[:, 1] - 100, np.full(3, 40.0), np.full(3, 100.0)])
    fp = project_boxes(cam, pose, boxes)
    np.testing.assert_allclose(fp.xy, truth, atol=1e-4)


def test_covariance_matches_monte_carlo_and_grows_with_box():
    cal = ceiling_camera((0.0, -5.0, 3.0), (0.0, 3.0, 0.0))
    box = np.array([[300.0, 150.0, 60.0, 150.0]])
    noise = FloorNoise(pixel_sigma=2.0, width_frac=0.05, height_frac=0.03)
    fp = project_boxes(cal.camera, cal.pose, box, noise)
    rng = np.random.default_rng(0)
    n = 4000
    su = np.sqrt(noise.pixel_sigma**2 + (noise.width_frac * 60) ** 2)
    sv = np.sqrt(noise.pixel_sigma**2 + (noise.height_frac * 150) ** 2)
    jitter = np.repeat(box, n, axis=0)
    jitter[:, 0] += rng.normal(0, su, n)  # moves the bottom-middle u
    jitter[:, 1] += rng.normal(0, sv, n)  # moves the bottom edge v
    samples = project_boxes(cal.camera, cal.pose, jitter, noise).xy
    emp = np.cov(samples.T)
    np.testing.assert_allclose(np.diag(fp.cov[0]), np.diag(emp), rtol=0.12)
    taller = project_boxes(cal.camera, cal.pose, np.array([[300.0, 50.0, 100.0, 250.0]]), noise)
    assert np.linalg.det(taller.cov[0]) > 0
    # same foot pixel, taller box -> larger pixel noise -> larger floor covariance
    assert taller.cov[0, 1, 1] > fp.cov[0, 1, 1]


def test_rays_missing_the_floor_are_rejected():
    cal = ceiling_camera((0.0, -5.0, 3.0), (0.0, 3.0, 0.0))
    # foot pixel near the top of the image: above the horizon for this tilt? use a camera looking up instead
    up = Calibration(cal.camera, "static", look_at((0.0, 0.0, 1.5), (0.0, 5.0, 4.0)))
    boxes = np.array([[300.0, 100.0, 40.0, 100.0], [300.0, 380.0, 40.0, 100.0]])
    fp = project_boxes(up.camera, up.pose, boxes)
    assert not fp.valid[0] and np.all(np.isnan(fp.xy[0])) and np.all(np.isnan(fp.cov[0]))
    far = project_boxes(cal.camera, cal.pose, boxes, FloorNoise(max_range=2.0))
    assert not far.valid.any()  # hits the floor, but farther than max_range


def test_robot_mount_follows_the_robot_pose():
    cal = robot_camera(height=1.0, pitch_down=0.2)
    robot = planar_pose((2.0, 1.0, np.pi / 2))  # at (2, 1), facing +y
    world_from_cam = cal.world_from_camera(robot)
    truth = np.array([[2.0, 5.0], [1.0, 4.0]])  # 4 m and 3 m ahead of the robot
    boxes, seen = render_boxes(cal, world_from_cam, truth, np.full(2, 1.7))
    assert seen.all()
    fp = project_boxes(cal.camera, world_from_cam, boxes[:, :4])
    np.testing.assert_allclose(fp.xy, truth, atol=1e-9)


def test_foot_pixels_place_people_in_static_and_robot_cameras():
    from pdnav_core.geometry import foot_pixels

    truth = np.array([[2.0, 5.0], [1.0, 4.0], [2.0, -20.0]])  # the third stands behind the robot
    cal = robot_camera(height=1.0, pitch_down=0.2)
    pose = (2.0, 1.0, np.pi / 2)
    boxes, _ = render_boxes(cal, cal.world_from_camera(planar_pose(pose)), truth[:2], np.full(2, 1.7))
    feet = foot_pixels(cal, [7, 8, 9], truth, pose)
    assert list(feet) == [7, 8]
    np.testing.assert_allclose([feet[7], feet[8]], boxes[:, :2] + boxes[:, 2:4] * [0.5, 1.0], atol=1e-6)
    assert foot_pixels(cal, [7], truth[:1]) == {}  # a robot camera without the robot's pose places nobody
    static = Calibration(cal.camera, "static", cal.world_from_camera(planar_pose(pose)))
    same = foot_pixels(static, [7, 8, 9], truth)
    assert list(same) == [7, 8]
    np.testing.assert_allclose([same[7], same[8]], [feet[7], feet[8]], atol=1e-9)
