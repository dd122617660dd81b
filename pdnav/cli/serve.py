"""``pdnav serve <service>``: one pipeline service as a process on Zenoh (see services/ and docs/WIRE_SCHEMA.md).

Each command line is generated from the service's config dataclass (pdnav.cli.config_args), so its options,
defaults and help are declared once, in the service.
"""

from __future__ import annotations

import argparse

from pdnav.cli.config_args import config_command
from services import foxglove, ingest, planner, proposal, tracker, verifier, viewer

SERVICES = {
    "ingest": (ingest.IngestConfig, ingest.serve,
               "camera ingest: video/folder/MOT sequence/device/RTSP -> cam/<camera>/frame + info"),
    "proposal": (proposal.ProposalConfig, proposal.serve,
                 "ACF proposals: cam/*/frame -> cam/<camera>/proposals (K workers share a stream)"),
    "verifier": (verifier.VerifierConfig, verifier.serve,
                 "CNN verifier: cam/*/proposals -> cam/<camera>/detections (K workers share a stream)"),
    "tracker": (tracker.TrackerConfig, tracker.serve,
                "world tracker: cam/*/detections + info + robot/pose -> tracks"),
    "planner": (planner.PlannerConfig, planner.serve,
                "human-aware planner: tracks + robot/pose + robot/goal -> robot/plan"),
    "viewer": (viewer.ViewerConfig, viewer.serve,
               "live web page: camera frames with boxes and track ids, floor view, service stats (reads only)"),
    "foxglove": (foxglove.FoxgloveConfig, foxglove.serve,
                 "Foxglove live view over its WebSocket protocol: images with boxes, people, robot, path, frames, "
                 "map, stats (reads only)"),
}
"""Service name -> (its config, its serve function, what it does)."""


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    for name, (config, serve, help_text) in SERVICES.items():
        config_command(groups["serve"].add_parser(name, help=help_text, description=help_text), config, serve)
