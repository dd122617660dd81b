"""Options that several offline commands share, defined once so each concept has one name, one meaning and one
help everywhere: the input source (positional ``INPUT``), ``--acf-model``, and ``--verifier-model`` /
``--verifier-mode`` / ``--no-verifier``."""

from __future__ import annotations

import argparse
from typing import Any

from pdnav_core.paths import shared_root

ACF_MODEL_HELP = ("ACF detector: 'default' (shipped: 100-px and 50-px models on one pyramid, people from 50 px), "
                  "'large' (the 100-px model alone, from 100 px), 'upsampled' (it with one upsampled octave, from "
                  "50 px, ~5x the time), 'small' (the 50-px model alone), LARGE.npz+SMALL.npz, a pdnav .npz or a "
                  "toolbox .mat")
VERIFIER_MODEL_HELP = "CNN verifier weights: 'default' (shipped) or a .pt from pdnav train verifier"
INPUT_HELP = "image file, folder of images (sorted by name), MOT sequence folder (img1/) or video"


def shared_default(*parts: str) -> str:
    """A default under the shared data folder, resolved now so that ``--help`` shows it (``$PDNAV_SHARED``, else
    ``../shared``); whether it exists is checked when it is read."""
    return str(shared_root().joinpath(*parts))


def add_input(parser: argparse.ArgumentParser, help: str = INPUT_HELP, default: str | None = None) -> None:
    """The command's input source as the positional ``INPUT``; optional when ``default`` is given."""
    if default is None:
        parser.add_argument("input", metavar="INPUT", help=help)
    else:
        parser.add_argument("input", metavar="INPUT", nargs="?", default=default, help=help)


def add_acf_model(parser: argparse.ArgumentParser, help: str = ACF_MODEL_HELP) -> None:
    """``--acf-model``: the ACF detector's model."""
    parser.add_argument("--acf-model", default="default", help=help)


def add_verifier_model(parser: argparse.ArgumentParser, help: str = VERIFIER_MODEL_HELP) -> None:
    """``--verifier-model``: the CNN verifier's weights."""
    parser.add_argument("--verifier-model", default="default", help=help)


def add_verifier_options(parser: argparse.ArgumentParser, no_verifier_help: str) -> None:
    """``--no-verifier``, ``--verifier-model`` and ``--verifier-mode``: whether and how the CNN verifier filters the
    ACF proposals."""
    parser.add_argument("--no-verifier", action="store_true", help=no_verifier_help)
    add_verifier_model(parser)
    parser.add_argument("--verifier-mode", choices=("paper", "fused"), default=None,
                        help="paper: ACF score >= T, then CNN yes/no; fused: every proposal rescored from ACF score "
                             "and CNN; None = the mode stored with the weights")


def load_verifier_of(args: argparse.Namespace, threshold: float | None = None) -> Any:
    """The verifier :func:`add_verifier_options` asked for (a ``pdnav_core.verifier.Verifier``), or None with
    ``--no-verifier``."""
    if args.no_verifier:
        return None
    from pdnav_core.verifier import load_verifier

    return load_verifier(args.verifier_model, mode=args.verifier_mode, threshold=threshold)
