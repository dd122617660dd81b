"""ACF model I/O: toolbox .mat loading (with its uint8 pitfall), the native npz format, validation errors."""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import AcfDetector, AcfModel, load_detector, load_model, load_toolbox_model, save_model
from pdnav_core.acf import detector as detector_mod
from pdnav_core.acf.model import FORMAT_VERSION
from acf_reference import REFERENCE_PARTS, TOOLBOX_MODEL_PARTS, reference_cases
from pdnav_core.errors import DataNotFoundError, InputError, ModelFormatError


@pytest.fixture(scope="module")
def mat_path(shared):
    return require_path(shared.joinpath(*TOOLBOX_MODEL_PARTS))


@pytest.fixture(scope="module")
def model(mat_path):
    return load_toolbox_model(mat_path)


def test_toolbox_options_are_numbers_not_storage_types(model):
    o = model.opts
    assert o.model_ds == (100, 41) and o.model_ds_pad == (128, 64) and o.pyramid.pad == (16, 12)
    shift = (np.array(o.model_ds_pad) - np.array(o.model_ds)) / 2 - np.array(o.pyramid.pad)
    assert shift.tolist() == [-2.0, -0.5]  # in uint8 this would wrap around (the loading pitfall)
    assert o.pyramid.lambdas == (0.0, 0.11579, 0.11579) and o.pyramid.n_per_oct == 8 and o.stride == 4
    assert o.nms.type == "maxg" and o.nms.overlap == 0.65 and o.casc_thr == -1.0
    assert model.fids.shape == (7, 2048) and model.fids.dtype == np.uint32 and model.hs.dtype == np.float32
    assert model.tree_depth == 2 and model.n_features == 5120


def test_native_round_trip_preserves_everything(model, tmp_path, shared):
    path = save_model(tmp_path / "m.npz", replace(model, info={"note": "round trip"}))
    back = load_model(path)
    assert back.opts == model.opts and back.tree_depth == 2 and back.info == {"note": "round trip"}
    for name in ("fids", "thrs", "child", "hs", "weights", "depth", "errs", "losses"):
        a, b = getattr(model, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    case = next(c for c in reference_cases(shared.joinpath(*REFERENCE_PARTS)) if c.name.endswith("crop001078a"))
    np.testing.assert_array_equal(load_detector(path).detect(case.image()), AcfDetector(model).detect(case.image()))


def _rewrite(path, out, **changes):
    with np.load(path) as z:
        contents = {k: z[k] for k in z.files}
    contents.update(changes)
    contents = {k: v for k, v in contents.items() if v is not None}
    np.savez(out, **contents)
    return out


def test_native_format_errors(model, tmp_path):
    good = save_model(tmp_path / "good.npz", model)
    meta = json.loads(str(np.load(good)["meta"]))
    bad_version = dict(meta, format_version=FORMAT_VERSION + 1)
    cases = {
        "garbage": None,
        "version": dict(meta=np.array(json.dumps(bad_version))),
        "format": dict(meta=np.array(json.dumps(dict(meta, format="other")))),
        "json": dict(meta=np.array("{not json")),
        "no_meta": dict(meta=None),
        "missing": dict(hs=None),
        "shape": dict(hs=model.hs[:, :10]),
        "dtype": dict(fids=model.fids.astype(np.float64)),
        "fid_range": dict(fids=np.full_like(model.fids, 6000)),
        "nan": dict(thrs=np.full_like(model.thrs, np.nan)),
        "options": dict(meta=np.array(json.dumps(dict(meta, opts={"stride": 4})))),
    }
    for name, change in cases.items():
        path = tmp_path / f"{name}.npz"
        if change is None:
            path.write_bytes(b"PK\x03\x04 this is not a zip archive")
        else:
            _rewrite(good, path, **change)
        with pytest.raises(ModelFormatError):
            load_model(path)


def test_toolbox_file_errors(mat_path, tmp_path):
    truncated = tmp_path / "truncated.mat"
    truncated.write_bytes(mat_path.read_bytes()[:5000])
    garbage = tmp_path / "garbage.mat"
    garbage.write_bytes(b"MATLAB 5.0 MAT-file" + bytes(200))
    import scipy.io

    other = tmp_path / "other.mat"
    scipy.io.savemat(other, {"x": np.ones(3)})
    for path in (truncated, garbage, other):
        with pytest.raises(ModelFormatError):
            load_toolbox_model(path)
    with pytest.raises(DataNotFoundError):
        load_toolbox_model(tmp_path / "absent.mat")


def test_load_detector_specs(tmp_path, monkeypatch, mat_path):
    monkeypatch.setitem(detector_mod.SHIPPED, "small", tmp_path / "acf_small.npz")
    with pytest.raises(DataNotFoundError, match="pdnav train acf"):
        load_detector("default")
    with pytest.raises(InputError):
        load_detector(tmp_path / "model.onnx")
    with pytest.raises(DataNotFoundError):
        load_detector(tmp_path / "absent.npz")
    assert load_detector(mat_path, fast=False).fast is False


def test_from_clf_and_incomplete_trees(model):
    clf = SimpleNamespace(fids=model.fids, thrs=model.thrs, child=model.child, hs=model.hs,
                          weights=model.weights, depth=model.depth, errs=model.errs, losses=model.losses)
    m = AcfModel.from_clf(clf, n_oct_up=1, casc_thr=-2.0, info={"stage": 3})
    assert m.tree_depth == 2 and m.opts.pyramid.n_oct_up == 1 and m.opts.casc_thr == -2.0
    child = model.child.copy()
    child[2, 0] = 0  # tree 0: node 2 becomes a leaf -> general tree walk
    m0 = AcfModel.from_clf(SimpleNamespace(**{**vars(clf), "child": child}))
    assert m0.tree_depth == 0
    bad = child.copy()
    bad[0, 1] = 0  # root is a leaf but its children still point: fine; pointing backwards is not
    bad[1, 1] = 1
    with pytest.raises(ModelFormatError):
        AcfModel.from_clf(SimpleNamespace(**{**vars(clf), "child": bad}))


def test_detector_sha256_names_each_model_file(tmp_path) -> None:
    """``a+b`` gives the files' sha256 joined by ``+``, ``default`` the two shipped files'; a missing file raises."""
    import hashlib

    from pdnav_core.acf.detector import SHIPPED, detector_sha256

    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    a.write_bytes(b"one")
    b.write_bytes(b"two")
    assert detector_sha256(f"{a}+{b}") == "+".join(hashlib.sha256(x).hexdigest() for x in (b"one", b"two"))
    shipped = [hashlib.sha256(SHIPPED[n].read_bytes()).hexdigest() for n in ("large", "small")]
    assert detector_sha256("default") == "+".join(shipped)
    with pytest.raises(FileNotFoundError):
        detector_sha256(str(tmp_path / "missing.npz"))
    plus = tmp_path / "AcfCaltech+Detector.mat"  # one file, as load_detector reads it, not a pair
    plus.write_bytes(b"three")
    assert detector_sha256(str(plus)) == hashlib.sha256(b"three").hexdigest()
