"""``pdnav record OUT.mcap`` and ``pdnav replay INPUT``: pdnav traffic to and from MCAP files
(see pdnav_core/recording.py for the file layout, services/recorder.py and services/replayer.py); their command
lines are generated from the services' configs (pdnav.cli.config_args)."""

from __future__ import annotations

import argparse

from pdnav.cli.config_args import config_command
from services import recorder, replayer

COMMANDS = {
    "record": (recorder.RecorderConfig, recorder.serve,
               "record every pdnav message (or --keys) of a site to an MCAP file",
               "Subscribes to the site's keys and writes each message to MCAP: a channel per key, the receive "
               "time, the payloads (msgpack as on the wire, or JSON for Foxglove with --encoding json) and a "
               "JSON-schema description of each message type."),
    "replay": (replayer.ReplayerConfig, replayer.serve,
               "publish an MCAP recording again with its original timing",
               "Publishes the messages of a `pdnav record` file on Zenoh with the recorded timing (scaled by "
               "--rate), so any service can be tested against a recording."),
}
"""Command -> (the service's config, its serve function, one-line help, description)."""


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    for name, (config, serve, help_text, description) in COMMANDS.items():
        config_command(groups["top"].add_parser(name, help=help_text, description=description), config, serve)
