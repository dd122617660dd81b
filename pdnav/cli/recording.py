"""``pdnav record OUT.mcap`` and ``pdnav replay INPUT``: pdnav traffic to and from MCAP files
(see pdnav_core/recording.py for the file layout, services/recorder.py and services/replayer.py); their command
lines are generated from the services' configs (pdnav.cli.config_args). ``pdnav convert INPUT --out OUT.mcap``
rewrites a recording in Foxglove's schemas (pdnav_core/foxglove) and ``pdnav export ros2 INPUT --out BAG`` as a
ROS 2 bag (pdnav_core/ros2_export.py)."""

from __future__ import annotations

import argparse

from pdnav.cli.config_args import config_command
from services import recorder, replayer

COMMANDS = {
    "record": (recorder.RecorderConfig, recorder.serve,
               "record every pdnav message (or --keys) of a site to an MCAP file",
               "Subscribes to the site's keys and writes each message to MCAP: a channel per key, the receive "
               "time, the payloads (msgpack as on the wire, or JSON with --encoding json) and a JSON-schema "
               "description of each message type; with --profile foxglove, Foxglove's well-known schemas instead "
               "(what the Foxglove app draws: images with boxes, people, robot, path, frames, map)."),
    "replay": (replayer.ReplayerConfig, replayer.serve,
               "publish an MCAP recording again with its original timing",
               "Publishes the messages of a `pdnav record` file on Zenoh with the recorded timing (scaled by "
               "--rate), so any service can be tested against a recording."),
}
"""Command -> (the service's config, its serve function, one-line help, description)."""


RECORDING_HELP = "recording written by `pdnav record` (MCAP, --profile pdnav)"
CALIBRATION_HELP = "calibration file placing the cameras; unset: from the recording's cam/*/info"


def _convert(args: argparse.Namespace) -> int:
    from pdnav_core.foxglove.bridge import scene_files
    from pdnav_core.foxglove.sink import convert_recording

    counts = convert_recording(args.input, args.out, *scene_files(args.calibration, args.map))
    print(f"wrote {sum(counts.values())} Foxglove messages on {len(counts)} topics to {args.out}")
    return 0


def _export_ros2(args: argparse.Namespace) -> int:
    from pdnav_core.geometry.calibration import load_calibrations
    from pdnav_core.ros2_export import export_ros2

    counts = export_ros2(args.input, args.out, load_calibrations(args.calibration) if args.calibration else None)
    print(f"wrote {sum(counts.values())} ROS 2 messages on {len(counts)} topics to {args.out}")
    return 0


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    for name, (config, serve, help_text, description) in COMMANDS.items():
        config_command(groups["top"].add_parser(name, help=help_text, description=description), config, serve)
    c = groups["top"].add_parser("convert", help="rewrite a pdnav recording in Foxglove's schemas",
                                 description="Writes a `pdnav record` recording again as a Foxglove one (what "
                                             "`pdnav record --profile foxglove` writes): camera images with boxes, "
                                             "scores and track ids, people, robot and path in 3D, the frame tree, "
                                             "the map, the services' stats; each message at its recorded time.")
    c.add_argument("input", metavar="INPUT", help=RECORDING_HELP)
    c.add_argument("--out", required=True, metavar="OUT.mcap", help="Foxglove MCAP file to write (overwritten)")
    c.add_argument("--map", default=None, help="ROS map YAML of the floor map, written as /pdnav/map; unset: no map")
    c.add_argument("--calibration", default=None, help=CALIBRATION_HELP)
    c.set_defaults(func=_convert)
    r = groups["export"].add_parser("ros2", help="write a pdnav recording as a ROS 2 bag (rosbag2, MCAP storage)",
                                    description="Writes a `pdnav record` recording as a ROS 2 bag folder with "
                                                "standard message types (sensor_msgs CompressedImage and "
                                                "CameraInfo, people_msgs People, visualization_msgs MarkerArray, "
                                                "nav_msgs Path, geometry_msgs PoseStamped, tf2_msgs TFMessage on "
                                                "/tf and /tf_static); no ROS install needed.")
    r.add_argument("input", metavar="INPUT", help=RECORDING_HELP)
    r.add_argument("--out", required=True, metavar="BAG", help="bag folder to create (must not exist)")
    r.add_argument("--calibration", default=None, help=CALIBRATION_HELP)
    r.set_defaults(func=_export_ros2)
