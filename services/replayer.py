"""Replayer: publishes an MCAP recording (pdnav_core.recording) again on Zenoh with the original timing.

The file is read through once first, so a truncated or corrupt recording fails with a RecordingError
before anything is published. Keys are moved from the recorded ``<prefix>/<site>`` to this run's (so a
recording of site ``a`` can be replayed into site ``b``); ``--keys`` selects key expressions under the site
(Zenoh key-expression matching, e.g. ``cam/*/detections``). Robot and camera-info keys are published
reliably like their live publishers do, the rest as data (BLOCK, express). Payloads are sent unchanged,
so the messages keep their original time stamps. An empty recording publishes nothing and ends cleanly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pdnav_core.errors import ConfigError
from pdnav_core.recording import RecordingReader, ReplayClock, remap_key
from services.common import ServiceRuntime, WaitOptions, ZenohOptions
from services.config import group, option

CONTROL_KINDS = ("robot/", "/info")


@dataclass
class ReplayerConfig:
    """What ``pdnav replay`` runs with."""

    input: str = option(help="recording written by `pdnav record` (MCAP)", positional=True, metavar="INPUT")
    rate: float = option(1.0, "speed factor of the original timing: 2 = twice as fast, 0 = as fast as possible")
    keys: tuple[str, ...] = option(("**",), "key expressions under <prefix>/<site>/ to replay, e.g. "
                                            "'cam/*/detections' 'cam/*/info'; ** = everything", nargs="+",
                                   metavar="KEYEXPR")
    wait: WaitOptions = group(WaitOptions, "start")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        if self.rate < 0:
            raise ConfigError(f"--rate must be >= 0, got {self.rate}")


def _is_control(key: str) -> bool:
    return any(part in key for part in CONTROL_KINDS)


def serve(config: ReplayerConfig) -> int:
    import zenoh

    reader = RecordingReader(config.input)
    info = reader.check()
    rt = ServiceRuntime("replayer", config.zenoh)
    wanted = [zenoh.KeyExpr(f"{rt.keys.root}/{e.strip('/')}") for e in config.keys]
    moved = {t: remap_key(t, info.root, rt.keys.root) for t in info.counts}
    topics = [t for t, k in moved.items() if any(w.intersects(zenoh.KeyExpr(k)) for w in wanted)]
    total = sum(info.counts[t] for t in topics)
    rt.log.info("replaying %d of %d messages (%d keys) from %s at rate %g", total, info.messages, len(topics),
                config.input, config.rate)
    publishers: dict[str, object] = {}
    state = {"sent": 0, "samples": reader.samples(topics) if topics else iter(()), "clock": None}

    def step() -> bool:
        """Publish the next sample when it is due; True once the recording is spent."""
        if state["clock"] is None:
            config.wait.wait(rt)
            state["clock"] = ReplayClock(config.rate)
        sample = next(state["samples"], None)
        if sample is None:
            return True
        delay = state["clock"].due(sample.time) - time.time()
        if delay > 0 and rt.stop.wait(delay):
            return True
        key = moved[sample.key]
        pub = publishers.get(key)
        if pub is None:
            pub = publishers[key] = (rt.control_publisher if _is_control(key) else rt.data_publisher)(key)
        pub.put(sample.payload)
        state["sent"] += 1
        rt.stats.count("published")
        return False

    rt.run(until=step, poll=0.0)
    print(f"replayed {state['sent']} of {total} messages from {config.input}")
    return 0
