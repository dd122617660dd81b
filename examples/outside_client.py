"""An outside client of a running pdnav pipeline that uses only zenoh and msgpack (no pdnav imports).

It subscribes to the tracks and the plan, waits for a planner's liveliness token, publishes a goal and
waits for a plan made for that goal.
Prints one JSON line and exits 0 on success, 1 on timeout. See docs/WIRE_SCHEMA.md for the messages.

    python examples/outside_client.py --connect tcp/127.0.0.1:7447 --goal 8,12 --site demo

The site defaults to $PDNAV_SITE, else "default" (`pdnav run`); docker-compose.yml runs site "demo". On a timeout
it names the sites whose planner it did find, so a wrong --site says so.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import msgpack
import zenoh

SCHEMA_VERSION = 1


def planner_sites(session: zenoh.Session, prefix: str) -> set[str]:
    """The sites where a planner instance holds its liveliness token (``<prefix>/<site>/alive/planner/<id>``)."""
    replies = session.liveliness().get(f"{prefix}/*/alive/planner/*", timeout=1.0)
    return {str(reply.ok.key_expr).split("/")[1] for reply in replies if reply.ok is not None}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint")
    parser.add_argument("--site", default=os.environ.get("PDNAV_SITE", "default"), help="pdnav site")
    parser.add_argument("--prefix", default="pdnav", help="key prefix")
    parser.add_argument("--goal", default="8,12", help="goal x,y in metres, map frame")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait")
    args = parser.parse_args()
    gx, gy = (float(v) for v in args.goal.split(","))
    root = f"{args.prefix}/{args.site}"

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")

    lock = threading.Lock()
    seen = {"tracks": 0, "track_ids": set(), "plans": 0, "plan_for_goal": None, "bad": 0}

    def decode(sample: zenoh.Sample, expected: str) -> dict | None:
        try:
            msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        except (ValueError, TypeError):
            msg = None
        if not isinstance(msg, dict) or msg.get("v") != SCHEMA_VERSION or msg.get("type") != expected:
            with lock:
                seen["bad"] += 1
            return None
        return msg

    def on_tracks(sample: zenoh.Sample) -> None:
        msg = decode(sample, "tracks")
        if msg is not None:
            with lock:
                seen["tracks"] += 1
                seen["track_ids"].update(t["id"] for t in msg["tracks"])

    def on_plan(sample: zenoh.Sample) -> None:
        msg = decode(sample, "plan")
        if msg is None:
            return
        with lock:
            seen["plans"] += 1
            goal = msg["goal"][0] if msg["goal"] else None
            if goal is not None and abs(goal[0] - gx) < 1e-6 and abs(goal[1] - gy) < 1e-6:
                seen["plan_for_goal"] = {"status": msg["status"], "waypoints": len(msg["waypoints"]),
                                         "cost": msg["cost"], "reason": msg["reason"]}

    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"outside_client: cannot reach the router at {args.connect}: {exc}", file=sys.stderr)
        return 1
    with session:
        subs = [session.declare_subscriber(f"{root}/tracks", on_tracks),
                session.declare_subscriber(f"{root}/robot/plan", on_plan)]
        goal_pub = session.declare_publisher(f"{root}/robot/goal", congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE)
        deadline = time.time() + args.timeout
        sites: set[str] = set()
        while time.time() < deadline and args.site not in sites:
            sites = planner_sites(session, args.prefix)
            time.sleep(0.2)  # a goal sent before the planner subscribes would be missed
        goal_pub.put(msgpack.packb({"v": SCHEMA_VERSION, "type": "goal", "stamp": time.time(), "x": gx, "y": gy}))
        while time.time() < deadline and seen["plan_for_goal"] is None:
            time.sleep(0.1)
        for sub in subs:
            sub.undeclare()
    with lock:
        result = {"tracks_messages": seen["tracks"], "track_ids": len(seen["track_ids"]), "plans": seen["plans"],
                  "plan_for_goal": seen["plan_for_goal"], "bad_messages": seen["bad"]}
    print(json.dumps(result))
    if args.site not in sites:
        print(f"outside_client: no planner on site {args.site!r}; planners found on: {sorted(sites) or 'none'}",
              file=sys.stderr)
    return 0 if result["plan_for_goal"] is not None and result["tracks_messages"] else 1


if __name__ == "__main__":
    sys.exit(main())
