"""The README's picture of the live Foxglove view: one pipeline run on TUD-Stadtmitte (real time, looped) with the
viewer and the Foxglove server; 10 s in, a Foxglove client subscribes to every channel for 3 s and what it decoded
is written to OUT/foxglove_at_screenshot.json, then the viewer page (the same data in the project's own page:
no Foxglove app runs offline) is captured by headless Chromium as OUT/viewer.png.

    .venv/bin/python scripts/foxglove_screenshot.py OUT [--acf-model M]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path
from typing import Any

from pdnav.pipeline import DEMO_DIR, PipelineSpec, run_pipeline
from pdnav_core.bench.foxglove_client import FoxgloveClient
from pdnav_core.paths import shared_root
from services.common import free_port

SETTLE_S = 10.0
LISTEN_S = 3.0


def snapshot(url: str) -> dict[str, Any]:
    """What a Foxglove client subscribed to every channel for LISTEN_S seconds counted and last decoded."""
    client = FoxgloveClient(url)
    time.sleep(LISTEN_S)
    ann, people = client.decoded("/pdnav/cam0/annotations"), client.decoded("/pdnav/people")
    info = {"counts": client.counts, "boxes": len(ann.points) if ann else None,
            "labels": [t.text for t in ann.texts] if ann else None,
            "people": sorted(e.id for e in people.entities) if people else None}
    client.close()
    return info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for viewer.png and foxglove_at_screenshot.json")
    parser.add_argument("--acf-model", default="default", help="ACF model of the proposal service")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    viewer_port, foxglove_port = free_port(), free_port()
    state: dict[str, Any] = {"t0": None, "done": False}

    def tick(_launcher: Any, _probe: Any) -> None:
        state["t0"] = state["t0"] or time.time()
        if state["done"] or time.time() - state["t0"] < SETTLE_S:
            return
        state["done"] = True
        info = snapshot(f"ws://127.0.0.1:{foxglove_port}")
        subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        "--window-size=1400,900", "--virtual-time-budget=3000",
                        f"--screenshot={args.out / 'viewer.png'}", f"http://127.0.0.1:{viewer_port}/"], timeout=60, capture_output=True, check=True)
        (args.out / "foxglove_at_screenshot.json").write_text(json.dumps(info, indent=1))

    spec = PipelineSpec(input=str(shared_root() / "datasets" / "mot15" / "TUD-Stadtmitte"), out_dir=args.out / "run",
                        calibration=DEMO_DIR / "tud_stadtmitte_calibration.yaml",
                        map_yaml=DEMO_DIR / "tud_stadtmitte_map.yaml", start=(2.0, 1.0, 0.0), goal=(18.0, 12.0),
                        acf_model=args.acf_model, pace="realtime", loop=True, duration=22, site="shot", viewer=True,
                        viewer_port=viewer_port, foxglove=True, foxglove_port=foxglove_port)
    summary = run_pipeline(spec, on_tick=tick)
    print(f"frames tracked {summary['frames_tracked']}, fps {summary.get('fps', 0.0):.1f}; wrote {args.out}")


if __name__ == "__main__":
    main()
