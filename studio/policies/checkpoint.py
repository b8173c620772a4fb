"""Saving and loading the base policy (a few MB, shipped in the package).

The payload names its network's architecture ("mlp" or "transformer", see
studio.policies.network.ARCHITECTURES) beside the shape, so load_policy rebuilds the right one; a
checkpoint written before the field existed is an MLP. A mode-conditioned policy's checkpoint says
so (`modes`; studio.policies.modes), says how it reads the mode (`target_first`,
`yaw_target`) and whether the look-ahead keeps its first choice (`keeps_first_mode`).
"""

from __future__ import annotations

import io
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from energies.files import write_atomically
from studio.policies.network import (
    ARCHITECTURES,
    BasePolicy,
    NetworkShape,
    TransformerShape,
    architecture_of,
    build_network,
)

# The default everywhere: the mode-conditioned prior for every task (`omniguide train`'s default
# recipe). Beside it the unconditioned flow-matching MLP, kept for the ablation and the noise
# look-ahead (`--recipe unconditioned`).
BUNDLED = Path(__file__).resolve().parent / "checkpoints" / "base_policy.pt"
UNCONDITIONED = BUNDLED.with_name("unconditioned.pt")


def save_policy(
    policy: BasePolicy, path: str | os.PathLike[str], meta: dict[str, Any], overwrite: bool = False
) -> None:
    """Writes the policy atomically; raises FileExistsError if `path` exists and not `overwrite`."""
    payload = {
        "format": "omniguide.base_policy",
        "version": 1,
        "architecture": architecture_of(policy.network),
        "shape": asdict(policy.network.shape),
        "state_dict": policy.network.state_dict(),
        "observation_mean": policy.observation_mean,
        "observation_std": policy.observation_std,
        "action_mean": policy.action_mean,
        "action_std": policy.action_std,
        "steps": policy.spec.default_steps,
        "meta": meta,
    }
    if policy.conditioned:  # a mode-conditioned policy (studio.policies.modes)
        payload["modes"] = True
        payload["target_first"] = policy.target_first
        payload["yaw_target"] = policy.yaw_target
        payload["keeps_first_mode"] = policy.keeps_first_mode
    buffer = io.BytesIO()
    torch.save(payload, buffer)  # in memory first: a failure here leaves the target as it was
    write_atomically(path, buffer.getvalue(), overwrite)


def load_policy(path: str | os.PathLike[str] | None = None) -> BasePolicy:
    """A checkpoint written by `omniguide train` (the bundled one by default)."""
    source = Path(path) if path is not None else BUNDLED
    if not source.is_file():
        hint = " (run `omniguide train` to make it)" if path is None else ""
        raise FileNotFoundError(f"{source}: no policy checkpoint{hint}")
    try:
        payload = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a bad file
        raise ValueError(f"{source}: not a readable policy checkpoint ({error})") from error
    if not isinstance(payload, dict) or payload.get("format") != "omniguide.base_policy":
        raise ValueError(f"{source}: format must be 'omniguide.base_policy'")
    if payload.get("version") != 1:
        raise ValueError(
            f"{source}: version: this build reads version 1, got {payload.get('version')!r}"
        )
    architecture = payload.get("architecture", "mlp")
    if architecture not in ARCHITECTURES:
        raise ValueError(
            f"{source}: architecture must be one of {{{', '.join(ARCHITECTURES)}}}, "
            f"got {architecture!r}"
        )
    shape_type = TransformerShape if architecture == "transformer" else NetworkShape
    network = build_network(architecture, shape_type(**payload["shape"]))
    network.load_state_dict(payload["state_dict"])
    try:
        return BasePolicy(
            network,
            payload["observation_mean"],
            payload["observation_std"],
            payload["action_mean"],
            payload["action_std"],
            steps=int(payload["steps"]),
            modes=bool(payload.get("modes", False)),
            target_first=bool(payload.get("target_first", False)),
            yaw_target=bool(payload.get("yaw_target", False)),
            keeps_first_mode=bool(payload.get("keeps_first_mode", False)),
        )
    except ValueError as error:  # say which file (say, a mode one-hot of an unknown size)
        raise ValueError(f"{source}: {error}") from error


def checkpoint_meta(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    source = Path(path) if path is not None else BUNDLED
    return dict(torch.load(source, map_location="cpu", weights_only=True).get("meta", {}))
