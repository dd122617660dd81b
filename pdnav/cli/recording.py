"""``pdnav record OUT.mcap`` and ``pdnav replay IN.mcap``: pdnav traffic to and from MCAP files
(see pdnav_core/recording.py for the file layout, services/recorder.py and services/replayer.py)."""

from __future__ import annotations

import argparse
import importlib

COMMANDS = {
    "record": ("recorder", "record every pdnav message (or --keys) of a site to an MCAP file",
               "Subscribes to the site's keys and writes each message to MCAP: a channel per key, the receive "
               "time, the payloads (msgpack as on the wire, or JSON for Foxglove with --encoding json) and a "
               "JSON-schema description of each message type."),
    "replay": ("replayer", "publish an MCAP recording again with its original timing",
               "Publishes the messages of a `pdnav record` file on Zenoh with the recorded timing (scaled by "
               "--rate), so any service can be tested against a recording."),
}


def _handler(module: str):
    def run(args: argparse.Namespace) -> int:
        return importlib.import_module(f"services.{module}").serve(args)

    return run


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    for name, (module, help_text, description) in COMMANDS.items():
        p = groups["top"].add_parser(name, help=help_text, description=description)
        importlib.import_module(f"services.{module}").add_args(p)
        p.set_defaults(func=_handler(module))
