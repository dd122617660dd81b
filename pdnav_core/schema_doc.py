"""docs/WIRE_SCHEMA.md, generated from the wire declaration in ``pdnav_core.schema``.

The message tables, the key table and the limits come from the declaration; the prose (conventions, keys,
time policy, limits, example) is the template below. ``python -m pdnav_core.schema_doc`` writes the file,
``--check`` exits 1 when the committed file differs (a test runs the same comparison).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from string import Template

from pdnav_core.schema import (DEFAULT_MAX_BOXES, DEFAULT_MAX_PIXELS, KEY_LAYOUT, MAX_CAMERAS, MAX_LIST_ITEMS,
                               MAX_MAP_ENTRIES, MAX_PAYLOAD_BYTES, MAX_TRACKS, MESSAGE_TYPES, SCHEMA_VERSION, Message,
                               Track)

DOC_PATH = Path(__file__).resolve().parents[1] / "docs" / "WIRE_SCHEMA.md"
"""Where the generated document lives in a checkout."""

TEMPLATE = Template(r"""# pdnav wire schema (version ${version})

Everything pdnav services exchange goes over [Eclipse Zenoh](https://zenoh.io) as **msgpack** maps. An outside
client (any language) needs only a Zenoh client library and a msgpack library: see
[`examples/outside_client.py`](../examples/outside_client.py), which imports nothing from pdnav.
This file is generated from the declaration in `pdnav_core/schema.py` (messages, fields, keys, limits) by
`python -m pdnav_core.schema_doc`, whose template holds the prose: edit those, not this file; a test fails when
the two differ.

## Conventions

- **Envelope**: every message is a msgpack map with `v` (int, the schema version, currently `${version}`) and `type`
  (str, the message type below), plus the message's fields. A receiver rejects any other version.
- **Time**: seconds since the Unix epoch (float, UTC), the wall clock of the host that set it. `stamp` of a
  frame is its capture time and is carried unchanged through proposals, detections and tracks, so
  `now - stamp` on any host with a synchronised clock is the pipeline latency.
- **Image boxes**: `[x, y, w, h, score]` in pixels of the source image, `x, y` the top-left corner,
  **1-based** (the image's top-left pixel is (1, 1): the ACF toolbox and MOTChallenge convention).
- **World**: metres in the site's `map` frame: the floor is z = 0, z up, x and y on the floor; angles in
  radians counter-clockwise from +x. Robot-mounted camera poses are in `base_link` (the robot's frame, x forward).
- **Binary**: msgpack `bin`; strings are UTF-8 `str`. Numbers may be msgpack int or float where float is
  stated; NaN and infinity are rejected.
- **Size limit**: payloads over **${max_payload_mib} MiB** (${max_payload_bytes} bytes) are rejected before unpacking (a 4K `bgr8`
  frame fits). Oversized, truncated or malformed payloads, a wrong version, a wrong `type` for the key, a
  missing or mistyped field, and a key whose camera disagrees with the message are each logged and counted
  by the receiving service (stats `errors["schema"]`), which keeps running. Further bounds: see *Limits*.

## Key expressions

All keys live under `<prefix>/<site>/`, default prefix `pdnav`, site `default` (options `--prefix`, `--site`,
or `PDNAV_PREFIX`, `PDNAV_SITE`). `<camera>`, `<service>` and `<instance>` are names of letters, digits,
`_`, `-`, `.`.

${key_table}

Watch `pdnav/<site>/alive/**` with a Zenoh liveliness subscriber (history on) to see instances come and
go; a killed process's token disappears when its session times out. A service declares its token only once
it has subscribed to all its inputs, so a message published after the token appears is received.

**Dropped frames.** Frame sequence numbers increase by one per captured frame. Under overload a stage keeps
only the newest frames, so some are never processed: each worker counts those of its share in its stats
`counters["dropped"]` and lists them in the `skipped` field of its next output, and the tracker counts every
frame that never reached it (its `dropped` is the end-to-end total; `late` counts frames that arrived after
a newer one was fused).

**Scaling a stage.** K proposal (or verifier) workers on one stream are started with `--workers K
--worker-index i`, i = 0..K-1: worker i processes the frames with `seq % K == i`, so no frame is processed
twice and, while the workers keep up, none is lost. With `--workers auto` (what `docker compose up --scale
proposal=K` uses) K and i follow the liveliness tokens of the service's running instances: K is their number,
i this instance's rank among their sorted ids, so membership changes as workers join or die. The tracker
restores each camera's sequence order (waiting at most `--reorder-window` seconds, default 0.15, for a
missing frame, and not at all for one listed in `skipped`). A verifier fed by several proposal workers sees
their outputs interleaved, so it declares a frame of its share lost only once 8 later ones arrived
(`--gap-patience`).

## Time policy

Capture stamps come from the camera hosts' clocks. The tracker judges them against its own clock and keeps
one time base per camera, so that no single message and no clock step stops a camera from being fused:

- **Future**: a `detections` message stamped more than `--max-future` (default 0.5 s) ahead of the tracker's
  clock is refused (tracker stats `counters["rejected_stamp_future"]`, logged).
- **Backwards**: one not after its camera's previous admitted stamp is refused (`rejected_stamp_backwards`).
- **Clock step**: refused messages of a camera are suspects. When 5 consecutive ones agree with each other
  (increasing stamps whose spacing matches their arrival spacing within 0.5 s), that camera's clock has
  stepped (either way): its time base is re-anchored so that the latest lands at its arrival time minus the
  camera's usual delay (the median of its recent ones), and its later stamps are corrected by the same offset.
  The step is logged with its size and counted in `counters["clock_step"]`; the camera is fused again after
  4 refused frames (0.27 s at 15 fps). One bad message among good ones is refused and moves nothing.
- `tracks.stamp` is always on the tracker's time line (a re-anchored camera's stamps corrected); no `tracks`
  message is published for a refused frame.
- Cameras are fused in stamp order; the reorder horizon never runs ahead of the tracker's clock, so a message
  just inside the tolerance cannot make the other cameras' frames `late`.
- **Sequence numbers**: per camera the tracker expects numbers from the next one up to 1000 past it. One outside
  that range is dropped and counted as `seq_jump` (ahead) or `late` (behind); 5 consecutive ones within 1000 of
  each other, or a lower number with a newer stamp, are a renumbered source (`restarted`), followed from there.
  So a gap never counts as more than 1000 drops (e.g. `seq` = 2^64-1 costs one `seq_jump`). Proposal and
  verifier workers likewise take a number more than 1000 of their own frames away from the highest seen for a
  restarted source, not for lost frames.
- **Counters**: every `service_stats` counter saturates at 2^63-1 and latencies are clipped to ±10^9 s, so stats
  always encode. The tracker also publishes `rejected_<reason>` for every reason it did not fuse something
  (`unknown_camera`, `bad_stamp`, `late`, `bad_shape`, `missing_robot_pose`, `bad_robot_pose`, and per box
  `non_finite_box`, `non_positive_size`, `low_score`, `ray_misses_floor`, `implausible_height`) and their total
  `rejected`.

Offline (`pdnav track` on files, no clock) stamps are trusted: there is no future check, and a backward step
is recovered from the stamps alone (5 agreeing messages continue one frame spacing after what was fused).

## Limits

A receiver checks these bounds before any work on a message (before decoding a JPEG, cropping or planning),
refuses a message over one with a log line naming it, counts the refusal in its stats `errors` under the
reason shown, and keeps going. The tracker, viewer and replay use the defaults.

| bound | default | option | counted as |
|---|---|---|---|
| pixels of a frame (`width` x `height` as declared, and as the JPEG header says, read without decoding) | ${max_pixels} (4096x2160, so UHD fits) | `--max-pixels` (proposal, verifier) | `frame_too_large` |
| the JPEG header's size differs from the declared `width` x `height` | - | - | `frame_size_mismatch` |
| boxes in one `proposals` or `detections` message (refused before they are parsed) | ${max_boxes} | `--max-boxes` (proposal, verifier) | `too_many_boxes` |
| a box with no pixel inside its image (`detections`: `width` x `height`; `proposals`: the attached frame's) | - | - | `box_outside` |
| entries of a list field (`skipped`, plan `waypoints`) | ${max_list_items} | - | `too_many_items` |
| tracks in one `tracks` message | ${max_tracks} | - | `too_many_items` |
| entries of a map field (`timing`, stats `counters`/`rates`/`latency`/`errors`, intrinsics) | ${max_map_entries} | - | `too_many_items` |
| cameras whose state one service keeps | ${max_cameras} | - | proposal, verifier: the camera heard of longest ago is forgotten (`counters["cameras_evicted"]`); tracker: a calibration for a ${max_cameras_next}th camera is refused (`too_many_cameras`); viewer: `--max-cameras` |

- A box that overlaps its image but reaches more than the image's own size past an edge is clipped to the
  image grown by its size on every side; other boxes are unchanged (a partly visible person's box may reach a
  little past the edge).
- Too many boxes are refused rather than truncated: a real frame has far fewer, so such a message comes from a
  broken or hostile producer and none of its boxes can be trusted. The proposal stage itself never sends more:
  when ACF finds more than `--max-boxes`, it keeps the best-scoring ones (`errors["boxes_truncated"]`).
- JPEGs are decoded ignoring EXIF orientation, so the image has the header's size.
- **Planner**: a goal or pose off the map, however far (e.g. (1e308, -1e308)), is answered once with a `plan`
  of status `invalid_request` (`errors["plan_request"]`), which replaces the previous plan (re-sent every
  second likewise); the goal is then dropped until a new one arrives. In `tracks`, a track farther than 10^7 m
  from the map origin is left out (`track_out_of_bounds`) and one faster than 50 m/s is planned around as a
  standing person (`track_too_fast`), counted once per message.

## Messages

${messages}
## Example (Python, no pdnav imports)

```python
import msgpack, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
with zenoh.open(conf) as session:
    def on_tracks(sample):
        msg = msgpack.unpackb(sample.payload.to_bytes())
        assert msg["v"] == ${version} and msg["type"] == "tracks"
        for t in msg["tracks"]:
            print(t["id"], t["x"], t["y"])
    session.declare_subscriber("pdnav/default/tracks", on_tracks)
    goal = {"v": ${version}, "type": "goal", "stamp": time.time(), "x": 8.0, "y": 12.0}
    session.put("pdnav/default/robot/goal", msgpack.packb(goal))
    time.sleep(5)
```
""")
"""The document's prose; ``${name}`` fields are filled from the declaration by ``render``."""


def _key_table() -> str:
    rows = ["| key | message | publisher | QoS |", "|---|---|---|---|"]
    for spec in KEY_LAYOUT:
        message = f"`{spec.message}`" if spec.message else "liveliness token (no payload)"
        rows.append(f"| `pdnav/<site>/{spec.key}` | {message} | {spec.publisher} | {spec.qos} |")
    return "\n".join(rows)


def _message_section(cls: type[Message]) -> str:
    summary = " ".join((cls.__doc__ or "").split())
    rows = [f"### `{cls.TYPE}`", "", summary, "", "| field | type | unit | meaning |", "|---|---|---|---|"]
    for f in cls.wire_fields():
        meaning = f.doc if f.required else f"{f.doc} (optional)"
        rows.append(f"| `{f.name}` | {f.kind.doc} | {f.unit or '-'} | {meaning} |")
    return "\n".join(rows) + "\n"


def render() -> str:
    """The whole document, from the declaration and the template."""
    messages = [*MESSAGE_TYPES.values(), Track]
    return TEMPLATE.substitute(
        version=SCHEMA_VERSION,
        max_payload_mib=MAX_PAYLOAD_BYTES // (1024 * 1024),
        max_payload_bytes=f"{MAX_PAYLOAD_BYTES:,}",
        max_pixels=f"{DEFAULT_MAX_PIXELS:,}",
        max_boxes=f"{DEFAULT_MAX_BOXES:,}",
        max_list_items=f"{MAX_LIST_ITEMS:,}",
        max_tracks=f"{MAX_TRACKS:,}",
        max_map_entries=f"{MAX_MAP_ENTRIES:,}",
        max_cameras=MAX_CAMERAS,
        max_cameras_next=MAX_CAMERAS + 1,
        key_table=_key_table(),
        messages="\n".join(_message_section(cls) for cls in messages),
    )


def main(argv: list[str] | None = None) -> int:
    """Write the document (default ``docs/WIRE_SCHEMA.md``), or with ``--check`` report whether it is current."""
    parser = argparse.ArgumentParser(prog="python -m pdnav_core.schema_doc", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DOC_PATH, help="document to write or check")
    parser.add_argument("--check", action="store_true", help="exit 1 when the document differs from the generated one")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.is_file() else ""
        if current != text:
            print(f"{args.out} is out of date: run python -m pdnav_core.schema_doc", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
