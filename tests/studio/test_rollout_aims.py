"""Mode commitment: which candidate each re-plan's chunk aims at, from the real kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from studio.control.rollout import Plan, robot_base, run_episode
from studio.policies.checkpoint import load_policy
from studio.sim.expert import InverseKinematics, top_down
from studio.sim.scene import load_named

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class AboveCandidates:
    """Plans a chunk that holds still, then ends 12 cm above the next candidate of `order`."""

    def __init__(self, scene, order: list[str]) -> None:
        self.order, self.calls = order, 0
        self.ik = InverseKinematics(robot_base(scene))
        self.goals = {o.name: np.array(o.position) + [0.0, 0.0, 0.12] for o in scene.objects}

    def plan(self, world, context, decoder, generator) -> Plan:
        q, finger = world.joint_state()
        goal = self.goals[self.order[self.calls % len(self.order)]]
        self.calls += 1
        end = self.ik.solve(goal, top_down(0.0), q)
        chunk = np.tile(np.append(q, finger), (16, 1))
        chunk[-1, :7] = end  # only the last waypoint is judged
        return Plan(chunk)

    def executed(self, world, actions) -> None:
        pass


@pytest.mark.parametrize(
    ("order", "committed"),
    [(["red_cube"], True), (["blue_cube"], True), (["red_cube", "green_cube"], False)],
)
def test_aims_name_the_candidate_under_the_chunks_end(order, committed):
    scene = load_named("multi_choice", 3)
    planner = AboveCandidates(scene, order)
    result = run_episode(scene, 3, load_policy(None), planner=planner, max_replans=4)
    assert result.aims == [order[k % len(order)] for k in range(4)]
    assert result.committed is committed
    assert result.as_dict()["committed"] is committed


def test_a_single_candidate_has_no_aims():
    scene = load_named("single_pick", 3)
    result = run_episode(scene, 3, load_policy(None), max_replans=2)
    assert result.aims == [] and result.committed is None
