"""The studio end to end, in a real headless Chromium driven by Playwright. The fast tier keeps
the one-page test of a typed value; the long walk below, the three tabs and the busy core are
marked slow.

Open the page, wait for it to connect, add an attractor from the GUI, move a slider, check on the
server that the guided trajectories and arrows changed, execute a chunk and see the joint states
change, see the same state in a second tab and after a reload, export the config and load it
back, drop an attractor by clicking the cloud, save a screenshot (copied to $OMNIGUIDE_SCREENSHOT
when that is set: how studio/assets/studio.png is made).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from studio_fixtures import running_studio

from studio.bench.browser import CHROMIUM, gui_input, slider_latencies, summary
from studio.bench.browser import CHROMIUM_FLAGS as FLAGS


def ensure_chromium(path: str = CHROMIUM) -> str:
    """Debian's chromium at `path`, installed with apt-get when it is missing and we are root (as
    in CI, so the README's test command needs no separate step); skips only when not root."""
    if Path(path).exists():
        return path
    if os.geteuid() != 0:
        pytest.skip(
            f"{path} is missing; as root this test installs it: apt-get install -y chromium"
        )
    if shutil.which("apt-get") is None:
        pytest.fail(f"{path} is missing and there is no apt-get to install Debian's chromium")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1200)
        if done.returncode != 0:
            pytest.fail(f"{' '.join(command)} failed ({done.returncode}): {done.stderr[-2000:]}")
    assert Path(path).exists(), f"apt-get installed chromium, but {path} is not there"
    return path


@pytest.fixture(scope="session")
def chromium() -> str:
    return ensure_chromium()


def test_missing_chromium_is_installed_as_root_and_skipped_otherwise(tmp_path, monkeypatch):
    """With a stand-in apt-get on PATH: as root the browser is installed, as a user it skips."""
    browser = tmp_path / "chromium"
    apt = tmp_path / "bin" / "apt-get"
    apt.parent.mkdir()
    apt.write_text(
        f'#!/bin/sh\necho "$@" >> {tmp_path}/calls\n[ "$1" = install ] && touch {browser}\n:\n'
    )
    apt.chmod(0o755)
    monkeypatch.setenv("PATH", f"{apt.parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    with pytest.raises(pytest.skip.Exception, match="as root this test installs it"):
        ensure_chromium(str(browser))
    assert not (tmp_path / "calls").exists()
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    assert ensure_chromium(str(browser)) == str(browser) and browser.exists()
    assert (tmp_path / "calls").read_text().splitlines() == [
        "update -qq",
        "install -y -qq chromium",
    ]


def _wait(predicate, timeout: float = 60.0, what: str | Callable[[], str] = "") -> None:
    """Polls `predicate`; `what` names what was awaited (a callable says what it saw at the end)."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what() if callable(what) else what}")


def _shown_value(tab, label: str) -> float:
    """The number box beside slider `label`, as the tab shows it."""
    box = gui_input(tab, label).locator("xpath=..").locator("input.mantine-NumberInput-input")
    return float(box.input_value())


def _tab_states(tabs) -> str:
    """What a tab stuck on an old value was doing (this test once failed so, cause unknown):
    its visibility and whether it says Connected."""
    states = [
        (t.evaluate("document.visibilityState"), t.get_by_text("Connected").count() > 0)
        for t in tabs
    ]
    return f"tabs (visibility, connected): {states}"


@pytest.fixture()
def studio(tmp_path):
    from studio.policies.checkpoint import load_policy

    with running_studio(load_policy(), tmp_path / "session.json") as app:
        yield app, f"http://127.0.0.1:{app.server.get_port()}"


@pytest.mark.slow  # several minutes of software WebGL on two cores
def test_studio_in_a_real_browser(chromium, studio, tmp_path):
    from playwright.sync_api import sync_playwright

    app, url = studio
    app.lookahead.show.value = False  # software WebGL on 2 cores: no look-ahead paths to draw
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900}, accept_downloads=True)
        # Software WebGL on 2 busy cores can take a while per frame: wait longer than Playwright's
        # 30 s for each element (the checks themselves are unchanged).
        page.set_default_timeout(120_000)
        page.goto(url)
        _wait(lambda: len(app.server.get_clients()) > 0, what="the page to connect")
        page.get_by_text("Connected").wait_for(timeout=60_000)

        before = app.preview
        assert before is not None
        # (the default scene's session already attracts to its target: one more is added)
        names = {a.name for a in app.session.attractors}
        page.get_by_role("button", name="Add attractor").click()
        _wait(lambda: len(app.session.attractors) == len(names) + 1, what="the attractor")
        assert app.worker.wait_idle(60)
        with_attractor = app.preview
        assert with_attractor is not before
        assert not np.allclose(with_attractor.final_paths, before.final_paths)
        (added,) = {a.name for a in app.session.attractors} - names
        pull = with_attractor.gradients[added]
        assert np.abs(pull).max() > 0  # the attractor's arrows exist and are not zero

        # The attractors' weight: their pull acts on every preview (the default session's
        # paths stay outside the narrow collision barriers, so λ collision moves no arrow).
        pull_weight = app.session.knobs.attractor_weight
        thumb = gui_input(page, "λ attractor").get_by_role("slider")
        computed_before = app.worker.completed  # (counts since the app started)
        thumb.focus()
        for _ in range(30):  # drag by keyboard: 30 steps of 0.1
            thumb.press("ArrowRight")
        _wait(
            lambda: abs(app.session.knobs.attractor_weight - (pull_weight + 3.0)) < 1e-6,
            what=lambda: f"the slider's last value (at {app.session.knobs.attractor_weight})",
        )
        assert app.worker.wait_idle(60)
        moved = app.preview
        assert moved is not with_attractor
        # the latest request wins: fewer previews were computed than slider values were sent
        assert app.worker.completed - computed_before < 30, app.worker.completed - computed_before
        changed = [
            not np.allclose(moved.gradients[k], with_attractor.gradients[k])
            for k in moved.gradients
        ]
        assert any(changed)  # the arrows follow the new weight
        assert not np.allclose(moved.guided_paths, with_attractor.guided_paths)

        # A second tab, and a reload, show the same state: the slider's number box reads the
        # server's value.
        # The ghost arm's second Panda mesh costs software WebGL most of its frame rate; hiding
        # it from the browser leaves the CPU to the second tab's start.
        page.get_by_text("Show ghost arm", exact=True).click()
        # viser sets the checkbox's value before it runs the callback that hides the meshes, so
        # wait for the meshes themselves.
        _wait(
            lambda: not app.ghost_toggle.value and app.ghost.show_collision is False,
            what="the ghost arm to hide",
        )

        # The latency a person sees: key press to the preview in the page, 20 changes.
        weight = app.session.knobs.collision_weight
        latencies = slider_latencies(page, "λ collision", 20, lambda: app.worker.wait_idle(60))
        seen = summary(latencies)
        print(
            f"browser latency, slider to preview: median {seen['median']:.0f} ms, "
            f"p90 {seen['p90']:.0f} ms over 20 changes (target <= 100 ms on 2 idle cores)"
        )
        assert app.session.knobs.collision_weight == pytest.approx(weight + 0.2)  # all 20 landed

        other = browser.new_page(viewport={"width": 1400, "height": 900})
        other.set_default_timeout(120_000)
        other.goto(url)
        other.get_by_text("Connected").wait_for(timeout=120_000)
        now = app.session.knobs.collision_weight
        assert _shown_value(other, "λ collision") == pytest.approx(now)
        other.reload()
        other.get_by_text("Connected").wait_for(timeout=120_000)
        now = app.session.knobs.collision_weight
        assert _shown_value(other, "λ collision") == pytest.approx(now)
        other.close()

        q_before = app.world.joint_state()[0].copy()
        page.get_by_role("button", name="Execute chosen sample").click()
        _wait(lambda: "success" in app.report, what="the execution report")
        assert app.worker.wait_idle(60)
        assert np.abs(app.world.joint_state()[0] - q_before).max() > 0.01

        with page.expect_download() as download:
            page.get_by_role("button", name="Export guidance config").click()
        exported = tmp_path / "exported.json"
        download.value.save_as(exported)
        text = json.loads(exported.read_text())
        assert text == app.session.guidance_config().to_json()

        app.set_knob("barrier", 0.31)  # disturb, then load the export back
        assert app.worker.wait_idle(60)
        with page.expect_file_chooser() as chooser:
            page.get_by_role("button", name="Import guidance config").click()
        chooser.value.set_files(str(exported))
        _wait(lambda: app.session.knobs.barrier != 0.31, what="the import")
        assert app.session.guidance_config().to_json() == text
        assert app.worker.wait_idle(60)

        # Click-to-drop: a click on the cloud puts an attractor on the clicked point.
        gui_input(page, "Click on the cloud").click()
        page.get_by_role("option", name="drops attractor").click()
        _wait(lambda: app.click_mode.value == "drops attractor", what="the click mode")
        count = len(app.session.attractors)
        page.mouse.click(680, 640)  # on the table, in front of the robot
        _wait(lambda: len(app.session.attractors) == count + 1, what="the dropped attractor")
        dropped = np.array(app.session.attractors[-1].position)
        assert np.linalg.norm(app.cloud - dropped, axis=1).min() < 1e-6  # a point of the cloud
        assert app.worker.wait_idle(60)

        # the picture (only its size is checked) after two painted frames, not after a guessed time
        app.server.flush()
        page.evaluate(
            "() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"
        )
        shot = tmp_path / "studio.png"
        page.screenshot(path=str(shot))
        browser.close()
    assert shot.stat().st_size > 20_000
    if os.environ.get("OMNIGUIDE_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["OMNIGUIDE_SCREENSHOT"])


def _resident_mb() -> float:
    """This process's resident memory (the studio's server runs in it)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@pytest.mark.slow  # several minutes of software WebGL on two cores
def test_three_tabs_and_200_slider_events(chromium, studio):
    """The last value wins in every tab, the server's memory stays bounded, stale previews are
    dropped; the latency with three tabs open against one is printed (the issue's target, within
    2x, is a figure to report: three software-WebGL renderers share the 2 cores)."""
    from playwright.sync_api import sync_playwright

    app, url = studio
    # the tabs' software WebGL shares the 2 cores: no ghost arm, no look-ahead paths to draw
    app.watch.ghost_toggle.value = False
    app.lookahead.show.value = False
    label = "λ collision"
    settle = lambda: app.worker.wait_idle(60)  # noqa: E731
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        tabs = []
        for _ in range(3):
            tab = browser.new_page(viewport={"width": 1200, "height": 800})
            tab.set_default_timeout(120_000)
            tab.goto(url)
            tab.get_by_text("Connected").wait_for()
            tabs.append(tab)
            if len(tabs) == 1:
                one_tab = summary(slider_latencies(tab, label, 6, settle))
        _wait(lambda: len(app.server.get_clients()) == 3, what="three tabs")
        assert app.worker.wait_idle(60)
        memory = _resident_mb()
        computed = app.worker.completed
        # 200 events: 150 from the first tab as fast as keys go, the last 50 from the second
        thumbs = []
        for tab in tabs[:2]:
            thumbs.append(gui_input(tab, label).get_by_role("slider"))
        for k in range(200):
            thumb = thumbs[0] if k < 150 else thumbs[1]
            if k in (0, 150):
                thumb.focus()
            thumb.press("ArrowRight")
        last = float(thumb.get_attribute("aria-valuenow"))  # the value the last event sent
        _wait(
            lambda: abs(app.session.knobs.collision_weight - last) < 1e-9,
            what="the last value on the server",
        )
        assert app.worker.wait_idle(60)

        for tab in tabs:
            _wait(
                lambda tab=tab: _shown_value(tab, label) == pytest.approx(last),
                what=lambda: (
                    f"every tab's value: tabs show {[_shown_value(t, label) for t in tabs]}, the "
                    f"last event sent {last}, the server holds "
                    f"{app.session.knobs.collision_weight}; {_tab_states(tabs)}"
                ),
            )
        assert app.worker.completed - computed < 200  # stale previews were dropped
        grown = _resident_mb() - memory
        assert grown < 150, f"the server grew {grown:.0f} MB over 200 events"
        three_tabs = summary(slider_latencies(tabs[2], label, 6, settle))
        ratio = three_tabs["median"] / one_tab["median"]
        print(
            f"slider to preview in the page: one tab median {one_tab['median']:.0f} ms, three tabs "
            f"{three_tabs['median']:.0f} ms ({ratio:.1f}x; target <= 2x); server memory "
            f"+{grown:.0f} MB over 200 events"
        )
        browser.close()


@pytest.mark.slow  # several minutes of software WebGL on two cores
def test_the_page_connects_and_updates_with_one_core_kept_busy(chromium, studio):
    """Another process spinning on one of the 2 cores (CI's neighbours, a training run): the
    page still connects and a slider change still reaches the page (this once timed out
    waiting for "Connected")."""
    import sys

    from playwright.sync_api import sync_playwright

    app, url = studio
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(120_000)
            page.goto(url)
            page.get_by_text("Connected").wait_for(timeout=180_000)
            before = app.session.knobs.collision_weight
            latencies = slider_latencies(page, "λ collision", 3, lambda: app.worker.wait_idle(120))
            assert app.session.knobs.collision_weight == pytest.approx(before + 0.03)
            print(f"one core busy: slider to preview median {summary(latencies)['median']:.0f} ms")
            browser.close()
    finally:
        busy.kill()
        busy.wait()


def test_a_value_typed_into_a_slider_box_is_clamped_and_the_page_says_so(chromium, studio):
    """λ collision 500 + Enter and steps 0 + Enter, typed in the page: the session (and so the
    preview) only ever holds the clamped value, the box shows it, and a notification says so."""
    from playwright.sync_api import sync_playwright

    app, url = studio
    seen: list[tuple[float, int]] = []
    app.store.subscribe(
        lambda _, after: seen.append((after.knobs.collision_weight, after.knobs.steps))
    )
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(120_000)
            page.goto(url)
            _wait(lambda: len(app.server.get_clients()) > 0, what="the page to connect")
            page.get_by_text("Connected").wait_for(timeout=60_000)
            for label, typed, clamped, field in [
                ("λ collision", "500", 100.0, "collision_weight"),
                ("steps", "0", 1, "steps"),
            ]:
                box = gui_input(page, label).locator("xpath=..")
                box = box.locator("input.mantine-NumberInput-input")
                box.fill(typed)
                box.press("Enter")
                _wait(
                    lambda f=field, c=clamped: getattr(app.session.knobs, f) == c,
                    what=lambda f=field: f"{f} clamped, saw {seen}",
                )
                low, high = (0, 100) if field == "collision_weight" else (1, 30)
                notice = f"{typed} is outside [{low}, {high}]; set to {clamped:g}"
                page.get_by_text(notice).first.wait_for()
                _wait(lambda b=box, c=clamped: float(b.input_value()) == c, what="the box")
            assert app.worker.wait_idle(60) and app.worker.last_error is None
            assert not app._failed and len(app.preview.taus) == 1
            assert all(0 <= w <= 100 and s >= 1 for w, s in seen), seen
        finally:
            browser.close()
