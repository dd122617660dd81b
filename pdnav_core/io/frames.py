"""Frame sources: one image, a folder of images, a MOTChallenge sequence, a video, or (through :func:`capture`)
a camera device or stream; the one frame layer of ``pdnav detect``, ``pdnav track``, ``pdnav eval`` and ingest.

:func:`open_source` opens a file input once (:class:`FrameSource`: its image files, frame rate and sequence);
its ``frames()`` yield ``(frame_number, rgb)`` with 1-based frame numbers and ``H x W x 3`` uint8 RGB arrays,
its ``images()`` what a live stream needs (unreadable images as values, a sequence's JPEG files untouched).
A folder's images are taken in name order (frame = 1-based position); a MOTChallenge sequence folder
(one holding ``img1/``) uses the images of ``img1/``. Unreadable or corrupt files raise clear errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.io.sequence import IMAGE_DIR, Sequence

IMAGE_EXTS = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".pnm", ".tif", ".tiff", ".webp"})
VIDEO_EXTS = frozenset({".mp4", ".avi", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".m4v", ".wmv"})


def read_image(path: str | Path) -> np.ndarray:
    """Decode an image file to ``H x W x 3`` uint8 RGB (gray images are replicated, alpha dropped)."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"image not found: {path}")
    data = np.fromfile(path, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise InputError(f"cannot decode image {path} (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def list_images(folder: str | Path) -> list[Path]:
    """The image files of ``folder`` (by extension, case-insensitive), sorted by name."""
    folder = Path(folder)
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS),
                  key=lambda p: p.name)


def images_under(folder: str | Path) -> list[Path]:
    """The image files of a dataset folder and its sub-folders, sorted by path; DataNotFoundError if none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataNotFoundError(f"image folder not found: {folder}")
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_EXTS)
    if not files:
        raise DataNotFoundError(f"no images in {folder}")
    return files


def frame_files(folder: str | Path) -> list[Path]:
    """Image files of a folder or of a MOTChallenge sequence (``img1/``), in frame order; InputError if none."""
    folder = Path(folder)
    if (folder / IMAGE_DIR).is_dir():
        folder = folder / IMAGE_DIR
    files = list_images(folder)
    if not files:
        raise InputError(f"no images ({', '.join(sorted(IMAGE_EXTS))}) in {folder}")
    return files


def capture(source: str | int, timeout: float = 0.0) -> Iterator[np.ndarray]:
    """RGB frames of a video file, camera device index or stream URL (OpenCV), until it ends.

    With ``timeout`` (seconds) a URL is opened with FFmpeg bounding the open and each read, so a stalled
    stream ends (and can be reopened) instead of blocking for good. InputError when it cannot be opened."""
    import cv2

    if timeout and isinstance(source, str):
        ms = max(1, round(timeout * 1000))
        cap = cv2.VideoCapture(source, cv2.CAP_FFMPEG,
                               [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])
    else:
        cap = cv2.VideoCapture(source)
    try:
        if not cap.isOpened():
            raise InputError(f"cannot open video {source} (corrupt, unsupported or unreachable)")
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _video_fps(path: Path) -> float | None:
    """The frame rate a video file declares (None when it declares none); InputError when it cannot be opened
    or holds no decodable frame."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"cannot open video {path} (corrupt, unsupported or unreachable)")
        if not cap.read()[0]:
            raise InputError(f"video {path} has no decodable frames")
        return cap.get(cv2.CAP_PROP_FPS) or None
    finally:
        cap.release()


@dataclass(frozen=True)
class FrameSource:
    """A file input, opened once: its image ``files`` in frame order (empty for a video), its frame rate
    (``seqinfo.ini``'s or the video's; None when it has none) and its MOTChallenge ``sequence`` if it is one."""

    path: Path
    files: tuple[Path, ...]
    fps: float | None
    sequence: Sequence | None

    def frames(self) -> Iterator[tuple[int, np.ndarray]]:
        """``(frame_number_1based, rgb_uint8)`` of every frame; InputError at an unreadable image."""
        if not self.files:
            yield from enumerate(capture(str(self.path)), start=1)
            return
        for i, f in enumerate(self.files, start=1):
            yield i, read_image(f)

    def images(self, raw_jpeg: bool = False) -> Iterator[np.ndarray | InputError | tuple[bytes, int, int]]:
        """Every frame for streaming: an RGB array, or the InputError of an unreadable image (so the caller can
        count it and go on), or with ``raw_jpeg`` a sequence's JPEG files as ``(bytes, width, height)``,
        passed on untouched (their size from ``seqinfo.ini``) instead of decoded and re-encoded."""
        if not self.files:
            yield from capture(str(self.path))
            return
        seq = self.sequence
        if (raw_jpeg and seq is not None and seq.width and seq.height
                and all(f.suffix.lower() in (".jpg", ".jpeg") for f in self.files)):
            for f in self.files:
                yield f.read_bytes(), seq.width, seq.height
            return
        for f in self.files:
            try:
                yield read_image(f)
            except InputError as exc:
                yield exc


def open_source(source: str | Path) -> FrameSource:
    """Open an image file, image folder, MOTChallenge sequence or video file; DataNotFoundError when it does
    not exist, InputError when a folder has no images or a video cannot be read."""
    path = Path(source)
    if not path.exists():
        raise DataNotFoundError(f"input not found: {path}")
    if path.is_dir():
        files = tuple(frame_files(path))
        seq = Sequence.open(path) if Sequence.is_sequence(path) else None
        return FrameSource(path, files, seq.frame_rate if seq else None, seq)
    if path.suffix.lower() in IMAGE_EXTS:
        return FrameSource(path, (path,), None, None)
    return FrameSource(path, (), _video_fps(path), None)


def iter_frames(source: str | Path) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_number_1based, rgb_uint8)`` from an image file, image folder, MOT sequence or video file."""
    yield from open_source(source).frames()
