"""``pdnav serve viewer``: the live web page of a running pipeline (see services/viewer.py)."""

from __future__ import annotations

import argparse

HELP = "live web page: camera frames with boxes and track ids, floor view, service stats (reads only)"


def _serve(args: argparse.Namespace) -> int:
    from services.viewer import serve

    return serve(args)


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    from services.viewer import add_args

    p = groups["serve"].add_parser("viewer", help=HELP, description=HELP)
    add_args(p)
    p.set_defaults(func=_serve)
