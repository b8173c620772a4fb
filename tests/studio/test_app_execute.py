"""The studio's execution, its reports and errors, and Play, on a real viser server (port 0), no
browser."""

from __future__ import annotations

import json
import threading

import numpy as np

from energies.config import load


class _BreakingPolicy:
    """The bundled policy until `broken` is set; then it raises, as a remote VLA can."""

    def __init__(self, inner) -> None:
        self.inner, self.broken = inner, False

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def velocity(self, *args, **kwargs):
        if self.broken:
            raise RuntimeError("the policy server went away")
        return self.inner.velocity(*args, **kwargs)


def test_execute_moves_the_arm_and_reports(app):
    q = app.world.joint_state()[0].copy()
    app.execute(8)
    assert app.execution.execute_button.disabled  # a rollout disables what would disturb it
    assert app.worker.wait_idle(120)
    assert not app.execution.execute_button.disabled
    assert np.abs(app.world.joint_state()[0] - q).max() > 0.01
    assert app.report.startswith("success:")


def test_a_picked_sample_is_the_one_executed(app):
    assert app.worker.wait_idle(60)
    app.execution.sample_dropdown.value = "2"
    preview = app.preview
    assert app.picked(preview) == 1
    start = app.world.joint_state()[0].copy()
    app.execute(1)
    assert app.worker.wait_idle(60)
    # one action of sample 2 was commanded: the arm moved towards it, not to sample 1's
    first = preview.chunks[1][0, :7]
    assert np.abs(app.world.joint_state()[0] - first).max() < np.abs(start - first).max()
    app.execution.sample_dropdown.value = "lowest energy"
    assert app.picked(app.preview) == app.preview.chosen


def test_a_worker_error_becomes_a_notification_and_the_status_line(app):
    broken = _BreakingPolicy(app.policy)
    app.policy = broken
    try:
        app.request_preview()
        assert app.worker.wait_idle(60)
        broken.broken = True
        app.set_knob("barrier", 0.13)  # a preview that fails
        assert app.worker.wait_idle(60)
        assert app.notices[-1] == (
            "Studio error",
            "RuntimeError: the policy server went away",
            True,
        )
        assert "RuntimeError: the policy server went away" in app.execution.status.content
        app.rollout(2)  # its first re-plan fails
        assert app.worker.wait_idle(120)
        assert (
            "Rollout" not in app.execution.status.content
            and "the policy server" in app.execution.status.content
        )
        assert (
            not app.execution.execute_button.disabled and not app.execution.rollout_button.disabled
        )
        assert not app.scene_panel.scene_dropdown.disabled
        broken.broken = False
        app.set_knob("barrier", 0.14)  # working again: the error's status line goes
        assert app.worker.wait_idle(60) and app.execution.status.content == "Ready."
    finally:
        app.policy = broken.inner
    assert app.worker.wait_idle(60)


def test_play_walks_the_steps_and_pauses_where_pressed_again(app):
    assert app.worker.wait_idle(60)
    last = len(app.preview.taus) - 1
    assert last >= 3
    slider = app.watch.step_slider
    slider.value = 0
    app.watch.play_delay = 600.0  # each step is held until Pause: the walk stops at step 1
    at_step_one = threading.Event()

    def reached(_) -> None:
        if slider.value >= 1:
            at_step_one.set()

    slider.on_update(reached)
    try:
        app.watch.toggle_play()
        assert at_step_one.wait(30)
        assert app.watch.play_button.label == "Pause"
        app.watch.toggle_play()  # pause
        assert app.watch.wait_stopped(30)  # the walk is over: nothing moves the slider again
        assert slider.value == 1 and app.watch.play_button.label == "Play"
    finally:
        slider.remove_update_callback(reached)
    app.watch.play_delay = 0.0
    app.watch.toggle_play()  # resumes from there to the end
    assert app.watch.wait_stopped(60), "Play did not reach the last step"
    assert slider.value == last and app.watch.play_button.label == "Play"


def test_an_import_says_what_it_loaded_and_a_reset_clears_the_report(app):
    from studio.configs import CONFIG_DIR

    config = load(CONFIG_DIR / "composition.json")
    before = app.session.guidance_config()
    try:
        assert app.config.import_config_text(json.dumps(config.to_json()), "composition.json")
        assert app.notices[-1] == (
            "Config imported",
            "composition.json: 4 terms: collision λ 10, support λ 1, attractor λ 5, "
            "orientation λ 0.1",
            False,
        )
        assert app.worker.wait_idle(60)
        app.execute(2)
        assert app.worker.wait_idle(120) and app.report.startswith("success:")
        assert app.execution.status.content.startswith("success:")
        app.reset()
        assert app.report == "" and app.execution.status.content == "Ready."
        assert app.worker.wait_idle(120) and app.execution.status.content == "Ready."
    finally:
        assert app.config.import_config_text(json.dumps(before.to_json()), "before.json")
        assert app.worker.wait_idle(60)
