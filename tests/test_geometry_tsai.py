"""Tsai XML import: a synthetic PETS-like Tsai camera's projections reproduced by the converted calibration."""

from __future__ import annotations

import numpy as np
import pytest

from pdnav.cli.main import main
from pdnav_core.errors import ConfigError
from pdnav_core.geometry import load_calibrations
from pdnav_core.geometry.tsai import TsaiCamera, read_tsai_xml, tsai_to_calibration

# PETS 2009 View_001-like values (mm, rad), with a stronger kappa1 than PETS's so distortion matters
XML = """<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<Camera name="synthetic">
  <Geometry width="768" height="576" ncx="576" nfx="576" dx="0.00807" dy="0.00625" dpx="0.00807" dpy="0.00625" />
  <Intrinsic focal="5.56155" kappa1="{kappa1}" cx="324.94" cy="290.85" sx="1.02" />
  <Extrinsic tx="-4860.75" ty="-3646.94" tz="30187.1" rx="-1.67969" ry="0.966834" rz="0.188302" />
</Camera>
"""


def _tsai_pixels(t: TsaiCamera, world_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tsai's forward model, written out independently: rotation from its elementary rotations, the
    undistorted→distorted step as the real root of κ1 r_d³ + r_d - r_u = 0."""
    def rot(axis: int, a: float) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        m = np.eye(3)
        m[i, i] = m[j, j] = c
        m[i, j], m[j, i] = (-s, s) if axis != 1 else (s, -s)
        return m
    r = rot(2, t.rz) @ rot(1, t.ry) @ rot(0, t.rx)
    pc = world_mm @ r.T + np.array([t.tx, t.ty, t.tz])
    xu, yu = t.focal * pc[:, 0] / pc[:, 2], t.focal * pc[:, 1] / pc[:, 2]
    out = []
    for x, y in zip(xu, yu):
        ru = np.hypot(x, y)
        if t.kappa1 == 0 or ru == 0:
            s = 1.0
        else:
            roots = np.roots([t.kappa1, 0.0, 1.0, -ru])
            real = roots[np.abs(roots.imag) < 1e-9].real
            rd = real[np.argmin(np.abs(real - ru))]
            s = rd / ru
        out.append((x * s * t.sx / t.dpx + t.cx, y * s / t.dpy + t.cy))
    return np.array(out), pc[:, 2] > 0


@pytest.mark.parametrize("kappa1", [0.0, 0.005095, 0.02])
def test_converted_calibration_reproduces_tsai_projections(tmp_path, kappa1):
    path = tmp_path / "cam.xml"
    path.write_text(XML.format(kappa1=kappa1))
    tsai = read_tsai_xml(path)
    conv = tsai_to_calibration(tsai)
    assert conv.max_residual_px < 0.05
    cal = conv.calibration
    # floor points (mm) that Tsai's model puts inside the image
    g = np.mgrid[-5000:25000:500, -15000:15000:500].reshape(2, -1).T.astype(float)
    world = np.column_stack([g, np.zeros(len(g))])
    want, front = _tsai_pixels(tsai, world)
    inside = front & (want[:, 0] >= 0) & (want[:, 0] < 768) & (want[:, 1] >= 0) & (want[:, 1] < 576)
    assert inside.sum() > 100
    got, ok = cal.camera.project(cal.pose.inverse().apply(world[inside] / 1000.0))
    assert ok.all()
    assert np.max(np.linalg.norm(got - want[inside], axis=1)) < 0.1
    # and back: a pixel's ray meets the floor where Tsai's world point was (metres)
    rays = cal.camera.rays(want[inside]) @ cal.pose.rotation.T
    c = cal.pose.translation
    s = -c[2] / rays[:, 2]
    np.testing.assert_allclose(c[:2] + s[:, None] * rays[:, :2], world[inside, :2] / 1000.0, atol=0.02)


def test_cli_writes_a_loadable_calibration(tmp_path, capsys):
    xml = tmp_path / "View_001.xml"
    xml.write_text(XML.format(kappa1=0.005095))
    out = tmp_path / "cams.yaml"
    assert main(["calib", "import-tsai", str(xml), "--out", str(out), "--camera", "view1"]) == 0
    assert "residual" in capsys.readouterr().out
    cal = load_calibrations(out)["view1"]
    assert cal.camera.width == 768 and cal.camera.distortion.size == 5


def test_bad_files_raise_clear_errors(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text(XML.format(kappa1=0.0).replace(' dpy="0.00625"', ""))
    with pytest.raises(ConfigError, match="dpy"):
        read_tsai_xml(bad)
    bad.write_text("<Camera><Geometry")
    with pytest.raises(ConfigError, match="not a readable"):
        read_tsai_xml(bad)
    bad.write_text(XML.format(kappa1="abc"))
    with pytest.raises(ConfigError, match="kappa1"):
        read_tsai_xml(bad)
