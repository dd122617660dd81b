"""Readers for the toolbox reference outputs in ``shared/reference/acf_toolbox`` (parity checks of the port).

Layout (see that folder's README): ``<variant>/<name>/`` with ``image.mat`` (exact only), ``detections.mat``
(``bbs`` n x 5 final boxes, ``raw`` m x 6 pre-NMS windows), ``pyramid_summary.json``, ``chns_scale1.mat`` and,
for three images, ``pyramid_all.mat`` and ``intermediates_scale1.mat``.

The Caltech models' set ``shared/reference/acf_toolbox_caltech/<model>/<variant>/<name>/`` has the same files
except ``image.mat`` (the inputs are the INRIA set's) and adds ``chns_scale1_scanned.mat`` (LDCF: scale 1 after
the filters and the halving) for three images; :func:`caltech_reference_cases` reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

REFERENCE_PARTS = ("reference", "acf_toolbox")
TOOLBOX_MODEL_PARTS = ("models", "toolbox", "AcfInriaDetector.mat")
CALTECH_REFERENCE_PARTS = ("reference", "acf_toolbox_caltech")
CALTECH_MODELS = ("AcfCaltech+", "LdcfCaltech")


def toolbox_model_parts(name: str) -> tuple[str, ...]:
    """Path parts (below the shared root) of the toolbox model ``name``, e.g. ``"LdcfCaltech"``."""
    return ("models", "toolbox", f"{name}Detector.mat")


def _loadmat(path: Path) -> dict:
    import scipy.io

    return scipy.io.loadmat(str(path))


@dataclass(frozen=True)
class ReferenceCase:
    """One reference image of one build variant ('exact' or 'sse')."""

    root: Path  # the reference folder (``.../reference/acf_toolbox`` or ``.../acf_toolbox_caltech/<model>``)
    variant: str
    name: str
    image_root: Path | None = None  # the folder whose ``exact/<name>/image.mat`` holds the input (None: root)

    @property
    def folder(self) -> Path:
        return self.root / self.variant / self.name

    def summary(self) -> dict:
        return json.loads((self.folder / "pyramid_summary.json").read_text())

    @property
    def ok(self) -> bool:
        """Whether acfDetect succeeded on this image (it errors on images smaller than the model)."""
        return self.summary()["status"] == "ok"

    def image(self) -> np.ndarray:
        """The exact uint8 input array (shared by both variants; stored in ``exact/``)."""
        return _loadmat((self.image_root or self.root) / "exact" / self.name / "image.mat")["I"]

    def detections(self) -> np.ndarray:
        """Final boxes ``(n, 5)`` float64 ``[x y w h score]``."""
        if not self.ok:
            return np.zeros((0, 5))
        return _loadmat(self.folder / "detections.mat")["bbs"].reshape(-1, 5).astype(np.float64)

    def raw(self) -> np.ndarray:
        """Pre-NMS windows ``(m, 6)`` float64 ``[scale_index x y w h score]``."""
        if not self.ok:
            return np.zeros((0, 6))
        return _loadmat(self.folder / "detections.mat")["raw"].reshape(-1, 6).astype(np.float64)

    def chns_scale1(self) -> np.ndarray | None:
        path = self.folder / "chns_scale1.mat"
        return _loadmat(path)["chns1"] if path.exists() else None

    def chns_scale1_scanned(self) -> np.ndarray | None:
        """LDCF only: scale 1 after the filters and the halving, ``h x w x 40`` (what the cascade scans)."""
        path = self.folder / "chns_scale1_scanned.mat"
        return _loadmat(path)["chns1_scanned"] if path.exists() else None

    def pyramid_all(self) -> list[np.ndarray] | None:
        path = self.folder / "pyramid_all.mat"
        if not path.exists():
            return None
        d = _loadmat(path)
        return [d[k] for k in sorted(k for k in d if k.startswith("data_"))]

    def intermediates(self) -> dict | None:
        path = self.folder / "intermediates_scale1.mat"
        return _loadmat(path) if path.exists() else None


def reference_cases(root: Path, variant: str = "exact") -> list[ReferenceCase]:
    """All reference images of ``variant``, sorted by name."""
    folder = root / variant
    return [ReferenceCase(root, variant, p.name) for p in sorted(folder.iterdir()) if p.is_dir()]


def caltech_reference_cases(shared: Path, model: str, variant: str = "exact") -> list[ReferenceCase]:
    """All reference images of one Caltech model (``"AcfCaltech+"`` or ``"LdcfCaltech"``) and variant.

    ``chns_scale1.mat`` is stored under ``AcfCaltech+/exact`` only (the pyramid is the same for both models),
    so :meth:`ReferenceCase.chns_scale1` of an LDCF case returns None.
    """
    root = shared.joinpath(*CALTECH_REFERENCE_PARTS, model)
    image_root = shared.joinpath(*REFERENCE_PARTS)
    return [replace(c, image_root=image_root) for c in reference_cases(root, variant)]
