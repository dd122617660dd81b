"""ACF channel stages: tables, LUV, convTri, gradients, histogram, resampling, chnsCompute.

Parity: every stage against the toolbox 'exact' build intermediates (bit-equal), for the numpy reference and
the numba fast path. Unit tests check each stage's defining property on synthetic data.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import channels, conv, fast, gradient, resample
from pdnav_core.acf.channels import chns_compute, conv_tri, im_resample, rgb_to_luv, to_planes
from pdnav_core.acf.color import luv_constants
from acf_reference import REFERENCE_PARTS, reference_cases
from pdnav_core.acf.tables import ACOS_FILE, LUV_FILE, acos_table, build_acos_table, build_luv_table, luv_table
from pdnav_core.errors import InputError

RNG = np.random.default_rng(7)


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.fixture(scope="module")
def ref_root(shared):
    return require_path(shared.joinpath(*REFERENCE_PARTS))


@pytest.fixture(scope="module")
def debug_cases(ref_root):
    cases = [c for c in reference_cases(ref_root, "exact") if c.intermediates() is not None]
    assert len(cases) == 3
    return [(c.name, c.image(), c.intermediates()) for c in cases]


# ------------------------------------------------------------------------------------------------ tables

def test_tables_regenerate_bit_exact_from_libm():
    assert bits_equal(build_luv_table(), luv_table())
    assert bits_equal(build_acos_table(), acos_table())


def test_tables_equal_reference_files(ref_root):
    tables = ref_root / "tables"
    assert LUV_FILE.read_bytes() == (tables / "luv_ltable_float32_1064.bin").read_bytes()
    assert ACOS_FILE.read_bytes() == (tables / "acos_table_float32_20020.bin").read_bytes()


def test_luv_constants_match_reference_bits(ref_root):
    ref = {}
    for line in (ref_root / "tables" / "luv_constants.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, bits = line.split()
            ref[name] = int(bits, 16)
    k = luv_constants(np.float32(1) / np.float32(255))
    mine = {"minu": k.minu, "minv": k.minv, "13*un": k.un13, "13*vn": k.vn13}
    for i in range(3):
        mine[f"mr{i}"], mine[f"mg{i}"], mine[f"mb{i}"] = k.mr[i], k.mg[i], k.mb[i]
    for name, value in mine.items():
        assert int(np.float32(value).view(np.uint32)) == ref[name], name


# ------------------------------------------------------------------------------------------------ parity

@pytest.mark.parametrize("use_fast", [False, True], ids=["exact", "fast"])
def test_stages_bit_equal_to_exact_intermediates(debug_cases, use_fast):
    for name, image, d in debug_cases:
        luv = rgb_to_luv(image, fast=use_fast)
        assert bits_equal(luv, d["luv"]), name
        src = d["luv_in"] if "luv_in" in d else d["luv"]
        smooth = conv_tri(src, 1, fast=use_fast)
        assert bits_equal(smooth, d["luv_smooth"]), name
        planes = to_planes(d["luv_smooth"])
        if use_fast:
            mraw, orient = fast._grad_mag_kernel(planes, acos_table(), 10010)
        else:
            mraw, orient = gradient.grad_mag_planes(planes)
        assert bits_equal(mraw, d["Mraw"]) and bits_equal(orient, d["O"]), name
        mag = gradient.normalize_magnitude(mraw, conv_tri(mraw, 5, fast=use_fast), 0.005)
        assert bits_equal(mag, d["M"]), name
        hist = gradient.grad_hist_planes(d["M"], d["O"]) if not use_fast else fast._grad_hist_kernel(
            d["M"], d["O"], 4, 6, np.float32(6) / np.float32(3.14159265), np.float32(0.0625))
        assert bits_equal(np.moveaxis(hist, 0, -1).copy(), d["H"]), name
        assert bits_equal(chns_compute(src, fast=use_fast), d["chns_raw"]), name


# ------------------------------------------------------------------------------------------------ units

def test_luv_of_black_white_and_gray_input():
    img = np.zeros((4, 4, 3), np.uint8)
    img[0] = 255
    luv = rgb_to_luv(img)
    assert luv[1, 0, 0] == 0 and abs(luv[0, 0, 0] - 100 / 270) < 1e-4  # L: 0 for black, 100/270 for white
    assert np.allclose(luv[..., 1:], luv[0, 0, 1:], atol=2e-3)  # achromatic: U, V at the neutral offset
    f = rgb_to_luv(img.astype(np.float32) / 255)
    assert np.allclose(f, luv, atol=1e-5)  # float input in [0, 1] uses nrm = 1


def test_scalar_and_simd_luv_paths_agree_closely():
    img = RNG.integers(0, 256, (5, 7, 3), np.uint8)  # 35 pixels: scalar path
    a = rgb_to_luv(img)
    b = rgb_to_luv(np.concatenate([img, img[:, :1]], axis=1))[:, :7]  # 40 pixels: SIMD path
    assert np.allclose(a, b, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("r", [1, 5, 0.5, 2])
def test_conv_tri_matches_float64_triangle_filter_and_fast_path(r):
    x = RNG.random((23, 31, 2), dtype=np.float32)
    got = conv_tri(x, r, fast=False)
    want = conv.conv_tri_planes_fallback(to_planes(x), r)  # symmetric-pad convolution in float64
    assert np.allclose(to_planes(got), want, atol=2e-6)
    assert bits_equal(conv_tri(x, r, fast=True), got)
    const = np.full((12, 15), 0.3, np.float32)
    assert np.allclose(conv_tri(const, r), 0.3, atol=1e-6)


def test_conv_tri_fallback_for_tiny_planes():
    x = RNG.random((3, 3), dtype=np.float32)
    assert conv_tri(x, 1).shape == (3, 3)
    assert conv_tri(x, 0) is not None and np.array_equal(conv_tri(x, 0), x)


def test_gradient_of_ramps():
    ramp = np.tile(np.arange(16, dtype=np.float32) / 16, (12, 1))
    zero = ramp * 0
    mag, orient = gradient.grad_mag_planes(np.stack([ramp, zero, zero]))
    assert np.allclose(mag, 1 / 16, rtol=1e-5)
    assert np.all(orient == 0)  # gradient along x: acos(1) = 0
    vert = np.ascontiguousarray(ramp[:, :12].T)
    mag, orient = gradient.grad_mag_planes(np.stack([zero[:, :12].T, vert, zero[:, :12].T]))  # strongest plane wins
    assert np.allclose(mag, 1 / 16, rtol=1e-5)
    assert np.allclose(orient, np.pi / 2, atol=1e-4)  # gradient along y: acos(0)


def test_histogram_conserves_magnitude():
    mag = RNG.random((8, 12), dtype=np.float32)
    orient = (RNG.random((8, 12), dtype=np.float32) * np.float32(3.14)).astype(np.float32)
    hist = gradient.grad_hist_planes(mag, orient)
    cells = mag.reshape(2, 4, 3, 4).sum(axis=(1, 3)) / 16
    assert hist.shape == (6, 2, 3)
    assert np.allclose(hist.sum(axis=0), cells, rtol=1e-5)


def test_resample_block_average_and_factor():
    x = RNG.random((8, 12, 3), dtype=np.float32)
    got = im_resample(x, 2, 3)
    want = x.reshape(2, 4, 3, 4, 3).mean(axis=(1, 3)) / np.float32(1 + 1e-6)
    assert np.allclose(got, want, rtol=1e-6)


@pytest.mark.parametrize("shape_in, shape_out", [((50, 60), (37, 41)), ((37, 41), (50, 60)), ((30, 35), (6, 5)),
                                                 ((20, 30), (20, 30)), ((9, 9), (40, 41)), ((24, 18), (8, 6))])
def test_resample_fast_equals_exact_and_preserves_constants(shape_in, shape_out):
    x = RNG.random(shape_in + (2,), dtype=np.float32)
    for nrm in (1.0, 0.87):
        a = im_resample(x, *shape_out, nrm, fast=False)
        assert bits_equal(im_resample(x, *shape_out, nrm, fast=True), a)
    const = np.full(shape_in, 0.5, np.float32)
    assert np.allclose(im_resample(const, *shape_out), 0.5, rtol=1e-5)


def test_resample_uint8_rounds_half_up():
    img = RNG.integers(0, 256, (10, 14, 3), np.uint8)
    out = im_resample(img, 20, 28)
    assert out.dtype == np.uint8 and out.shape == (20, 28, 3)
    ref = np.floor(im_resample(img.astype(np.float32), 20, 28).astype(np.float64) + 0.5)
    assert np.array_equal(out, np.clip(ref, 0, 255).astype(np.uint8))


def test_chns_compute_shape_and_crop():
    luv = rgb_to_luv(RNG.integers(0, 256, (50, 43, 3), np.uint8))
    chns = chns_compute(luv)
    assert chns.shape == (12, 10, 10) and chns.dtype == np.float32
    assert bits_equal(chns, chns_compute(luv[:48, :40]))  # crops to multiples of shrink
    assert bits_equal(chns, chns_compute(luv, fast=False))


def test_channel_functions_reject_bad_input():
    with pytest.raises(InputError):
        chns_compute(np.zeros((8, 8, 3), np.float64))
    with pytest.raises(InputError):
        chns_compute(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(InputError):
        rgb_to_luv(np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError):
        im_resample(np.zeros((4, 4), np.int32), 2, 2)
    with pytest.raises(InputError):
        conv_tri(np.zeros((4, 4), np.uint8), 1)
    assert channels.from_planes(to_planes(np.ones((3, 4), np.float32)), 2).shape == (3, 4)
    assert resample.axis_coefs(10, 5, 4).downsample
