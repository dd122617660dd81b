"""The layers point one way: pdnav_core (algorithms, data I/O, stream logic) <- services <- pdnav (the app).

Walks every module's imports with ``ast`` (module level and inside functions alike), so a lazy import inside a
function counts as much as one at the top."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "pdnav_core": ("services", "pdnav", "zenoh"),
    "services": ("pdnav", "argparse"),
}
"""Package -> the top-level packages its modules must never import (services take typed configs: only the app
parses arguments)."""


def imported_packages(path: Path) -> set[str]:
    """Top-level names of every absolute import in the module at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _modules(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_against_the_direction_of_the_layers(package: str) -> None:
    modules = _modules(package)
    assert modules, f"no modules under {package}/"
    bad = {str(p.relative_to(REPO)): sorted(imported_packages(p) & set(FORBIDDEN[package])) for p in modules}
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_walk_sees_lazy_imports(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("import numpy\n\ndef f():\n    from services.common import x\n    import zenoh.handlers\n")
    assert imported_packages(module) == {"numpy", "services", "zenoh"}
