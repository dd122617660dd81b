"""Run once by the image build (deploy/Dockerfile), after the venv install: take out of the venv what no service
loads at run time, by four rules, and check what is left.

1. Distributions named with --drop (dependencies that no service imports: those of training, evaluation, plots
   and exports, torch's for its compiler), then every distribution that only dropped ones required. The
   requirements this leaves unmet (what `pip check` would list) are printed, and each must name a dropped one.
2. Files that no import loads: type stubs, C/C++/Cython sources and headers, static libraries, test suites.
3. Symbol tables of shared objects (`strip --strip-unneeded`): each stripped library is kept only if it still
   loads, else the original is put back (strip can break libraries that auditwheel's patchelf rewrote).
4. Shared libraries (lib*.so*, not Python modules) that no ELF file of the venv needs and that no file names.

Prints one line per rule with what it took; deploy/warmup.py (the services' imports, the numba kernels, the
verifier on both back-ends) and tests/test_docker_compose.py then check that nothing they need went.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

NO_RUN_TIME_FILES = ("*.pyi", "*.h", "*.hpp", "*.c", "*.cc", "*.cpp", "*.pyx", "*.pxd", "*.pxi", "*.a")
NO_RUN_TIME_DIRS = ("tests", "__pycache__", "include")


def _requires(dist: metadata.Distribution) -> set[str]:
    """Canonical names of what ``dist`` requires on this platform, extras left out."""
    out = set()
    for text in dist.requires or []:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate({"extra": ""}):
            out.add(canonicalize_name(req.name))
    return out


def dropped_closure(dists: dict[str, metadata.Distribution], drop: set[str]) -> set[str]:
    """``drop`` plus every installed distribution that only dropped ones require (nothing requires the roots)."""
    unknown = drop - dists.keys()
    if unknown:
        sys.exit(f"slim_venv: --drop names distributions that are not installed: {sorted(unknown)}")
    needs = {name: _requires(d) & dists.keys() for name, d in dists.items()}
    gone = set(drop)
    while True:
        orphans = {name for name in dists.keys() - gone
                   if (users := {u for u, n in needs.items() if name in n}) and users <= gone}
        if not orphans:
            return gone
        gone |= orphans


def uninstall(dist: metadata.Distribution, prefix: Path) -> int:
    """Delete the files of ``dist``'s RECORD (as pip uninstall does) and the folders under ``prefix`` that they
    leave empty (an empty package folder would still import, as a namespace package); returns the bytes freed."""
    freed, folders = 0, set()
    for entry in dist.files or []:
        path = Path(dist.locate_file(entry))
        folders.update(p for p in path.parents if prefix in p.parents)
        if path.is_file() or path.is_symlink():
            freed += path.lstat().st_size
            path.unlink()
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):  # deepest first
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    return freed


def unmet_requirements(dists: dict[str, metadata.Distribution]) -> list[tuple[str, str]]:
    """(requirer, missing) pairs among installed distributions, as `pip check` reports them."""
    return sorted((name, need) for name, d in dists.items() for need in _requires(d) if need not in dists)


def remove_no_run_time_files(root: Path) -> int:
    freed = 0
    for pattern in NO_RUN_TIME_FILES:
        for path in root.rglob(pattern):
            if path.is_file() and not path.is_symlink():
                freed += path.stat().st_size
                path.unlink()
    for path in sorted((p for name in NO_RUN_TIME_DIRS for p in root.rglob(name) if p.is_dir()), reverse=True):
        if path.exists() and ".dist-info" not in str(path):
            freed += sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
            shutil.rmtree(path)
    return freed


def is_elf(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(4) == b"\x7fELF"


def shared_objects(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.so*") if p.is_file() and not p.is_symlink() and is_elf(p))


def loads(path: Path) -> bool:
    """Whether ``path`` still loads (dlopen, in a process of its own: a broken library may crash it)."""
    probe = "import ctypes, sys; ctypes.CDLL(sys.argv[1])"
    return subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True).returncode == 0


def strip_symbols(libraries: list[Path]) -> tuple[int, list[Path]]:
    """Strip each library that has a symbol table; returns the bytes freed and the libraries left unstripped
    because the stripped copy did not load."""
    freed, kept = 0, []
    for lib in libraries:
        copy = lib.with_name(lib.name + ".stripped")
        shutil.copy2(lib, copy)
        subprocess.run(["strip", "--strip-unneeded", str(copy)], check=True)
        saved = lib.stat().st_size - copy.stat().st_size
        if saved <= 0:
            copy.unlink()
            continue
        original = lib.with_name(lib.name + ".orig")
        lib.rename(original)
        copy.rename(lib)
        if loads(lib):
            original.unlink()
            freed += saved
        else:
            lib.unlink()
            original.rename(lib)
            kept.append(lib)
    return freed, kept


def _dynamic(path: Path) -> tuple[set[str], str, bool]:
    """(NEEDED entries, SONAME, whether it defines a Python module's PyInit_) of an ELF file."""
    section = subprocess.run(["readelf", "-dW", "--dyn-syms", str(path)], capture_output=True, text=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^]]+)\]", section))
    soname = re.search(r"\(SONAME\)\s+Library soname: \[([^]]+)\]", section)
    return needed, soname.group(1) if soname else "", " PyInit_" in section


def unreferenced_libraries(root: Path, libraries: list[Path]) -> list[Path]:
    """Libraries named lib*.so* that define no Python module, that no ELF file needs, and whose name (up to
    ``.so``) appears in no other file of the venv (a dlopen by name), dist-info records aside."""
    info = {lib: _dynamic(lib) for lib in libraries}
    needed = set().union(*(n for n, _, _ in info.values()))
    candidates = {lib: lib.name.split(".so")[0] for lib, (_, soname, module) in info.items()
                  if lib.name.startswith("lib") and not module and lib.name not in needed and soname not in needed}
    if not candidates:
        return []
    pattern = re.compile(b"(" + b"|".join(re.escape(s.encode()) for s in set(candidates.values())) + b")(?![A-Za-z0-9_])")
    named: dict[str, set[Path]] = {}
    for path in root.rglob("*"):
        if path.is_file() and not path.is_symlink() and ".dist-info" not in str(path):
            for hit in set(pattern.findall(path.read_bytes())):
                named.setdefault(hit.decode(), set()).add(path)
    return sorted(lib for lib, stem in candidates.items() if not named.get(stem, set()) - {lib})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drop", nargs="*", default=[], help="distributions that no service imports")
    args = parser.parse_args()
    root = Path(sysconfig.get_paths()["purelib"])
    dists = {canonicalize_name(d.metadata["Name"]): d for d in metadata.distributions(path=[str(root)])}

    gone = dropped_closure(dists, {canonicalize_name(n) for n in args.drop})
    freed = sum(uninstall(dists.pop(name), Path(sys.prefix)) for name in sorted(gone))
    unmet = unmet_requirements(dists)
    print(f"slim_venv: dropped {len(gone)} distributions ({freed / 1e6:.0f} MB): {', '.join(sorted(gone))}")
    print("slim_venv: requirements left unmet (all dropped on purpose): "
          + ", ".join(f"{who} -> {what}" for who, what in unmet))
    wrong = [(who, what) for who, what in unmet if what not in gone]
    if wrong:
        sys.exit(f"slim_venv: unmet requirements on distributions that were not dropped: {wrong}")

    print(f"slim_venv: files no import loads: {remove_no_run_time_files(root) / 1e6:.0f} MB")
    freed, kept = strip_symbols(shared_objects(root))
    print(f"slim_venv: symbol tables: {freed / 1e6:.0f} MB; left unstripped (did not load stripped): "
          + (", ".join(str(p.relative_to(root)) for p in kept) or "none"))
    unused = unreferenced_libraries(root, shared_objects(root))
    size = sum(p.stat().st_size for p in unused)
    for lib in unused:
        lib.unlink()
    print(f"slim_venv: unreferenced libraries ({size / 1e6:.0f} MB): "
          + (", ".join(str(p.relative_to(root)) for p in unused) or "none"))


if __name__ == "__main__":
    main()
