"""MOTChallenge sequences: a folder with ``img1/`` (the frames), ``seqinfo.ini`` (name, frame rate, length, image
size), and where present ``gt/gt.txt`` and ``det/det.txt``.

:class:`Sequence` reads ``seqinfo.ini`` once; every command and service that needs a sequence's frame rate,
length or image size asks it, so the file is parsed in one place. Fields the file lacks are None.
"""

from __future__ import annotations

import configparser
from dataclasses import dataclass
from pathlib import Path

from pdnav_core.errors import DataNotFoundError, InputError

SEQINFO = "seqinfo.ini"
IMAGE_DIR = "img1"


@dataclass(frozen=True)
class Sequence:
    """One MOTChallenge sequence folder and what its ``seqinfo.ini`` says (None where it is silent)."""

    root: Path
    name: str
    frame_rate: float | None = None
    length: int | None = None
    width: int | None = None
    height: int | None = None

    @staticmethod
    def is_sequence(path: str | Path) -> bool:
        """Whether ``path`` is a MOTChallenge sequence folder (it holds ``img1/`` or ``seqinfo.ini``)."""
        path = Path(path)
        return (path / IMAGE_DIR).is_dir() or (path / SEQINFO).is_file()

    @classmethod
    def open(cls, path: str | Path) -> Sequence:
        """The sequence in folder ``path``; DataNotFoundError when it is not a folder, InputError when its
        ``seqinfo.ini`` is unreadable or holds a non-numeric rate, length or size."""
        root = Path(path)
        if not root.is_dir():
            raise DataNotFoundError(f"sequence folder not found: {root}")
        ini = root / SEQINFO
        if not ini.is_file():
            return cls(root, root.name)
        parser = configparser.ConfigParser()
        try:
            parser.read(ini, encoding="utf-8")
            info = parser["Sequence"] if parser.has_section("Sequence") else {}
            return cls(root, info.get("name", root.name), _number(info, "frameRate", float),
                       _number(info, "seqLength", int), _number(info, "imWidth", int), _number(info, "imHeight", int))
        except (configparser.Error, ValueError) as exc:
            raise InputError(f"{ini}: {exc}") from None

    @property
    def image_dir(self) -> Path:
        return self.root / IMAGE_DIR

    @property
    def gt_path(self) -> Path:
        return self.root / "gt" / "gt.txt"

    def frame_count(self) -> int | None:
        """The number of frames: ``seqLength``, else the images in ``img1/``, else None."""
        if self.length is not None:
            return self.length
        if self.image_dir.is_dir():
            from pdnav_core.io.frames import list_images

            return len(list_images(self.image_dir))
        return None


def _number(info: configparser.SectionProxy | dict, key: str, kind: type) -> float | int | None:
    value = info.get(key)
    return None if value is None or value.strip() == "" else kind(value)
