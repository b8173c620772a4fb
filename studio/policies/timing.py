"""Velocity cost of both architectures on this CPU, float32, in one run:

    python -m studio.policies.timing [--threads N]

prints, per architecture at its default shape, the parameter count and the lower-quartile wall
time in ms of one policy.velocity call (no gradient) and of one call plus its VJP (what
jacobian="policy" adds per guided step), for B = 8 and B = 64 chunks.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from studio.policies.network import ARCHITECTURES, BasePolicy, build_network


def _lower_quartile_ms(call: Callable[[], object], repeats: int) -> float:
    for _ in range(3):
        call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 4] * 1e3


def measure(architecture: str, batch: int, repeats: int) -> tuple[int, float, float]:
    """(parameters, velocity ms, velocity + VJP ms) for one batch size."""
    torch.manual_seed(0)
    policy = BasePolicy(build_network(architecture))
    context = policy.prepare(torch.zeros(policy.observation_mean.shape[0]))
    generator = torch.Generator().manual_seed(0)
    actions = torch.randn(batch, policy.spec.horizon, policy.spec.action_dim, generator=generator)
    tau = torch.full((batch,), 0.4)

    def forward() -> object:
        with torch.no_grad():
            return policy.velocity(actions, tau, context)

    def with_vjp() -> object:
        leaf = actions.detach().requires_grad_(True)
        return torch.autograd.grad(policy.velocity(leaf, tau, context).sum(), leaf)

    parameters = sum(p.numel() for p in policy.network.parameters())
    return parameters, _lower_quartile_ms(forward, repeats), _lower_quartile_ms(with_vjp, repeats)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Velocity cost of both architectures (CPU, float32)."
    )
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"float32 CPU, {args.threads} intra-op threads, lower quartile of {args.repeats} calls")
    for architecture in ARCHITECTURES:
        cells = []
        for batch in (8, 64):
            parameters, forward, vjp = measure(architecture, batch, args.repeats)
            cells.append(f"B={batch}: velocity {forward:7.2f} ms, +VJP {vjp:7.2f} ms")
        print(f"{architecture:12s} {parameters:>10,} parameters  " + "  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
