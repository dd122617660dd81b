"""MOTChallenge text files: detections (``det.txt``), ground truth (``gt.txt``) and tracker results; the one
reader and writer of them (``pdnav detect``, ``pdnav track``, ``pdnav eval``).

Every line is comma separated: ``frame, id, x, y, w, h, score_or_flag, a, b, c`` (x, y are 1-based pixel
coordinates of the box's top-left corner). Detections use id -1 and -1 for the last three fields; results of
world-floor tracking put the floor position in the MOTChallenge world columns (``..., X, Y, 0``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError

MOT_COLUMNS = 10


def read_mot(path: str | Path, min_columns: int = 6) -> np.ndarray:
    """All rows of a MOT text file as an ``(n, k)`` float64 array (k = the file's column count, padded with -1).

    Blank lines are skipped; commas or whitespace separate values. A line with fewer than ``min_columns``
    values or a non-numeric value raises InputError naming the file and line; NaN/inf values are rejected too.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"MOT file not found: {path}")
    rows: list[list[float]] = []
    with path.open("r", encoding="utf-8", errors="replace") as f:
        for no, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            parts = [p for p in text.replace(",", " ").split()]
            try:
                values = [float(p) for p in parts]
            except ValueError:
                raise InputError(f"{path}:{no}: non-numeric value in MOT line {text!r}") from None
            if len(values) < min_columns:
                raise InputError(f"{path}:{no}: {len(values)} values, a MOT line needs at least {min_columns}")
            if not np.isfinite(values).all():
                raise InputError(f"{path}:{no}: NaN or inf in MOT line {text!r}")
            rows.append(values)
    if not rows:
        return np.zeros((0, MOT_COLUMNS))
    width = max(len(r) for r in rows)
    out = np.full((len(rows), width), -1.0)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def read_detections(path: str | Path) -> dict[int, np.ndarray]:
    """``{frame: (n, 5) [x, y, w, h, score]}`` from a MOT detection (or ground-truth) file, lines
    ``frame,id,x,y,w,h,score[,...]`` (``id`` ignored); InputError unless frames are positive integers."""
    rows = read_mot(path, min_columns=7)
    if np.any(rows[:, 0] != np.round(rows[:, 0])) or np.any(rows[:, 0] < 1):
        raise InputError(f"{path}: frame numbers must be positive integers")
    frames = rows[:, 0].astype(int)
    return {int(f): rows[frames == f, 2:7].copy() for f in np.unique(frames)}


def det_rows(frame: int, boxes: np.ndarray) -> np.ndarray:
    """``(n, 5)`` ``[x, y, w, h, score]`` boxes of one frame -> ``(n, 6)`` ``[frame, x, y, w, h, score]`` rows."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 5)
    return np.concatenate([np.full((boxes.shape[0], 1), float(frame)), boxes], axis=1)


def _check_rows(rows: np.ndarray, width: int, what: str) -> np.ndarray:
    rows = np.asarray(rows, np.float64)
    if rows.size == 0:
        return rows.reshape(0, width)
    if rows.ndim != 2 or rows.shape[1] != width:
        raise InputError(f"{what} rows must be (n, {width}), got shape {rows.shape}")
    if not np.isfinite(rows).all():
        raise InputError(f"{what} rows contain NaN or inf")
    return rows


def _write(path: str | Path, lines) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as f:
        f.writelines(lines)
    return path


def write_mot_det(path: str | Path, rows: np.ndarray) -> Path:
    """Write detections ``(n, 6)`` ``[frame, x, y, w, h, score]`` as ``frame,-1,x,y,w,h,score,-1,-1,-1`` lines."""
    rows = _check_rows(rows, 6, "detection")
    return _write(path, (f"{int(fr)},-1,{x:.3f},{y:.3f},{w:.3f},{h:.3f},{s:.4f},-1,-1,-1\n"
                         for fr, x, y, w, h, s in rows))


def write_mot_results(path: str | Path, rows: np.ndarray, world: np.ndarray | None = None) -> Path:
    """Write tracks ``(n, 7)`` ``[frame, id, x, y, w, h, score]`` as ``frame,id,x,y,w,h,score,-1,-1,-1`` lines, or
    with ``world`` (``(n, 2)`` floor positions X, Y in m) as ``frame,id,x,y,w,h,score,X,Y,0``."""
    rows = _check_rows(rows, 7, "result")
    if world is None:
        tails = ["-1,-1,-1"] * len(rows)
    else:
        world = _check_rows(world, 2, "world position")
        if len(world) != len(rows):
            raise InputError(f"{len(rows)} result rows but {len(world)} world positions")
        tails = [f"{wx:.4f},{wy:.4f},0" for wx, wy in world]
    return _write(path, (f"{int(fr)},{int(tid)},{x:.3f},{y:.3f},{w:.3f},{h:.3f},{s:.4f},{tail}\n"
                         for (fr, tid, x, y, w, h, s), tail in zip(rows, tails)))
