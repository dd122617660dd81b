"""Entry point of the ``pdnav`` command.

Subcommands are contributed by the modules of ``pdnav.cli``: each defines
``register(groups)``, where ``groups`` maps ``"top"`` to the top-level subparsers and ``"train"``,
``"eval"``, ``"bench"``, ``"export"``, ``"serve"`` to the subparsers of those command groups. A handler is set with
``parser.set_defaults(func=handler)``; it receives the parsed arguments and returns an exit code.
Handlers import heavy libraries (torch, zenoh) inside themselves, so ``pdnav --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from typing import Sequence

import pdnav.cli as cli_pkg
from pdnav_core.errors import PdnavError

GROUPS = {
    "train": "train a model (acf, verifier)",
    "eval": "evaluate detections or tracks against ground truth",
    "bench": "benchmarks that print timings, ending with one JSON line",
    "export": "convert trained weights for fast inference (verifier: int8 ONNX)",
    "serve": "run one pipeline service as a process on Zenoh",
}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every contributed subcommand registered."""
    parser = argparse.ArgumentParser(prog="pdnav", description="pedestrian detection, tracking and planning")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    top = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, argparse._SubParsersAction] = {"top": top}
    for name, help_text in GROUPS.items():
        sub = top.add_parser(name, help=help_text)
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
