"""A rollout's modes: the mode each re-plan sampled in, by the step it planned at, and the
re-plans where it switched, in EpisodeResult and in the studio's report line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studio.app.episodes import episode_report, mode_report
from studio.control.rollout import EpisodeResult, Plan, run_episode
from studio.policies.checkpoint import load_policy
from studio.sim.scene import load_named

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class ModesInTurn:
    """Holds the arm still and says each re-plan's chunk was sampled in the next of `modes`."""

    def __init__(self, modes: list[tuple[int, int] | None]) -> None:
        self.modes, self.calls = modes, 0

    def plan(self, world, context, decoder, generator) -> Plan:
        q, finger = world.joint_state()
        mode = self.modes[self.calls]
        self.calls += 1
        return Plan(np.tile(np.append(q, finger), (16, 1)), mode=mode)

    def executed(self, world, actions) -> None:
        pass


def test_an_episode_records_each_replans_mode_and_the_replans_where_it_switched():
    scene = load_named("multi_choice", 3)
    planner = ModesInTurn([(0, 1), (0, 1), (2, 0), (2, 0), (0, 1)])
    result = run_episode(scene, 3, load_policy(None), planner, max_replans=5)
    assert result.modes == [
        {"step": 0, "mode": [0, 1]},
        {"step": 8, "mode": [0, 1]},
        {"step": 16, "mode": [2, 0]},
        {"step": 24, "mode": [2, 0]},
        {"step": 32, "mode": [0, 1]},
    ]
    assert result.switches == [
        {"step": 16, "from": [0, 1], "to": [2, 0]},
        {"step": 32, "from": [2, 0], "to": [0, 1]},
    ]
    episode = json.loads(json.dumps(result.as_dict()))  # what eval writes per episode
    assert episode["modes"] == result.modes and episode["switches"] == result.switches
    text = mode_report(result)
    assert text == (
        "Mode per re-plan (step → mode): 0 → slot 0, face 1; 8 → slot 0, face 1; "
        "16 → slot 2, face 0; 24 → slot 2, face 0; 32 → slot 0, face 1\n\n"
        "Mode switches: at step 16, slot 0, face 1 → slot 2, face 0; "
        "at step 32, slot 2, face 0 → slot 0, face 1"
    )
    assert episode_report(result, 0.1).endswith("\n\n" + text)


def test_a_policy_without_modes_records_none_and_its_report_names_none():
    scene = load_named("single_pick", 3)
    result = run_episode(scene, 3, load_policy(None), ModesInTurn([None] * 2), max_replans=2)
    assert result.modes == [] and result.switches == []
    assert "Mode" not in episode_report(result, 0.1)


def test_a_kept_mode_has_no_switch_and_a_front_one_is_named_so():
    result = EpisodeResult("s", 0, "reach", "shelf", None, False, True)
    result.modes = [{"step": 0, "mode": [0, 4]}, {"step": 8, "mode": [0, 4]}]
    assert result.switches == []
    assert mode_report(result) == (
        "Mode per re-plan (step → mode): 0 → slot 0, front; 8 → slot 0, front\n\n"
        "Mode switches: none"
    )


def test_a_mode_checkpoints_episode_records_the_modes_its_planner_chose():
    """Against the planner's own trace: each guided re-plan's step and mode."""
    from studio.control.rollout import EXECUTE
    from studio.eval.conditions import make_planner
    from studio.eval.experiments import default_config
    from studio.policies.checkpoint import BUNDLED

    policy = load_policy(BUNDLED.with_name("modes_mlp.pt"))
    planner = make_planner("full", policy, default_config("multi_choice", True), None, EXECUTE)
    planner.records = []  # the planner's per re-plan trace
    result = run_episode(load_named("multi_choice", 3), 3, policy, planner, max_replans=3)
    traced = [{"step": r["step"], "mode": r["mode"]} for r in planner.records]
    assert len(traced) == 3 and result.modes == traced
    assert [m["mode"] for m in result.modes] == [list(m) for m, _ in planner.modes.history]
