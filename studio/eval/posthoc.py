"""The post-hoc baseline (cuRobo style), on our own field and collision spheres.

After the base policy has sampled its chunk, the part that will be executed is optimised as a joint
trajectory: 2 MPPI iterations of 25 samples, then 100 L-BFGS iterations, on

    w_align   Σ ‖q_k − q_k^base‖²                       stay close to what the policy wanted
    w_coll    Σ max(0, η − (SDF(c) − r))²                 sphere clearances below η = 2 cm
    w_bounds  Σ joint-limit and velocity-limit violations²
    w_goal    ‖x_K − x_goal‖²                             the chunk's last grasp point

with the paper's weights (align 100, collision 1e7, bounds 0.1). The goal is the base chunk's own
last grasp point unless a target is given (the perceived object).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from energies.field import DistanceField
from energies.robot import Panda

# Datasheet joint velocity limits (rad/s).
VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)


@dataclass(frozen=True)
class PosthocSettings:
    mppi_iterations: int = 2
    mppi_samples: int = 25
    mppi_sigma: float = 0.05  # rad, exploration noise per joint and step
    lbfgs_iterations: int = 100
    align: float = 100.0
    collision: float = 1e7
    bounds: float = 0.1
    goal: float = 1.0
    activation: float = 0.02  # η, metres
    dt: float = 0.1  # seconds between actions


class PosthocCost:
    """Cost of joint trajectories q (M, K, 7) that start from q_start (7,)."""

    def __init__(
        self,
        robot: Panda,
        field: DistanceField,
        q_start: Tensor,
        q_base: Tensor,
        goal: Tensor,
        settings: PosthocSettings,
    ) -> None:
        self.robot, self.field, self.settings = robot, field, settings
        self.q_start, self.q_base, self.goal = q_start, q_base, goal
        self.step_limit = torch.tensor(VELOCITY_LIMITS, dtype=q_base.dtype) * settings.dt

    def __call__(self, q: Tensor) -> Tensor:
        s = self.settings
        m, k = q.shape[:2]
        state = self.robot.forward(q.reshape(m * k, 7))
        clearance = self.field(state.sphere_centres) - self.robot.sphere_radii.to(q)
        collision = (torch.relu(s.activation - clearance) ** 2).reshape(m, -1).sum(-1)
        align = ((q - self.q_base) ** 2).flatten(1).sum(-1)
        lower, upper = self.robot.lower.to(q), self.robot.upper.to(q)
        limits = torch.relu(q - upper) ** 2 + torch.relu(lower - q) ** 2
        steps = torch.diff(torch.cat([self.q_start.expand(m, 1, 7), q], dim=1), dim=1)
        speed = torch.relu(steps.abs() - self.step_limit) ** 2
        bounds = (limits + speed).flatten(1).sum(-1)
        last = state.ee_pos.reshape(m, k, 3)[:, -1]
        goal = ((last - self.goal) ** 2).sum(-1)
        return s.align * align + s.collision * collision + s.bounds * bounds + s.goal * goal


def posthoc_optimise(
    robot: Panda,
    field: DistanceField,
    q_start: Tensor,
    q_base: Tensor,
    goal: Tensor | None = None,
    settings: PosthocSettings = PosthocSettings(),
    generator: torch.Generator | None = None,
) -> tuple[Tensor, dict[str, float]]:
    """q_base (K, 7) -> optimised (K, 7), and the cost before, after MPPI and after L-BFGS."""
    with torch.no_grad():
        if goal is None:
            goal = robot.forward(q_base[-1:]).ee_pos[0]
    cost = PosthocCost(robot, field, q_start, q_base, goal, settings)
    mean = q_base.clone()
    with torch.no_grad():
        before = float(cost(mean[None])[0])
        for _ in range(settings.mppi_iterations):
            noise = torch.randn(
                (settings.mppi_samples, *mean.shape), generator=generator, dtype=mean.dtype
            )
            samples = torch.cat([mean[None], mean[None] + settings.mppi_sigma * noise])
            costs = cost(samples)
            spread = costs.std().clamp(min=1e-9)
            weights = torch.softmax(-(costs - costs.min()) / spread, dim=0)
            mean = (weights[:, None, None] * samples).sum(0)
        after_mppi = float(cost(mean[None])[0])
    q = mean.clone().requires_grad_(True)
    optimiser = torch.optim.LBFGS(
        [q], max_iter=settings.lbfgs_iterations, line_search_fn="strong_wolfe"
    )

    def closure() -> Tensor:
        optimiser.zero_grad()
        value = cost(q[None])[0]
        value.backward()
        return value

    optimiser.step(closure)
    with torch.no_grad():
        final = q.detach()
        after = float(cost(final[None])[0])
        if not torch.isfinite(final).all() or after > before:
            final, after = q_base.clone(), before  # never worse than the policy's own chunk
    return final, {"cost_before": before, "cost_mppi": after_mppi, "cost_after": after}
