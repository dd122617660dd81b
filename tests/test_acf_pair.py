"""The default detector: the 100-px and the 50-px models on one channel pyramid (pdnav_core.acf.pair)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pdnav_core.acf.detector import (
    DEFAULT_MODEL, SMALL_MODEL, AcfDetector, detector_sha256, load_detector, load_model_any,
)
from pdnav_core.acf.pair import AcfPairDetector, check_pair
from pdnav_core.errors import ConfigError, InputError, ModelFormatError
from pdnav_core.eval.suites import scale_image
from pdnav_core.io.frames import read_image


@pytest.fixture(scope="module")
def half_frame(shared: Path) -> np.ndarray:
    """TUD-Stadtmitte frame 1 at half size (people about 60-120 px)."""
    return scale_image(read_image(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1" / "000001.jpg"), 0.5)


def test_default_is_the_pair_of_shipped_models() -> None:
    det = load_detector("default")
    assert isinstance(det, AcfPairDetector)
    assert det.model.opts.model_ds == (100.0, 41.0) and det.small.model.opts.model_ds == (50.0, 20.5)
    assert isinstance(load_detector("large"), AcfDetector) and load_detector("upsampled").model.opts.pyramid.n_oct_up == 1
    pair = load_detector(f"{DEFAULT_MODEL}+{SMALL_MODEL}")
    assert isinstance(pair, AcfPairDetector) and pair.min_scale == 0.5
    with pytest.raises(InputError, match="unknown ACF model"):
        load_detector("nonsense")


def test_large_windows_are_the_large_model_alone_and_small_ones_fill_50_to_100(half_frame: np.ndarray) -> None:
    """The pair's large-model windows are bit-identical to the large model run alone; the small model adds only
    windows 50-100 px tall (levels with scale > 0.5), and after NMS the pair finds people under 100 px."""
    pair = load_detector("default")
    alone = AcfDetector(load_model_any("large")).detect_raw(half_frame)
    raw = pair.detect_raw(half_frame)
    np.testing.assert_array_equal(raw[: alone.shape[0]], alone)
    extra = raw[alone.shape[0]:]
    assert extra.shape[0] > 0
    assert extra[:, 4].min() >= 50 - 1e-9 and extra[:, 4].max() < 100
    boxes = pair.detect(half_frame)
    assert (boxes[:, 3] < 100).any() and boxes.shape[1] == 5


def test_pair_rejects_models_that_cannot_share_a_pyramid() -> None:
    large, small = load_model_any("large"), load_model_any("small")
    other_chns = replace(small.opts, pyramid=replace(small.opts.pyramid,
                                                     chns=replace(small.opts.pyramid.chns, color_smooth=0.0)))
    with pytest.raises(ModelFormatError, match="channels differ"):
        check_pair(large, replace(small, opts=other_chns))
    with pytest.raises(ModelFormatError, match="not below"):
        check_pair(large, large)


def test_empty_and_tiny_images_give_no_boxes() -> None:
    pair = load_detector("default")
    assert pair.detect(np.zeros((0, 0, 3), np.uint8)).shape == (0, 5)
    assert pair.detect(np.zeros((40, 30, 3), np.uint8)).shape == (0, 5)


def test_score_offset_shifts_scores_and_keeps_the_cascade(half_frame: np.ndarray) -> None:
    from pdnav_core.acf.calibrate import with_score_offset

    small = load_model_any("small")
    a = AcfDetector(small).detect_raw(half_frame)
    b = AcfDetector(with_score_offset(small, 7.5)).detect_raw(half_frame)
    assert a.shape == b.shape and a.shape[0] > 0
    np.testing.assert_array_equal(a[:, :5], b[:, :5])
    np.testing.assert_allclose(b[:, 5], a[:, 5] + 7.5, atol=1e-3)


def test_fit_offset_ranks_the_small_models_people(half_frame: np.ndarray, shared: Path) -> None:
    """On half-size TUD-Stadtmitte frame 1 (people 60-120 px), pushing the small model's windows 1000 below the large
    one's ranks its people after every false positive of the large model: a higher LAMR, never the best offset."""
    from pdnav_core.acf.calibrate import fit_offset
    from pdnav_core.eval.sources import load_ground_truth
    from pdnav_core.eval.suites import scale_boxes

    gt = load_ground_truth(shared / "datasets" / "mot15" / "TUD-Stadtmitte")
    boxes, ignore = gt.boxes[1]
    best, table = fit_offset(load_detector("default"), [(half_frame, scale_boxes(boxes, 0.5), ignore)],
                             np.array([-1000.0, 0.0]))
    lamr = dict(table)
    assert best == 0.0 and lamr[-1000.0] > lamr[0.0]


def test_pair_offset_cli_writes_a_calibrated_small_model(shared: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav.cli.main import main
    from pdnav_core.acf.model import load_model

    src = shared / "datasets" / "inria" / "train_pos_full"
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for name in ("crop001001", "person_169"):
        for ext in (".jpg", ".xml"):
            (scenes / (name + ext)).write_bytes((src / (name + ext)).read_bytes())
    out = tmp_path / "cal.npz"
    assert main(["train", "acf-pair-offset", str(SMALL_MODEL), "--out", str(out), "--scene-dir", str(scenes),
                 "--offsets=-5,5,5"]) == 0
    text = capsys.readouterr().out
    best = float(text.rsplit("(scores ", 1)[1].split(")")[0])
    assert text.count("offset ") == 3 and "<- best" in text
    m, shipped = load_model(out), load_model_any("small")
    assert m.info["score_offset"] == pytest.approx(shipped.info.get("score_offset", 0.0) + best)  # offsets add up
    assert m.opts.casc_thr == pytest.approx(shipped.opts.casc_thr + best)
    assert m.info["score_offset_fit"]["large_sha256"] == detector_sha256("large")


def test_shipped_small_models_offset_was_fitted_against_the_shipped_large_model() -> None:
    """The 50-px model's score offset puts its scores on the 100-px model's scale: the sha256 recorded with the
    offset names the 100-px model file that ``default`` pairs it with today (a retrained 100-px model needs
    ``pdnav train acf-pair-offset`` again, as the README's recipe does)."""
    fit = load_model_any("small").info["score_offset_fit"]
    assert fit["large"] == "large" and fit["large_sha256"] == detector_sha256("large")


def test_threads_give_the_same_windows_in_the_same_order(half_frame: np.ndarray, shared: Path) -> None:
    """On a pool of 2 or 3 threads (pyramid groups and cascades in parallel), the pair, the 100-px model and the
    upsampled octave give exactly the windows of one thread, in scan order; a thread count below 1 is refused."""
    full = read_image(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1" / "000050.jpg")
    for spec in ("default", "large", "upsampled"):
        one = load_detector(spec)
        for threads in (2, 3):
            pooled = load_detector(spec, threads=threads)
            for image in (half_frame, full):
                np.testing.assert_array_equal(pooled.detect_raw(image), one.detect_raw(image))
    assert load_detector("default", threads=2).detect(np.zeros((40, 30, 3), np.uint8)).shape == (0, 5)
    with pytest.raises(ConfigError, match="ACF threads"):
        load_detector("default", threads=0)


def test_small_images_get_the_small_models_levels_down_to_half_scale(half_frame: np.ndarray) -> None:
    """On an image under 200 px tall the large model's pyramid stops above scale 0.5 (at 100 px / height); the
    pair's goes on for the small model, whose windows then reach 100 px, while a 640x480 frame's pyramid is the
    large model's own (its lowest level, 100/480, is below 0.5 already)."""
    pair = load_detector("default")
    image = scale_image(half_frame, 0.6)  # 144 x 192: the large model's pyramid ends at scale 0.69 (72-px windows)
    opts = pair.pyramid_options(*image.shape[:2])
    assert opts.min_ds == pair.small.model.opts.pyramid.min_ds
    assert pair.pyramid_options(480, 640) == pair.model.opts.pyramid
    raw = pair.detect_raw(image)
    alone = AcfDetector(load_model_any("large")).detect_raw(image)
    small_heights = raw[alone.shape[0]:, 4]
    assert small_heights.max() > 85 and small_heights.max() < 100  # without: 72
    np.testing.assert_array_equal(raw[: alone.shape[0], 1:], alone[:, 1:])
