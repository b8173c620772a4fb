"""The studio's closed-loop rollout is eval's episode: one planner (studio.control.planner), one
runner."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from studio_fixtures import running_studio

import studio as studio_package
from energies.config import FreezeConfig, NeutralConfig, SupportTerm, load
from studio.app.state import session_from_json
from studio.control.rollout import EXECUTE, run_episode
from studio.eval.conditions import make_planner
from studio.eval.runner import Trial, run_trial
from studio.sim.scene import load_named
from studio.sim.world import StepReport

CONFIG = Path(studio_package.__file__).parent / "eval" / "configs" / "collision.json"


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from studio.policies.checkpoint import load_policy

    folder = tmp_path_factory.mktemp("rollout")
    with running_studio(load_policy(), folder / "s.json", scene="single_pick") as studio:
        studio.animation_delay = 0.0
        assert studio.config.import_config_text(CONFIG.read_text(), CONFIG.name), studio.report
        assert studio.worker.wait_idle(60)
        yield studio


def _eval_episode(policy, scene: str, seed: int):
    """Eval's `full` condition on a fresh World, as `omniguide eval --task SCENE --seed SEED`
    runs its first episode, with the executed (q, finger) per step."""
    planner = make_planner("full", policy, load(CONFIG), None, EXECUTE)
    executed: list[np.ndarray] = []

    def record(report: StepReport) -> None:
        executed.append(np.concatenate([report.q, [report.finger]]))

    result = run_episode(load_named(scene, seed), seed, policy, planner, on_action=record)
    return result, np.array(executed)


# single_pick: a pick the policy makes. dynamic: the intruder appears mid-episode, so the re-plans
# after it perceive a world that the first one did not see.
EPISODES = [("single_pick", 3), ("dynamic", 1)]


@pytest.mark.slow  # two whole episodes each, the studio's and eval's
@pytest.mark.parametrize(("scene", "seed"), EPISODES)
def test_the_studio_rollout_is_evals_episode_of_the_scene_seed(app, scene, seed):
    """One seed: the scene seed picks the layout and seeds the rollout's sampling, as eval's
    --seed does; the preview's noise seed (the guidance folder's) does not enter the rollout."""
    from studio.app.ranges import ROLLOUT

    if (app.session.scene, app.session.scene_seed) != (scene, seed):
        app.switch_scene(scene, seed)
    app.set_knob("seed", seed + 7)  # the preview's noise only
    assert app.worker.wait_idle(60)
    assert app.session.guidance_config() == replace(load(CONFIG), seed=seed + 7)
    app.execute(4)  # the world leaves its start; the rollout must reset it
    assert app.worker.wait_idle(60) and app.world.step_count == 4
    assert app.session.rollout_chunks == ROLLOUT.high  # the default: the whole episode
    app.rollout(app.session.rollout_chunks)
    assert app.worker.wait_idle(120)
    assert app.last_rollout is not None, app.report
    studio, trajectory = app.last_rollout

    expected, executed = _eval_episode(app.policy, scene, seed)
    assert studio.achieved == expected.achieved and studio.success == expected.success
    assert studio.steps == expected.steps and studio.replans == expected.replans
    assert studio.contacts == expected.contacts and studio.safe == expected.safe
    assert trajectory.shape == executed.shape == (expected.steps, 8)
    np.testing.assert_allclose(trajectory, executed, rtol=0, atol=1e-6)
    assert app.report.startswith(f"success: {'yes' if expected.success else 'no'}; ")
    achieved = expected.achieved or "nothing"
    assert f"achieved: {achieved} (intended {expected.intended})" in app.report
    for c in expected.contacts:
        assert f"{c['robot_link']}–{c['body']} at step {c['step']}" in app.report
    assert "from the scene's start" in app.report and "smallest clearance" in app.report
    assert "-0.0 cm" not in app.report
    if scene == "single_pick":
        assert expected.achieved == "red_cube"
        # and eval's own trial runner, the code `omniguide eval --task single_pick` runs
        trial = run_trial(Trial(scene, "full", seed, load(CONFIG).to_json()))
        assert (trial["achieved"], trial["steps"], trial["replans"], trial["contacts"]) == (
            studio.achieved,
            studio.steps,
            studio.replans,
            studio.contacts,
        )
    else:
        appears = load_named(scene, seed).dynamic
        assert appears is not None and expected.steps > appears.appear_at_step + EXECUTE
    app.set_knob("seed", 0)
    assert app.worker.wait_idle(60)


def test_a_v2_config_with_a_support_plane_previews_and_survives_the_session(app, tmp_path):
    shipped = load(CONFIG)
    collision = next(t for t in shipped.terms if t.kind == "collision")
    config = replace(
        shipped,
        terms=(collision, SupportTerm(name="table", weight=0.5, height=None, barrier=0.04)),
        neutral=NeutralConfig(gripper_open=0.05, gripper_closed=0.1, target_border=0.05),
        freeze=FreezeConfig(enter=0.1, exit=0.15),
    )
    previews = app.previews
    assert app.config.import_config_text(json.dumps(config.to_json()), "v2.json"), app.report
    assert app.worker.wait_idle(60)
    assert app.previews > previews and not app._failed, app.execution.status.content
    assert "table" in app.preview.energies  # built with the table top as its height
    assert app.session.guidance_config() == config  # what the rollout's planner is given
    back = session_from_json(app.session.to_json(), "<test>")
    assert back.guidance_config() == config
