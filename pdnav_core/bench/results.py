"""Results files: what one benchmark run measured, where, when and how to run it again.

Each ``pdnav bench <name>`` run replaces ``<dir>/<name>.json`` (default dir: ``results/`` in the checkout) with
the command line that reproduces it (every option spelled out), the date, the checkout's commit, the machine's
facts (CPU, cores, load average: timings move with them) and the figures. Figures live in these files, which the
README cites, rather than in docstrings, where nothing keeps them current.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

from pdnav_core.paths import REPO_ROOT

RESULTS_DIR = REPO_ROOT / "results"
#: CPU features that change the timings of the int8 verifier and the numba kernels.
CPU_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8", "asimd")
#: Libraries whose version is recorded when the benchmark has imported them.
LIBRARIES = ("numpy", "numba", "cv2", "torch", "onnxruntime", "scipy", "filterpy")


def _cpu() -> tuple[str, list[str]]:
    """The CPU's model name and which of :data:`CPU_FLAGS` it has (Linux ``/proc/cpuinfo``; else platform's)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine(), []
    model, flags = "", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Model", "CPU part") and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = set(value.split())
    return model or platform.machine(), [f for f in CPU_FLAGS if f in flags]


def machine_facts() -> dict[str, Any]:
    """CPU model and features, cores (present and usable), load average, OS, Python and library versions."""
    model, flags = _cpu()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 0
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = []
    versions = {name: str(getattr(sys.modules[name], "__version__", "")) for name in LIBRARIES if name in sys.modules}
    return {"cpu": model, "cpu_flags": flags, "cores": os.cpu_count(), "usable_cores": usable, "load_average": load,
            "platform": platform.platform(), "python": platform.python_version(), "libraries": versions}


def _commit() -> str:
    """The checkout's commit (``+dirty`` with uncommitted changes), or "" outside a git checkout."""
    if not (REPO_ROOT / ".git").exists():
        return ""
    try:
        head = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def command_line(name: str, options: Mapping[str, Any]) -> str:
    """``pdnav bench <name>`` with every option: ``{"repeats": 30, "no_compile": False}`` -> ``--repeats 30``
    (a true flag is written bare, a false one or None left out; ``input`` is the positional INPUT)."""
    words = ["pdnav", "bench", name]
    for key, value in options.items():
        if key == "input":
            words.insert(3, str(value))
            continue
        flag = "--" + key.replace("_", "-")
        if value is True:
            words.append(flag)
        elif value is not None and value is not False:
            words += [flag, str(value)]
    return shlex.join(words)


def write_results(name: str, figures: Mapping[str, Any], options: Mapping[str, Any],
                  out_dir: Path = RESULTS_DIR) -> Path:
    """Write ``out_dir/<name>.json`` for one run of ``pdnav bench <name>`` with ``options`` (option -> value);
    returns its path."""
    record = {
        "bench": name,
        "command": command_line(name, options),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": _commit(),
        "machine": machine_facts(),
        "figures": dict(figures),
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    return path
