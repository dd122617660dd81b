"""A stand-in for one open viewer page, so ``pdnav bench pipeline --viewer`` and ``pdnav bench soak`` measure the
viewer under the load a browser tab puts on it."""

from __future__ import annotations

import json
import threading


class PagePoller:
    """Stands in for one open viewer page: on a thread, fetches ``api/state`` and then the frame it names, as
    viewer.js does, ``period`` seconds after each round."""

    def __init__(self, url: str, period: float = 0.1) -> None:
        self.url = url.rstrip("/") + "/"
        self.period = period
        self.rounds = 0
        self.frames = 0
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="viewer:page", daemon=True)
        self._thread.start()

    def _get(self, path: str) -> bytes:
        import urllib.request

        with urllib.request.urlopen(self.url + path, timeout=5) as reply:
            return reply.read()

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            try:
                state = json.loads(self._get("api/state"))
                for cam in state["cameras"]:
                    if cam.get("frame"):
                        self._get(cam["frame"])
                        self.frames += 1
                self.rounds += 1
            except OSError:
                self.failures += 1  # not up yet, or a frame that left the buffer: the page retries too

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
