"""Entry point of the ``pdnav`` command.

Subcommands are contributed by the modules of ``pdnav.cli``: each defines
``register(groups)``, where ``groups`` maps ``"top"`` to the top-level subparsers and ``"train"``,
``"eval"``, ``"bench"``, ``"export"``, ``"serve"`` to the subparsers of those command groups. A handler is set with
``parser.set_defaults(func=handler)``; it receives the parsed arguments and returns an exit code.
Handlers import heavy libraries (torch, zenoh) inside themselves, so ``pdnav --help`` stays fast.

Every parser is a :class:`PdnavParser`, so every ``--help`` shows each option's default (argparse's
``ArgumentDefaultsHelpFormatter``): help strings never restate a default by hand.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from typing import Any, Sequence

import pdnav.cli as cli_pkg
from pdnav_core.errors import PdnavError

#: Command groups: name -> (one-line help, description).
GROUPS = {
    "train": ("train a model (acf, verifier)",
              "Train a model: the ACF detector (acf), a copy of one with changed detection options (acf-modify) "
              "or the CNN verifier (verifier)."),
    "eval": ("evaluate detections or tracks against ground truth",
             "Score detections (detect), tracks (track) or verifier weights (verifier) against ground truth."),
    "bench": ("benchmarks that print timings, ending with one JSON line",
              "Time one part of pdnav or the whole pipeline; each benchmark prints its figures and ends with one "
              "JSON line."),
    "export": ("convert weights for fast inference (verifier: int8 ONNX) or recordings for ROS 2 (ros2)",
               "Convert trained weights for fast inference (verifier writes the int8 ONNX export next to the "
               "weights) or a recording into another tool's format (ros2: a ROS 2 bag)."),
    "serve": ("run one pipeline service as a process on Zenoh",
              "Run one pipeline service as a process on Zenoh (see docs/WIRE_SCHEMA.md for what each one "
              "subscribes to and publishes)."),
}


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's formatter that appends each option's default to its help, except to a required option's (it has
    none: the value must be given)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        return action.help if action.required else super()._get_help_string(action)


class PdnavParser(argparse.ArgumentParser):
    """An argument parser that shows every option's default in its help. ``add_subparsers`` makes its subparsers
    of the parser's own class, so this one setting reaches every parser of the tree, whichever module adds it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every contributed subcommand registered."""
    parser = PdnavParser(prog="pdnav", description="Pedestrian detection, tracking and human-aware planning: "
                                                   "offline commands on files and the pipeline services.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    top = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, argparse._SubParsersAction] = {"top": top}
    for name, (help_text, description) in GROUPS.items():
        sub = top.add_parser(name, help=help_text, description=description)
        groups[name] = sub.add_subparsers(dest="target", metavar="TARGET", required=True)
    for info in sorted(pkgutil.iter_modules(cli_pkg.__path__), key=lambda m: m.name):
        if info.name == "main":
            continue
        module = importlib.import_module(f"{cli_pkg.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(groups)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen handler; bad input exits with status 2 and a clear message."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except PdnavError as exc:
        print(f"pdnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
