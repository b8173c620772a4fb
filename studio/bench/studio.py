"""`omniguide bench studio`: from a slider change to the scene update being sent, no browser.

A real StudioApp on a real viser server (port 0) with the default scene, policy and session; a
guidance slider is changed as a GUI callback would change it, and the clock stops when the worker
has sent the new trajectories and arrows. The first preview (warm-up) is not counted.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from studio.bench import run_and_report


def measure(repeats: int) -> dict[str, Any]:
    import viser

    from studio.app.app import StudioApp
    from studio.policies.checkpoint import load_policy

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    with tempfile.TemporaryDirectory() as folder:
        app = StudioApp(server, load_policy(), session_path=Path(folder) / "session.json")
        try:
            app.worker.wait_idle(120)
            app.add_attractor((0.55, 0.15, 0.05))
            app.worker.wait_idle(60)
            latencies = []
            for k in range(repeats):
                start = time.perf_counter()
                app.set_knob("collision_weight", 1.0 + 0.01 * (k + 1))
                app.worker.wait_idle(60)
                latencies.append((app.last_sent - start) * 1e3)
            parts = app.preview.timings if app.preview is not None else {}
        finally:
            app.close()
            server.stop()
    return {
        "repeats": repeats,
        "slider_to_update_ms": {
            "median": statistics.median(latencies),
            "min": min(latencies),
            "max": max(latencies),
        },
        "last_preview_ms": parts,
        "target_ms": 100.0,
    }


def show(report: dict[str, Any]) -> None:
    lat = report["slider_to_update_ms"]
    parts = ", ".join(f"{k} {v:.0f}" for k, v in report["last_preview_ms"].items())
    verdict = "met" if lat["median"] <= report["target_ms"] else "missed"
    print(
        f"slider change -> scene update sent: median {lat['median']:.0f} ms "
        f"(min {lat['min']:.0f}, max {lat['max']:.0f}) over {report['repeats']} changes; "
        f"target <= {report['target_ms']:.0f} ms {verdict}\nlast preview: {parts} ms"
    )


def main(json_path: str | None, repeats: int, overwrite: bool) -> int:
    return run_and_report(lambda: measure(repeats), show, json_path, overwrite)
