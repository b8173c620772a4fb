"""The studio's policy dropdown and the preview's mode, on a real viser server (port 0)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
import torch
from studio_fixtures import running_studio

from energies.config import load
from studio.app.state import Session, session_from_json
from studio.eval.experiments import CONFIG_DIR, default_config_name
from studio.policies.checkpoint import BUNDLED, UNCONDITIONED, load_policy

SCENE, SEED = "multi_choice", 3


@pytest.fixture(scope="module", autouse=True)
def restored_torch_threads() -> Iterator[None]:
    threads = torch.get_num_threads()  # the studio sets one thread
    yield
    torch.set_num_threads(threads)


@contextmanager
def studio_on(session_path: Any, **options: Any) -> Iterator[Any]:
    """running_studio with the policy file given (the bundled one unless named), named as
    `omniguide studio` names it; a mode checkpoint's first preview runs the look-ahead, hence
    the longer wait."""
    options.setdefault("policy_file", BUNDLED)
    options.setdefault("policy_name", f"{BUNDLED.name} (bundled)")
    policy = load_policy(options["policy_file"])
    with running_studio(policy, session_path, idle_timeout=180, **options) as app:
        yield app


def _saved(app: Any) -> Session:
    return session_from_json(json.loads(app.session_path.read_text()), str(app.session_path))


def test_the_dropdown_offers_the_shipped_checkpoints_bundled_first_and_a_launched_file(tmp_path):
    other = tmp_path / "mine.pt"
    other.write_bytes(UNCONDITIONED.read_bytes())
    with studio_on(tmp_path / "s.json", policy_file=other, policy_name="mine.pt") as app:
        options = app.policy_panel.dropdown.options
        assert options[0] == "base_policy.pt (bundled)"
        shipped = sorted(p.name for p in BUNDLED.parent.glob("*.pt") if p != BUNDLED)
        assert list(options[1:-1]) == shipped and "modes_mlp.pt" in shipped
        assert options[-1] == "mine.pt" and app.policy_panel.dropdown.value == "mine.pt"
        assert _saved(app).policy == str(other)  # the session names the policy that runs
        assert app.policy_panel.mode_text.content == "Mode: none (the policy takes no mode)"
    with studio_on(tmp_path / "t.json") as app:  # the bundled one is not offered twice
        assert app.policy_panel.dropdown.options[-1] != "base_policy.pt (bundled)"
        assert app.policy_text.content == "Policy: **base_policy.pt (bundled)**"
        slot, face = app.preview.mode  # the bundled policy is mode-conditioned
        assert app.policy_panel.mode_text.content == f"Mode: **slot {slot}, face {face}**"


@pytest.mark.slow  # whole rollouts under two policies
def test_a_chosen_policy_brings_its_config_plans_the_rollouts_mode_and_survives_a_restart(
    tmp_path,
):
    from studio.control.rollout import EXECUTE, run_episode
    from studio.eval.conditions import make_planner
    from studio.sim.scene import load_named

    path = tmp_path / "session.json"
    start = {"policy_file": UNCONDITIONED, "policy_name": UNCONDITIONED.name}
    with studio_on(path, scene=SCENE, seed=SEED, **start) as app:
        assert app.preview is not None and app.preview.mode is None  # it takes no mode
        app.policy_panel.dropdown.value = "modes_mlp.pt"  # as a click in the page sets it
        assert app.worker.wait_idle(180)
        assert app.policy.conditioned and app.policy_name == "modes_mlp.pt"
        assert app.policy_text.content == "Policy: **modes_mlp.pt**"
        config = load(CONFIG_DIR / default_config_name(SCENE, conditioned=True))
        held = app.session.guidance_config()  # (the studio always holds a collision term)
        weights = sorted((t.kind, t.weight) for t in held.terms if t.weight)
        assert weights == sorted((t.kind, t.weight) for t in config.terms)
        assert (held.sampler, held.field, held.neutral) == (
            config.sampler,
            config.field,
            config.neutral,
        )
        assert _saved(app).policy == "modes_mlp.pt"
        studio_mode, studio_scores = app.preview.mode, app.preview.mode_scores
        assert studio_mode is not None and studio_scores is not None
        slot, face = studio_mode
        assert app.policy_panel.mode_text.content == f"Mode: **slot {slot}, face {face}**"
        assert app.notices[-1][0] == "Policy" and not app.notices[-1][2]
        tuned = app.session.knobs

    # eval's first re-plan of the same episode, with the same checkpoint and config
    policy = load_policy(BUNDLED.with_name("modes_mlp.pt"))
    planner = make_planner("full", policy, config, None, EXECUTE)
    run_episode(load_named(SCENE, SEED), SEED, policy, planner, max_replans=1)
    assert planner.modes.history[0] == (studio_mode, studio_scores)  # the same bits

    with studio_on(path, restore_policy=True) as again:  # no --policy: the saved one
        assert again.policy_name == "modes_mlp.pt" and again.policy.conditioned
        assert again.policy_panel.dropdown.value == "modes_mlp.pt"
        assert again.session.knobs == tuned  # the session's own config, not reloaded
        assert again.preview is not None and again.preview.mode == studio_mode
    with studio_on(path) as named:  # --policy given: it wins, and the session says so
        assert named.policy_name == "base_policy.pt (bundled)"
        assert _saved(named).policy == "base_policy.pt"


def test_the_latest_choice_wins_and_a_failed_restore_reaches_the_page(tmp_path):
    path = tmp_path / "session.json"
    with studio_on(path) as app:
        release = threading.Event()
        app.worker.submit(release.wait)  # the worker busy: both choices wait
        dropped = app.worker.dropped
        app.choose_policy("modes_mlp.pt")
        app.choose_policy("modes_reach.pt")
        release.set()
        assert app.worker.wait_idle(180)
        assert app.worker.dropped == dropped + 1
        assert app.policy_name == "modes_reach.pt"
        assert app.policy_panel.dropdown.value == "modes_reach.pt"
    document = json.loads(path.read_text())
    document["policy"] = str(tmp_path / "gone.pt")
    path.write_text(json.dumps(document))
    with studio_on(path, restore_policy=True) as again:
        title, body, error = again.notices[-1]
        assert error and str(path) in body and "policy" in body and "gone.pt" in body
        assert again.policy_name == "base_policy.pt (bundled)"
        assert _saved(again).policy == "base_policy.pt"


def test_a_session_file_from_before_the_policy_loads_with_the_default():
    old = Session(policy="modes_mlp.pt").to_json()
    assert session_from_json(old, "new.json").policy == "modes_mlp.pt"
    del old["policy"]
    assert session_from_json(old, "old.json").policy is None
