"""The post-hoc baseline: MPPI then L-BFGS on a joint chunk, checked on analytic obstacles."""

import torch

from energies.field import SphereRepeller, UnionField
from energies.robot import READY_Q, Panda
from studio.eval.posthoc import PosthocCost, PosthocSettings, posthoc_optimise


def _straight_chunk(robot: Panda, steps: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    q0 = torch.tensor(READY_Q, dtype=torch.float64)
    goal = q0 + torch.tensor([0.3, 0.2, 0.0, 0.2, 0.0, -0.1, 0.0], dtype=torch.float64)
    s = torch.linspace(1.0 / steps, 1.0, steps, dtype=torch.float64)[:, None]
    return q0, q0 + s * (goal - q0)


def test_free_space_chunk_is_left_alone():
    robot = Panda(dtype=torch.float64)
    q0, chunk = _straight_chunk(robot)
    free = UnionField(())  # no obstacle anywhere
    q, info = posthoc_optimise(robot, free, q0, chunk, generator=torch.Generator().manual_seed(0))
    assert info["cost_after"] <= info["cost_before"] + 1e-9
    assert (q - chunk).abs().max() < 1e-3


def test_obstacle_on_the_path_is_cleared_and_the_cost_falls():
    robot = Panda(dtype=torch.float64)
    q0, chunk = _straight_chunk(robot)
    middle = robot.forward(chunk[4:5]).ee_pos[0]
    obstacle = SphereRepeller(tuple(middle.tolist()), 0.04)  # sits on the hand mid-chunk
    settings = PosthocSettings()
    cost = PosthocCost(robot, obstacle, q0, chunk, robot.forward(chunk[-1:]).ee_pos[0], settings)

    def clearance(q: torch.Tensor) -> float:
        state = robot.forward(q)
        return float((obstacle(state.sphere_centres) - robot.sphere_radii).min())

    assert clearance(chunk) < 0.0
    q, info = posthoc_optimise(
        robot, obstacle, q0, chunk, settings=settings, generator=torch.Generator().manual_seed(0)
    )
    assert info["cost_after"] < 1e-3 * info["cost_before"]
    assert info["cost_mppi"] <= info["cost_before"]
    assert clearance(q) > settings.activation - 0.005  # out of the activation band, nearly
    assert abs(float(cost(q[None])[0]) - info["cost_after"]) < 1e-6 * max(1.0, info["cost_after"])
    # the joint speed limits hold between consecutive actions (0.1 s apart)
    steps = torch.diff(torch.cat([q0[None], q]), dim=0).abs()
    limit = torch.tensor([2.175] * 4 + [2.61] * 3, dtype=torch.float64) * settings.dt
    assert bool((steps <= limit + 0.02).all())
