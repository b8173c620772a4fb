"""A stand-in for a LeRobot / openpi π0 flow model, for examples and tests where the real library
cannot be installed (LeRobot ≥ 0.5 needs Python 3.12; 0.4.x needs torch < 2.11).

It reproduces their documented interface and conventions, not their network: `denoise_step(state,
prefix_pad_masks, past_key_values, x_t, timestep)` returns v_lib = E[noise − action | x_t], the
exact field of actions ~ N(μ(state), s² I) over (B, H, 32) padded chunks, and `sample_actions`
integrates t from 1 (noise) to 0 with dt = −1/N under no_grad, as theirs does.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn


class StandInPi0(nn.Module):
    """μ(state) = tanh(W state + b) per waypoint, padded dims 0, spread s; x_t = t·noise +
    (1 − t)·action. With τ = 1 − t the field is v = μ + (τs² − t)/(τ²s² + t²)·(x − τμ) = −v_lib
    (the README library example's Gaussian, in the libraries' time)."""

    def __init__(
        self,
        state_dim: int = 8,
        horizon: int = 15,
        action_dim: int = 8,
        seed: int = 0,
        spread: float = 0.3,
    ):
        super().__init__()
        self.spread = spread
        g = torch.Generator().manual_seed(seed)
        self.horizon, self.action_dim = horizon, action_dim
        self.weight = nn.Parameter(0.3 * torch.randn(horizon, action_dim, state_dim, generator=g))
        self.bias = nn.Parameter(0.1 * torch.randn(horizon, action_dim, generator=g))

    def embed_prefix(self, state: Tensor) -> dict[str, Any]:
        """What a real model's prefix pass returns: here the state, a mask and no cache."""
        return {
            "state": state,
            "prefix_pad_masks": torch.ones(state.shape[0], 1, dtype=torch.bool),
            "past_key_values": None,
        }

    def clean_action(self, state: Tensor) -> Tensor:
        mu = torch.tanh(torch.einsum("had,bd->bha", self.weight, state) + self.bias)
        return torch.cat([mu, mu.new_zeros(*mu.shape[:-1], 32 - self.action_dim)], dim=-1)

    def denoise_step(
        self,
        state: Tensor,
        prefix_pad_masks: Tensor,
        past_key_values: Any,
        x_t: Tensor,
        timestep: Tensor,
    ) -> Tensor:
        t = timestep.to(x_t).view(-1, 1, 1)
        tau, s2 = 1.0 - t, self.spread**2
        mu = self.clean_action(state.expand(x_t.shape[0], -1))
        v = mu + (tau * s2 - t) / (tau * tau * s2 + t * t) * (x_t - tau * mu)
        return -v

    @torch.no_grad()
    def sample_actions(self, state: Tensor, noise: Tensor, num_steps: int = 10) -> Tensor:
        prefix = self.embed_prefix(state)
        dt = -1.0 / num_steps
        x_t, time = noise, 1.0
        while time >= -dt / 2:
            timestep = torch.full((noise.shape[0],), time, dtype=noise.dtype)
            x_t = x_t + dt * self.denoise_step(**prefix, x_t=x_t, timestep=timestep)
            time += dt
        return x_t
