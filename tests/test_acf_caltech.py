"""The toolbox's Caltech models (AcfCaltech+: softBin 1, shrink 2, depth-5 trees; LdcfCaltech: plus LDCF filters):
loading, parity with the toolbox references, the exact FMA, and the native format.

Against ``exact/`` (ACF_SPEC_CALTECH.md §C14), on every reference image: the fast path reproduces the pyramid
scales and shapes, the scale-1 level (LDCF: also the filtered, halved level the cascade scans), every raw window
and every final box bit for bit; the numpy reference path the same on a subset (it is slow: float64 FMA
emulation). Against ``sse/`` (the original approximate reciprocals, on the reference's Intel CPU): the final boxes
differ exactly as the reference README lists between its own two builds.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import AcfDetector, bb_nms, load_model, load_toolbox_model, save_model
from pdnav_core.acf.ldcf import conv2_same_fma, fma32
from pdnav_core.acf.model import _opts_from_mat
from pdnav_core.acf.options import ChnsOptions, DetectorOptions
from acf_reference import CALTECH_MODELS, caltech_reference_cases, toolbox_model_parts
from pdnav_core.errors import ModelFormatError

# images the numpy reference path is checked on (all sizes and code paths: crops, 640x480, 479x637 with the
# scalar LUV path and an upsampled scale 1); the fast path is checked on all of them
EXACT_SUBSET = {
    "AcfCaltech+": ("inria_train_crop001001a", "inria_train_crop001592a", "inria_train_person_269a",
                    "tud_000015_q95_640x480", "synth_figures_odd_479x637"),
    "LdcfCaltech": ("inria_train_crop001001a", "inria_train_person_176i"),
}
# sse vs exact, as the reference README lists them: per image, (final boxes only in sse, only in exact)
SSE_ONLY_DIFFERENCES = {
    "AcfCaltech+": {"synth_clutter_640x480": (3, 4)},
    "LdcfCaltech": {"inria_mosaic_640x480": (1, 2), "inria_train_person_269a": (1, 0)},
}
SSE_MAX_DSCORE = {"AcfCaltech+": 4.5, "LdcfCaltech": 3.5}  # README: 4.14 and 3.07


@pytest.fixture(scope="module")
def models(shared):
    return {m: load_toolbox_model(require_path(shared.joinpath(*toolbox_model_parts(m)))) for m in CALTECH_MODELS}


@pytest.fixture(scope="module")
def cases(shared):
    require_path(shared.joinpath("reference", "acf_toolbox_caltech"))
    return {(m, v): caltech_reference_cases(shared, m, v) for m in CALTECH_MODELS for v in ("exact", "sse")}


@pytest.fixture(scope="module")
def results(models):
    """Lazily computed (pyramid, raw windows, final boxes) per (model, fast, image), shared by the tests."""
    cache: dict = {}
    detectors = {(m, f): AcfDetector(models[m], fast=f) for m in CALTECH_MODELS for f in (False, True)}

    def get(model: str, fast: bool, case):
        key = (model, fast, case.name)
        if key not in cache:
            det, image = detectors[(model, fast)], case.image()
            raw = det.detect_raw(image)
            cache[key] = (det.pyramid(image) if case.ok else None, raw, bb_nms(raw[:, 1:], det.model.opts.nms))
        return cache[key]

    return get


def test_caltech_models_load_with_their_options(models):
    acf, ldcf = models["AcfCaltech+"], models["LdcfCaltech"]
    for m in (acf, ldcf):
        o = m.opts
        assert o.pyramid.chns == ChnsOptions(shrink=2, color_smooth=0.0, norm_rad=5, norm_const=0.005, n_orients=6,
                                             bin_size=2, soft_bin=1)
        assert o.pyramid.pad == (8, 6) and o.pyramid.min_ds == (50.0, 20.5) and o.model_ds == (50.0, 20.5)
        assert o.pyramid.lambdas == (0.0, 0.11047, 0.10826) and o.model_ds_pad == (64, 32)
        assert m.tree_depth == 0 and m.fids.shape[0] == 63 and m.n_features == 5120
        assert m.errs.size == m.n_trees  # LdcfCaltech stores 4096 entries, zero after its last tree
    assert acf.n_trees == 4096 and acf.filters is None and acf.opts.cascade_shrink == 2
    assert ldcf.n_trees == 4028 and ldcf.filters.shape == (5, 5, 10, 4) and ldcf.filters.dtype == np.float32
    assert ldcf.opts.n_filters == 4 and ldcf.opts.cascade_shrink == 4 and ldcf.opts.window_cells == (16, 8)
    # unused slots hold hs = 0.005 and are never reached (the walk follows child)
    unused = (acf.child == 0) & (acf.depth == 0)
    unused[0] = False
    assert np.all(acf.hs[unused] == np.float32(0.005))


@pytest.mark.parametrize("model", CALTECH_MODELS)
def test_fast_path_bit_equal_to_exact_on_every_image(model, cases, results):
    n_raw = n_boxes = 0
    for case in cases[(model, "exact")]:
        pyr, raw, dets = results(model, True, case)
        ref_raw, ref_dets = case.raw(), case.detections()
        np.testing.assert_array_equal(raw, ref_raw, err_msg=case.name)
        assert dets.shape == ref_dets.shape, case.name
        np.testing.assert_array_equal(dets[:, :4], ref_dets[:, :4], err_msg=case.name)
        assert np.all(np.abs(dets[:, 4] - ref_dets[:, 4]) <= 1e-3), case.name
        n_raw, n_boxes = n_raw + len(raw), n_boxes + len(dets)
        summary = case.summary()
        if not case.ok:
            assert pyr is None and "error" in summary["status"] and raw.shape == (0, 6)
            continue
        assert pyr.n_scales == summary["nScales"], case.name
        assert np.array_equal(pyr.scales, np.array(summary["scales"])), case.name
        assert np.array_equal(pyr.scaleshw, np.array(summary["scaleshw"]).reshape(-1, 2)), case.name
        assert [list(pyr.level_hwc(i).shape) for i in range(pyr.n_scales)] == summary["channel_shapes_hwc"]
    assert (n_raw, n_boxes) == {"AcfCaltech+": (699, 46), "LdcfCaltech": (536, 38)}[model]  # §C14 totals


def test_scale1_channels_bit_equal_to_exact(models, cases):
    """The finished scale-1 level (all 10 channels) and, for LDCF, the 40-channel array the cascade scans,
    with both paths: the numpy path on the 160x96 crop, the fast path on all three stored images."""
    acf_cases = [c for c in cases[("AcfCaltech+", "exact")] if c.chns_scale1() is not None]
    ldcf_cases = {c.name: c for c in cases[("LdcfCaltech", "exact")]}
    assert len(acf_cases) == 3
    for fast in (True, False):
        acf, ldcf = AcfDetector(models["AcfCaltech+"], fast), AcfDetector(models["LdcfCaltech"], fast)
        for case in acf_cases if fast else [c for c in acf_cases if c.name.endswith("crop001001a")]:
            level = acf.pyramid(case.image()).data[0]
            np.testing.assert_array_equal(np.moveaxis(level, 0, -1), case.chns_scale1(), err_msg=case.name)
            scanned = ldcf.scanned(ldcf.pyramid(case.image()).data[0])
            np.testing.assert_array_equal(np.moveaxis(scanned, 0, -1), ldcf_cases[case.name].chns_scale1_scanned(),
                                          err_msg=case.name)


@pytest.mark.parametrize("model", CALTECH_MODELS)
def test_numpy_reference_path_bit_equal_to_exact(model, cases, results, monkeypatch):
    """fast=False runs numpy end to end (the numba channel and LDCF kernels are disabled here)."""
    from pdnav_core.acf import fast

    def boom(*args, **kwargs):
        raise AssertionError("numba channel kernel called on the exact path")

    for name in ("chns_compute_planes", "resample_planes", "conv_tri_planes", "smooth_pad_planes",
                 "rgb_to_luv_planes", "grad_hist_planes", "ldcf_planes"):
        monkeypatch.setattr(fast, name, boom)
    subset = [c for c in cases[(model, "exact")] if c.name in EXACT_SUBSET[model]]
    assert len(subset) == len(EXACT_SUBSET[model])
    for case in subset:
        _, raw, dets = results(model, False, case)
        np.testing.assert_array_equal(raw, case.raw(), err_msg=case.name)
        np.testing.assert_array_equal(dets[:, :4], case.detections()[:, :4], err_msg=case.name)


def _geometry_matches(ours: np.ndarray, ref: np.ndarray) -> tuple[list[tuple[int, int]], int, int]:
    """Pairs of boxes with identical x, y, w, h; counts of unpaired boxes on each side."""
    pairs, used = [], set()
    for i, box in enumerate(ref):
        j = next((j for j, d in enumerate(ours) if j not in used and np.array_equal(d[:4], box[:4])), None)
        if j is not None:
            used.add(j)
            pairs.append((i, j))
    return pairs, len(ref) - len(pairs), len(ours) - len(pairs)


@pytest.mark.parametrize("model", CALTECH_MODELS)
def test_sse_differences_are_those_of_the_toolbox_builds(model, cases, results):
    """sse/ vs our boxes: identical geometry with |dscore| within the README's sse-vs-exact range, except the
    listed images, where NMS kept neighbouring windows (the same counts as the reference's own two builds)."""
    exact = {c.name: c for c in cases[(model, "exact")]}
    differing, worst, n_pairs = {}, 0.0, 0
    for case in cases[(model, "sse")]:
        _, _, dets = results(model, True, exact[case.name])
        ref = case.detections()
        pairs, only_sse, only_ours = _geometry_matches(dets, ref)
        if only_sse or only_ours:
            differing[case.name] = (only_sse, only_ours)
        n_pairs += len(pairs)
        worst = max([worst] + [abs(ref[i, 4] - dets[j, 4]) for i, j in pairs])
    assert differing == SSE_ONLY_DIFFERENCES[model]
    assert n_pairs == {"AcfCaltech+": 42, "LdcfCaltech": 36}[model]
    assert 1.0 < worst <= SSE_MAX_DSCORE[model]


# ------------------------------------------------------------------------------------------------ exact FMA

def test_fma32_is_correctly_rounded():
    """Against exact rational arithmetic, including a case where rounding the float64 sum to float32 (double
    rounding) is wrong: a*b + c lies just below the midpoint between c and its odd-to-even successor."""
    one = np.float32(1)
    a = np.array([one + np.float32(2.0 ** -23)], np.float32)
    b = np.array([(one - np.float32(2.0 ** -23)) * np.float32(2.0 ** -24)], np.float32)
    c = a.copy()
    naive = (a.astype(np.float64) * b + c).astype(np.float32)
    assert naive[0] != c[0] and fma32(a, b, c)[0] == c[0]
    rng = np.random.default_rng(0)
    x = (rng.normal(size=(3, 4000)) * np.exp2(rng.integers(-20, 20, (3, 4000)))).astype(np.float32)
    got = fma32(x[0], x[1], x[2])
    for i in range(0, 4000, 7):
        exact = Fraction(float(x[0, i])) * Fraction(float(x[1, i])) + Fraction(float(x[2, i]))
        lo = np.float32(float(exact))  # float() of a Fraction is correctly rounded to float64, then to float32
        cands = {lo, np.nextafter(lo, np.float32(np.inf)), np.nextafter(lo, np.float32(-np.inf))}
        best = min(cands, key=lambda v: (abs(Fraction(float(v)) - exact), int(np.array(v).view(np.int32)) & 1))
        assert got[i] == best, i


def test_ldcf_convolution_is_conv2_with_the_fast_kernel_equal():
    """conv2 'same' flips the kernel (a correlation would negate the antisymmetric banks); the numba kernel
    gives the same bits as the numpy reference, also for a 3x3 and a 7x7 kernel."""
    from pdnav_core.acf import fast
    from pdnav_core.acf.ldcf import ldcf_planes

    rng = np.random.default_rng(1)
    x = np.zeros((9, 11), np.float32)
    x[4, 5] = 1
    k = rng.normal(size=(5, 5)).astype(np.float32)
    np.testing.assert_array_equal(conv2_same_fma(x, k)[2:7, 3:8], k)  # impulse response = the kernel itself
    level = rng.random((10, 21, 17)).astype(np.float32)
    for w in (3, 5, 7):
        filters = rng.normal(size=(w, w, 10, 2)).astype(np.float32)
        ref = ldcf_planes(level, filters)
        assert ref.shape == (20, 11, 9)  # MATLAB round(21/2) = 11, round(17/2) = 9
        np.testing.assert_array_equal(fast.ldcf_planes(level, filters), ref)
        full = ldcf_planes(level, filters, halve=False)  # pdnav's unhalved LDCF (small model of the pair)
        assert full.shape == (20, 21, 17)
        np.testing.assert_array_equal(full[3], conv2_same_fma(level[3], filters[:, :, 3, 0]))
        np.testing.assert_array_equal(fast.ldcf_planes(level, filters, False), full)


# ------------------------------------------------------------------------------------------------ formats

def test_native_format_round_trip_keeps_filters_and_options(models, cases, tmp_path):
    ldcf = models["LdcfCaltech"]
    back = load_model(save_model(tmp_path / "ldcf.npz", ldcf))
    assert back.opts == ldcf.opts and back.tree_depth == 0 and back.n_trees == 4028
    assert back.filters.dtype == np.float32 and np.array_equal(back.filters, ldcf.filters)
    case = next(c for c in cases[("LdcfCaltech", "exact")] if c.name.endswith("crop001592a"))
    np.testing.assert_array_equal(AcfDetector(back).detect(case.image()), AcfDetector(ldcf).detect(case.image()))
    acf = load_model(save_model(tmp_path / "acf.npz", models["AcfCaltech+"]))
    assert acf.opts.pyramid.chns.soft_bin == 1 and acf.filters is None


def test_bad_filters_and_options_are_rejected(models, tmp_path):
    ldcf = models["LdcfCaltech"]
    bad = {
        "no filters": replace(ldcf, filters=None),
        "float64 filters": replace(ldcf, filters=ldcf.filters.astype(np.float64)),
        "wrong channel count": replace(ldcf, filters=ldcf.filters[:, :, :6]),
        "NaN filter": replace(ldcf, filters=np.full_like(ldcf.filters, np.nan)),
        "filters without n_filters": replace(models["AcfCaltech+"], filters=ldcf.filters),
    }
    for what, model in bad.items():
        with pytest.raises(ModelFormatError):
            model.validate()
        with pytest.raises(ModelFormatError):
            save_model(tmp_path / "bad.npz", model)
    opts = ldcf.opts
    with pytest.raises(ModelFormatError, match="soft_bin 2"):
        replace(opts, pyramid=replace(opts.pyramid, chns=replace(opts.pyramid.chns, soft_bin=2))).validate()
    with pytest.raises(ModelFormatError, match="multiple of the cascade's shrink 4"):
        DetectorOptions.from_dict({**opts.to_dict(), "stride": 2})


def test_toolbox_options_outside_the_port_are_named(shared):
    import scipy.io

    path = require_path(shared.joinpath(*toolbox_model_parts("AcfCaltech+")))
    o = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False, mat_dtype=True)["detector"].opts
    o.pPyramid.pChns.pGradHist.useHog = 1
    o.pPyramid.pChns.pGradHist.softBin = -1
    with pytest.raises(ModelFormatError, match=r"softBin -1 \(only 0 and 1\); pGradHist.useHog"):
        _opts_from_mat(o)


def test_ldcf_inria_loads_and_both_paths_agree(shared, cases):
    """The fourth toolbox model (LDCF trained on INRIA: shrink 2, softBin 0, pad [14 12], 1567 trees of depth
    <= 3) has no reference outputs; it loads, finds the person in an INRIA crop, and the numpy reference and the
    fast path give the same raw windows bit for bit."""
    model = load_toolbox_model(require_path(shared.joinpath(*toolbox_model_parts("LdcfInria"))))
    o = model.opts
    assert (o.pyramid.chns.shrink, o.pyramid.chns.soft_bin, o.pyramid.chns.color_smooth) == (2, 0, 1.0)
    assert o.pyramid.pad == (14, 12) and o.n_filters == 4 and model.n_trees == 1567 and model.tree_depth == 0
    assert model.fids.shape[0] == 15 and o.window_cells == (32, 16) and model.n_features == 20480
    case = next(c for c in cases[("AcfCaltech+", "exact")] if c.name.endswith("person_414a"))
    image = np.ascontiguousarray(np.repeat(np.repeat(case.image(), 2, axis=0), 2, axis=1))  # 320x192: people ~190 px
    fast_raw = AcfDetector(model, fast=True).detect_raw(image)
    np.testing.assert_array_equal(AcfDetector(model, fast=False).detect_raw(image), fast_raw)
    boxes = bb_nms(fast_raw[:, 1:], o.nms)
    x, _, w, h, score = boxes[0]
    assert score > 50 and 150 < h < 220 and abs(x + w / 2 - 96) < 20  # the centred ~190 px person
