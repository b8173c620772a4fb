"""`omniguide bench studio`: from a slider change to the scene update, on the server and in
Chromium.

A real StudioApp on a real viser server (port 0) with the default scene, policy and session.
Server side: a guidance slider is changed as a GUI callback would change it, and the clock stops
when the worker has sent the new trajectories and arrows (the first preview, a warm-up, is not
counted). With --browser (Debian's chromium and playwright, the test extra): the same slider moved
by key presses in a headless Chromium, timed in the page from the press to the preview's arrival
(studio.bench.browser), with the ghost arm shown (the default) and hidden.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from studio.bench import run_and_report


def browser_measure(app: Any, repeats: int) -> dict[str, Any]:
    """In-page latencies with the ghost arm shown (the studio's default), then hidden; and the
    floor: a probe slider whose callback only rewrites a line of text (no preview), the round
    trip through viser and the page alone."""
    from playwright.sync_api import sync_playwright

    from studio.bench.browser import CHROMIUM, CHROMIUM_FLAGS, slider_latencies, summary

    if not Path(CHROMIUM).exists():
        raise FileNotFoundError(f"{CHROMIUM}: missing; install it with apt-get install -y chromium")
    results: dict[str, Any] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(120_000)
            page.goto(f"http://127.0.0.1:{app.server.get_port()}")
            page.get_by_text("Connected").wait_for()
            app.worker.wait_idle(60)
            for ghost in (True, False):
                app.watch.ghost_toggle.value = ghost
                app.worker.wait_idle(60)
                time.sleep(1.0)  # the page draws the change
                lat = slider_latencies(
                    page, "λ collision", repeats, lambda: app.worker.wait_idle(60)
                )
                results["ghost_shown" if ghost else "ghost_hidden"] = summary(lat)
            echoes = [0]
            probe = app.server.gui.add_slider("latency probe", 0, 1000, 1, 0)
            echo = app.server.gui.add_markdown("Probe 0")

            def answer(_: Any) -> None:
                echoes[0] += 1
                echo.content = f"Probe {echoes[0]}"

            probe.on_update(answer)
            page.get_by_text("Probe 0").wait_for()
            lat = slider_latencies(page, "latency probe", repeats, lambda: None, line="Probe ")
            results["gui_round_trip"] = summary(lat)
        finally:
            browser.close()
    return results


def measure(repeats: int, browser: bool = False) -> dict[str, Any]:
    import viser

    from studio.app.app import StudioApp
    from studio.policies.checkpoint import load_policy

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    with tempfile.TemporaryDirectory() as folder:
        app = StudioApp(server, load_policy(), session_path=Path(folder) / "session.json")
        try:
            app.worker.wait_idle(120)  # the default session: its scene's config, placed
            latencies = []
            for k in range(repeats):
                start = time.perf_counter()
                app.set_knob("collision_weight", 1.0 + 0.01 * (k + 1))
                app.worker.wait_idle(60)
                latencies.append((app.last_sent - start) * 1e3)
            parts = app.preview.timings if app.preview is not None else {}
            in_browser = browser_measure(app, repeats) if browser else None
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
        "browser_slider_to_preview_ms": in_browser,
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
    for what, seen in (report.get("browser_slider_to_preview_ms") or {}).items():
        figures = (
            f"median {seen['median']:.0f} ms (p90 {seen['p90']:.0f}, min {seen['min']:.0f}, "
            f"max {seen['max']:.0f}) over {report['repeats']} changes"
        )
        if what == "gui_round_trip":
            print(f"in Chromium, a slider whose callback only rewrites a text line: {figures}")
            continue
        verdict = "met" if seen["median"] <= report["target_ms"] else "missed"
        print(
            f"in Chromium, {what.replace('_', ' ')}: key press -> preview in the page: "
            f"{figures}; target {verdict}"
        )


def main(json_path: str | None, repeats: int, overwrite: bool, browser: bool = False) -> int:
    return run_and_report(lambda: measure(repeats, browser), show, json_path, overwrite)
