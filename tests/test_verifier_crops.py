"""Crop geometry of the verifier: padded ACF window, border replication, resizing, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdnav_core.errors import InputError
from pdnav_core.verifier.crops import DEFAULT_CONTEXT, crop_proposals, crop_windows, proposal_windows


def test_acf_box_maps_to_its_padded_128x64_window() -> None:
    # A 41x100 toolbox box (1-based x=11, y=21) sits centred in a 64x128 window.
    win = proposal_windows(np.array([[11.0, 21.0, 41.0, 100.0, 55.0]]))
    cx, cy = 10.0 + 20.5, 20.0 + 50.0  # 0-based centre
    assert np.allclose(win[0], [cx - 32.0, cy - 64.0, 64.0, 128.0])
    assert DEFAULT_CONTEXT == (1.28, 64.0 / 41.0)


def test_crop_inside_equals_plain_resize() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (200, 300, 3), dtype=np.uint8)
    out = crop_windows(img, np.array([[40.0, 30.0, 64.0, 128.0]]), 64)
    ref = cv2.resize(img[30:158, 40:104], (64, 64), interpolation=cv2.INTER_AREA)
    assert out.shape == (1, 64, 64, 3) and out.dtype == np.uint8
    assert np.array_equal(out[0], ref)


def test_windows_partly_outside_are_padded_by_replicating_the_border() -> None:
    img = np.zeros((100, 100, 3), np.uint8)
    img[:, 0] = (255, 0, 0)  # red left column
    img[0, :] = (0, 255, 0)  # green top row
    img[0, 0] = (0, 0, 255)
    # 64x64 window hanging 32 px off the left edge, rows inside: the left half must be the red column replicated.
    left = crop_windows(img, np.array([[-32.0, 20.0, 64.0, 64.0]]), 64)[0]
    assert np.all(left[:, :31] == (255, 0, 0))
    assert np.all(left[:, 34:] == 0)
    # Off the top: the green row replicated; off the corner: the corner pixel.
    top = crop_windows(img, np.array([[20.0, -32.0, 64.0, 64.0]]), 64)[0]
    assert np.all(top[:31] == (0, 255, 0))
    corner = crop_windows(img, np.array([[-40.0, -40.0, 32.0, 32.0]]), 64)[0]
    assert np.all(corner == (0, 0, 255))
    # Wholly past the bottom-right: replicated last pixel, no exception.
    far = crop_windows(img, np.array([[150.0, 150.0, 40.0, 80.0]]), 64)[0]
    assert np.all(far == img[-1, -1])


def test_crop_proposals_batch_and_fractional_boxes() -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    boxes = np.array([[100.3, 50.7, 41.2, 100.5, 60.0], [600.0, 400.0, 82.0, 200.0, 10.0], [1, 1, 5, 12, 0]])
    out = crop_proposals(img, boxes)
    assert out.shape == (3, 64, 64, 3)


@pytest.mark.parametrize("bad", [np.array([[np.nan, 0, 10, 10]]), np.array([[0, 0, 0, 10]]), np.array([[0, 0, -3, 10]])])
def test_bad_windows_raise(bad: np.ndarray) -> None:
    with pytest.raises(InputError):
        crop_windows(np.zeros((10, 10, 3), np.uint8), bad)


def test_bad_images_raise() -> None:
    with pytest.raises(InputError, match="HxWx3 uint8"):
        crop_windows(np.zeros((10, 10), np.uint8), np.array([[0, 0, 5, 5]]))
    with pytest.raises(InputError, match="HxWx3 uint8"):
        crop_windows(np.zeros((10, 10, 3), np.float32), np.array([[0, 0, 5, 5]]))
    with pytest.raises(InputError, match=r"\(n, >=4\)"):
        proposal_windows(np.zeros(4))


@pytest.mark.parametrize("height", [100, 200, 300, 400])
def test_large_windows_match_area_resampling(height: int) -> None:
    # The halving pyramid + bilinear read stays within a few grey levels of one INTER_AREA resize.
    rng = np.random.default_rng(2)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 2.0)
    out = crop_windows(img, np.array([[100.0, 30.0, height / 2, float(height)]]), 64)[0].astype(float)
    ref = cv2.resize(img[30:30 + height, 100:100 + height // 2], (64, 64), interpolation=cv2.INTER_AREA)
    assert np.abs(out - ref).mean() < 2.0


@pytest.mark.parametrize("axis", [0, 1])
def test_shrinking_does_not_alias(axis: int) -> None:
    # One-pixel stripes shrunk ~5x must come out flat grey (a plain bilinear resize returns stripes).
    img = np.zeros((480, 640, 3), np.uint8)
    if axis == 0:
        img[::2] = 255
    else:
        img[:, ::2] = 255
    out = crop_windows(img, np.array([[10.0, 10.0, 150.0, 300.0]]), 64)[0]
    assert out.std() < 1.0 and abs(float(out.mean()) - 127.5) < 1.0


def test_bench_baseline_crops_agree_with_the_verifier_crops() -> None:
    from pdnav_core.bench.verifier import area_resize_crops, random_proposals

    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 2.0)
    boxes = random_proposals(20, 640, 480, rng)
    diff = np.abs(crop_proposals(img, boxes).astype(float) - area_resize_crops(img, boxes).astype(float))
    assert diff.mean() < 3.0
