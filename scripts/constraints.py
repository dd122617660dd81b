#!/usr/bin/env python3
"""Write constraints.txt: the exact version of every package that pyproject.toml's dependencies (with all its
extras) pull in, as installed in the running environment. `scripts/setup.sh` (the venv) and deploy/Dockerfile
(the image) both install through it, so the two get the same versions.

    .venv/bin/python scripts/constraints.py            # after changing pyproject.toml and installing
"""

from __future__ import annotations

import sys
import tomllib
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
CONSTRAINTS = REPO / "constraints.txt"
TORCH_LOCAL = "+cpu"
"""torch's CPU build carries this local version; pinning it keeps pip off the CUDA build of any index."""


def project_requirements() -> list[Requirement]:
    """pyproject.toml's dependencies and every optional extra's."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    lines = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        lines += extra
    return [Requirement(line) for line in lines]


def applies(req: Requirement, extras: set[str]) -> bool:
    """Whether ``req`` is needed on this platform, given the extras asked of the package that declares it."""
    env = default_environment()
    return req.marker is None or any(req.marker.evaluate(env | {"extra": e}) for e in extras | {""})


def closure(roots: list[Requirement]) -> dict[str, str]:
    """Canonical name -> installed version of ``roots`` and everything they require on this platform."""
    pins: dict[str, str] = {}
    seen: set[tuple[str, frozenset[str]]] = set()
    todo = [req for req in roots if applies(req, set())]
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if (name, frozenset(req.extras)) in seen:
            continue
        seen.add((name, frozenset(req.extras)))
        try:
            dist = distribution(req.name)
        except PackageNotFoundError:
            sys.exit(f"constraints: {req.name} is required but not installed (run: bash scripts/setup.sh)")
        pins[name] = dist.version
        todo += [r for r in map(Requirement, dist.requires or ()) if applies(r, set(req.extras))]
    return pins


def main() -> int:
    pins = closure(project_requirements())
    lines = [f"{name}=={version}" for name, version in sorted(pins.items())]
    header = ("# Exact versions for the venv (scripts/setup.sh) and the image (deploy/Dockerfile): pyproject.toml's\n"
              "# dependencies and their dependencies. Regenerate: .venv/bin/python scripts/constraints.py\n")
    CONSTRAINTS.write_text(header + "\n".join(lines) + "\n")
    if not pins["torch"].endswith(TORCH_LOCAL):
        print(f"constraints: warning: torch {pins.get('torch')} is not the CPU build", file=sys.stderr)
    print(f"constraints: {len(lines)} packages -> {CONSTRAINTS.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
