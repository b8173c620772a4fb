"""The studio's latency as a person sees it: in Chromium, from a slider's key press to the preview
arriving in the page.

Both ends are stamped by the page's own clock: a capturing keydown listener at the press, and a
MutationObserver when the Watch folder's "Preview N" line changes. The painter sets that line
last in each preview's batch, and viser applies a batch in one frame, so it is on screen with the
trajectories and arrows. (viser's websocket runs in a Web Worker, so page-level frame events do
not see the messages themselves.)
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

PREVIEW_LINE = "Preview "  # studio.app.painter: "Preview N: … ms"
CHROMIUM = "/usr/bin/chromium"  # Debian's (apt-get install -y chromium); never `playwright install`
# Software WebGL: the machines this runs on have no GPU.
CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]

# Installs the two stamps; each preview line change after a press is recorded once. A second call
# replaces the first's listener and observer: left in place, every earlier observer would run its
# search of the page before the newest one stamps, and the times would grow with each call.
_STAMPS = """(prefix) => {
  const old = window.__latency;
  if (old) { document.removeEventListener('keydown', old.press, true); old.observer.disconnect(); }
  const lat = {down: [], up: [], text: null};
  const line = () => {
    const hit = document.evaluate(
      `//*[starts-with(normalize-space(text()), "${prefix}")]`, document.body, null,
      XPathResult.FIRST_ORDERED_NODE_TYPE, null).singleNodeValue;
    return hit ? hit.textContent : null;
  };
  lat.text = line();
  lat.press = () => lat.down.push(performance.now());
  document.addEventListener('keydown', lat.press, true);
  lat.observer = new MutationObserver(() => {
    const now = performance.now(), text = line();
    if (text !== lat.text) { lat.text = text; lat.up.push(now); }
  });
  lat.observer.observe(document.body, {subtree: true, childList: true, characterData: true});
  window.__latency = lat;
  return lat.text;
}"""


def gui_input(page: Any, label: str) -> Any:
    """The element viser's GUI label `label` is for (a slider's root, a dropdown's input)."""
    field = page.get_by_text(label, exact=True)
    return page.locator(f'[id="{field.evaluate("e => e.htmlFor")}"]')


def slider_latencies(
    page: Any,
    label: str,
    repeats: int,
    settle: Callable[[], None],
    timeout: float = 30.0,
    line: str = PREVIEW_LINE,
) -> list[float]:
    """Milliseconds from each of `repeats` ArrowRight presses on slider `label` to the next
    change of the page's text starting `line`; `settle()` waits (server side) until the update
    is done."""
    if page.evaluate(_STAMPS, line) is None:
        raise RuntimeError(f"the page shows no line starting {line!r}")
    thumb = gui_input(page, label).get_by_role("slider")
    thumb.focus()
    latencies = []
    for _ in range(repeats):
        arrived = page.evaluate("window.__latency.up.length")
        thumb.press("ArrowRight")
        deadline = time.perf_counter() + timeout
        while page.evaluate("window.__latency.up.length") == arrived:
            if time.perf_counter() > deadline:
                raise TimeoutError(f"no preview arrived {timeout:.0f} s after moving {label!r}")
            time.sleep(0.005)
        settle()
        time.sleep(0.2)  # let any late update land before the next press
        down, up = page.evaluate(f"[window.__latency.down.at(-1), window.__latency.up[{arrived}]]")
        latencies.append(up - down)
    return latencies


def summary(latencies: list[float]) -> dict[str, float]:
    ordered = sorted(latencies)
    return {
        "median": statistics.median(ordered),
        "p90": ordered[min(len(ordered) - 1, int(0.9 * len(ordered)))],
        "min": ordered[0],
        "max": ordered[-1],
    }
