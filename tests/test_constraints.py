"""constraints.txt, through which the venv (scripts/setup.sh) and the image (deploy/Dockerfile) both install:
every dependency pyproject.toml declares is pinned to one exact version that meets the declared range, the
pins are closed under the pinned packages' own requirements, and torch is the CPU build."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
from constraints import CONSTRAINTS, TORCH_LOCAL, applies, project_requirements  # noqa: E402


def _pins() -> dict[str, str]:
    pins: dict[str, str] = {}
    for line in CONSTRAINTS.read_text().splitlines():
        if line and not line.startswith("#"):
            name, sep, ver = line.partition("==")
            assert sep and ver, f"constraints.txt: {line!r} is not an exact pin"
            assert canonicalize_name(name) not in pins, f"constraints.txt pins {name} twice"
            pins[canonicalize_name(name)] = ver
    return pins


PINS = _pins()


@pytest.mark.parametrize("req", project_requirements(), ids=str)
def test_every_pyproject_dependency_is_pinned_within_its_range(req: Requirement):
    name = canonicalize_name(req.name)
    assert name in PINS, f"{req} is not in constraints.txt (regenerate: .venv/bin/python scripts/constraints.py)"
    assert req.specifier.contains(PINS[name], prereleases=True), f"pin {name}=={PINS[name]} is outside {req}"


def test_pins_cover_the_requirements_of_the_pinned_packages():
    """Checked with the installed metadata of each pinned version (a package installed at another version is
    reported, since then the venv does not match the constraints)."""
    missing, other = [], []
    for name, ver in PINS.items():
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            other.append(f"{name} not installed")
            continue
        if dist.version != ver:
            other.append(f"{name} {dist.version} installed, {ver} pinned")
            continue
        missing += [f"{r} (of {name})" for r in map(Requirement, dist.requires or ())
                    if applies(r, set()) and canonicalize_name(r.name) not in PINS]
    assert not other, f"the venv differs from constraints.txt: {other}"
    assert not missing, f"required but not pinned: {missing}"


def test_torch_is_pinned_to_the_cpu_build():
    assert PINS["torch"] == "2.13.0" + TORCH_LOCAL
