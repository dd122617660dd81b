"""Bad and unusual detector input: each gives a clear InputError or a documented result."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import AcfDetector, load_toolbox_model
from acf_reference import REFERENCE_PARTS, TOOLBOX_MODEL_PARTS, reference_cases
from pdnav_core.errors import InputError


@pytest.fixture(scope="module")
def det(shared):
    return AcfDetector(load_toolbox_model(require_path(shared.joinpath(*TOOLBOX_MODEL_PARTS))))


@pytest.fixture(scope="module")
def crop(shared):
    case = next(c for c in reference_cases(shared.joinpath(*REFERENCE_PARTS)) if c.name.endswith("crop001078a"))
    return case.image()


@pytest.mark.parametrize("shape", [(0, 0, 3), (0, 40, 3), (50, 0), (90, 40, 3), (99, 400, 3), (33, 33)])
def test_empty_and_too_small_images_give_no_boxes(det, shape):
    out = det.detect(np.zeros(shape, np.uint8))
    assert out.shape == (0, 5) and out.dtype == np.float64


def test_gray_is_replicated_and_rgba_drops_alpha(det, crop):
    gray = crop[:, :, 1]
    np.testing.assert_array_equal(det.detect(gray), det.detect(np.repeat(gray[:, :, None], 3, axis=2)))
    np.testing.assert_array_equal(det.detect(gray[:, :, None]), det.detect(gray))
    rgba = np.concatenate([crop, np.full(crop.shape[:2] + (1,), 7, np.uint8)], axis=2)
    np.testing.assert_array_equal(det.detect(rgba), det.detect(crop))


def test_float_input_in_unit_range(det, crop):
    f64 = det.detect(crop / 255.0)
    f32 = det.detect((crop / 255.0).astype(np.float32))
    u8 = det.detect(crop)
    np.testing.assert_array_equal(f64, f32)
    assert f64.shape == u8.shape and np.allclose(f64[:, :4], u8[:, :4]) and np.allclose(f64[:, 4], u8[:, 4], atol=0.5)


def test_non_contiguous_views(det, crop):
    ref = det.detect(crop)
    np.testing.assert_array_equal(det.detect(np.asfortranarray(crop)), ref)
    wide = np.zeros((crop.shape[0], crop.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = crop
    np.testing.assert_array_equal(det.detect(wide[:, ::2]), ref)
    np.testing.assert_array_equal(det.detect(crop[:, ::-1][:, ::-1]), ref)


@pytest.mark.parametrize("bad, match", [
    (np.full((120, 80, 3), np.nan, np.float32), "NaN"),
    (np.full((120, 80, 3), np.inf), "NaN or inf"),
    (np.full((120, 80, 3), 2.0, np.float32), r"\[0, 1\]"),
    (np.full((120, 80, 3), -0.5), r"\[0, 1\]"),
    (np.zeros((120, 80, 3), np.int16), "dtype"),
    (np.zeros((120, 80, 3), bool), "dtype"),
    (np.zeros((120, 80, 2), np.uint8), "shape"),
    (np.zeros((2, 120, 80, 3), np.uint8), "shape"),
    ([[1, 2], [3, 4]], "numpy array"),
])
def test_invalid_input_raises_input_error(det, bad, match):
    with pytest.raises(InputError, match=match):
        det.detect(bad)
