"""ACF pyramid, cascade, NMS and acfDetect: parity with the toolbox references, plus unit tests.

Parity against ``exact/`` (both the numpy reference and the numba fast path): pyramid scales, every pyramid level
(all levels where the reference has them, the first level for every image), every raw pre-NMS window and every
final box, all bit-equal. Against ``sse/`` (the original approximate-reciprocal numerics): every sse box matched
by one of ours at IoU >= 0.9 with |score difference| <= 4.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import AcfDetector, bb_nms, load_toolbox_model
from pdnav_core.acf.options import NmsOptions
from acf_reference import REFERENCE_PARTS, TOOLBOX_MODEL_PARTS, reference_cases

PATHS = [False, True]
PATH_IDS = ["exact", "fast"]


@pytest.fixture(scope="module")
def ref_root(shared):
    return require_path(shared.joinpath(*REFERENCE_PARTS))


@pytest.fixture(scope="module")
def model(shared):
    return load_toolbox_model(require_path(shared.joinpath(*TOOLBOX_MODEL_PARTS)))


@pytest.fixture(scope="module")
def results(ref_root, model):
    """Lazily computed (pyramid, raw, detections) per (path, image name), shared by the parity tests."""
    cache: dict = {}
    detectors = {f: AcfDetector(model, fast=f) for f in PATHS}
    cases = {c.name: c for c in reference_cases(ref_root, "exact")}

    def get(fast: bool, name: str):
        key = (fast, name)
        if key not in cache:
            det, image = detectors[fast], cases[name].image()
            pyr = det.pyramid(image) if cases[name].ok else None
            cache[key] = (pyr, det.detect_raw(image), det.detect(image))
        return cache[key]

    return get


def names(ref_root, variant="exact"):
    return [c.name for c in reference_cases(ref_root, variant)]


def iou(a: np.ndarray, b: np.ndarray) -> float:
    iw = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0])
    ih = min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


@pytest.mark.parametrize("fast", PATHS, ids=PATH_IDS)
def test_pyramid_bit_equal_to_exact(ref_root, results, fast):
    checked_full = 0
    for case in reference_cases(ref_root, "exact"):
        summary = case.summary()
        pyr, _, _ = results(fast, case.name)
        if not case.ok:
            assert summary["nScales"] == 0 or "error" in summary["status"]
            continue
        assert pyr.n_scales == summary["nScales"], case.name
        assert np.array_equal(pyr.scales, np.array(summary["scales"])), case.name
        assert np.array_equal(pyr.scaleshw, np.array(summary["scaleshw"]).reshape(-1, 2)), case.name
        assert [list(pyr.level_hwc(i).shape) for i in range(pyr.n_scales)] == summary["channel_shapes_hwc"]
        np.testing.assert_array_equal(pyr.level_hwc(0), case.chns_scale1(), err_msg=case.name)
        levels = case.pyramid_all()
        if levels is not None:
            checked_full += 1
            assert len(levels) == pyr.n_scales
            for i, ref in enumerate(levels):
                np.testing.assert_array_equal(pyr.level_hwc(i), ref, err_msg=f"{case.name} level {i + 1}")
    assert checked_full == 3


@pytest.mark.parametrize("fast", PATHS, ids=PATH_IDS)
def test_raw_windows_and_detections_equal_exact(ref_root, results, fast):
    for case in reference_cases(ref_root, "exact"):
        _, raw, dets = results(fast, case.name)
        ref_raw, ref_dets = case.raw(), case.detections()
        assert raw.shape == ref_raw.shape, case.name
        np.testing.assert_array_equal(raw, ref_raw, err_msg=case.name)
        assert dets.shape == ref_dets.shape, case.name
        np.testing.assert_array_equal(dets[:, :4], ref_dets[:, :4], err_msg=case.name)
        assert np.all(np.abs(dets[:, 4] - ref_dets[:, 4]) <= 1e-3), case.name


def best_match(box: np.ndarray, cands: np.ndarray, used: np.ndarray | None = None) -> tuple[float, int]:
    """Best IoU among candidates within |score difference| <= 4 (and not yet used), with its index."""
    best = (0.0, -1)
    for j, d in enumerate(cands):
        if (used is None or not used[j]) and abs(d[4] - box[4]) <= 4:
            best = max(best, (iou(box, d), j))
    return best


@pytest.mark.parametrize("fast", PATHS, ids=PATH_IDS)
def test_detections_match_sse_within_tolerance(ref_root, results, fast):
    """Every sse final box has a partner among our final boxes at IoU >= 0.9 with |dscore| <= 4.

    Exception, inherited from the exact build we reproduce bit for bit: in the crowded mosaic the approximate
    reciprocals make NMS keep a neighbouring window for 3 people (the reference README says so). For those
    boxes, and only where the exact reference itself has no partner, the partner is searched among our
    pre-NMS windows (the window is there; NMS chose its neighbour).
    """
    exact = {c.name: c for c in reference_cases(ref_root, "exact")}
    n_boxes, fallbacks = 0, []
    for case in reference_cases(ref_root, "sse"):
        _, raw, dets = results(fast, case.name)
        used = np.zeros(dets.shape[0], bool)
        for box in case.detections():
            n_boxes += 1
            score, j = best_match(box, dets, used)
            if score >= 0.9:
                used[j] = True
                continue
            assert best_match(box, exact[case.name].detections())[0] < 0.9, f"{case.name}: {box} unmatched"
            assert best_match(box, raw[:, 1:])[0] >= 0.9, f"{case.name}: {box} has no pre-NMS partner"
            fallbacks.append(case.name)
    assert n_boxes > 40
    assert fallbacks == ["inria_mosaic_640x480"] * 3


def test_image_smaller_than_model_gives_no_boxes(model):
    det = AcfDetector(model)
    gray33 = np.random.default_rng(0).integers(0, 256, (33, 33), np.uint8)
    assert det.detect(gray33).shape == (0, 5)  # the toolbox raises an index error here
    assert det.detect_raw(gray33).shape == (0, 6)
    assert det.pyramid(gray33).n_scales == 0


def test_general_tree_walk_equals_depth2_specialisation(ref_root, model, results):
    case = next(c for c in reference_cases(ref_root, "exact") if c.name.startswith("tud_000057"))
    general = replace(model, tree_depth=0)
    np.testing.assert_array_equal(AcfDetector(general).detect_raw(case.image()), results(True, case.name)[1])


def test_one_octave_up_finds_half_size_people(ref_root, model, results):
    case = next(c for c in reference_cases(ref_root, "exact") if c.name.startswith("tud_000015"))
    up = replace(model, opts=replace(model.opts, pyramid=replace(model.opts.pyramid, n_oct_up=1)))
    det = AcfDetector(up)
    pyr = det.pyramid(case.image())
    assert pyr.n_scales == 27 and pyr.scales[0] == 2.0 and pyr.level_hwc(0).shape == (248, 326, 10)
    base = results(True, case.name)[0]
    np.testing.assert_array_equal(pyr.data[8], base.data[0])  # scale 1 is a computed scale in both pyramids
    raw = det.detect_raw(case.image())
    heights = np.unique(raw[:, 4])
    assert heights.min() < 100 <= heights.max()  # windows below the 100 px model height now pass the cascade
    assert np.all(heights >= 50.0 - 1e-9)  # scale 2 is the largest: 50 px


# ------------------------------------------------------------------------------------------------ NMS

def test_nms_greedy_suppression_and_order():
    boxes = np.array([
        [0, 0, 10, 10, 5.0],    # A
        [3, 0, 10, 10, 9.0],    # B: best; overlaps A by 0.7 of the smaller area
        [20, 20, 10, 10, 1.0],  # C: isolated
        [6, 0, 10, 10, 7.0],    # D: overlaps B by 0.7 -> suppressed
    ])
    out = bb_nms(boxes)
    assert out[:, 4].tolist() == [9.0, 1.0]


def test_nms_maxg_vs_max_and_union():
    boxes = np.array([[0, 0, 10, 10, 3.0], [3, 0, 10, 10, 2.0], [6, 0, 10, 10, 1.0]])
    # A suppresses B (0.7 > 0.65); A and C overlap only 0.4; B would suppress C.
    assert bb_nms(boxes, NmsOptions("maxg")).tolist() == [boxes[0].tolist(), boxes[2].tolist()]
    assert bb_nms(boxes, NmsOptions("max")).tolist() == [boxes[0].tolist()]
    assert len(bb_nms(boxes, NmsOptions("maxg", 0.65, "union"))) == 3  # 70/130 = 0.54 < 0.65
    assert len(bb_nms(boxes, NmsOptions("none"))) == 3
    assert bb_nms(np.zeros((0, 5))).shape == (0, 5)


def test_nms_stable_for_ties_and_small_inside_big():
    boxes = np.array([[0, 0, 100, 100, 1.0], [10, 10, 20, 20, 1.0], [500, 0, 5, 5, 1.0]])
    out = bb_nms(boxes)  # the small box lies inside the big one: overlap / min area = 1
    assert out.tolist() == [boxes[0].tolist(), boxes[2].tolist()]


def test_exact_path_uses_no_numba_channel_kernel(ref_root, model, monkeypatch):
    """fast=False must run the numpy reference end to end (only the cascade and NMS are shared)."""
    from pdnav_core.acf import fast

    def boom(*args, **kwargs):
        raise AssertionError("numba channel kernel called on the exact path")

    for name in ("chns_compute_planes", "resample_planes", "conv_tri_planes", "smooth_pad_planes",
                 "rgb_to_luv_planes"):
        monkeypatch.setattr(fast, name, boom)
    case = next(c for c in reference_cases(ref_root, "exact") if c.name.endswith("crop001001a"))
    np.testing.assert_array_equal(AcfDetector(model, fast=False).detect_raw(case.image()), case.raw())
