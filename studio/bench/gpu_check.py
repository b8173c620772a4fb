"""Guided against unguided chunks on a CUDA device, for a CUDA machine when one is available:

    python -m studio.bench.gpu_check [--repeats N] [--json PATH]

prints, for the bundled policy and for a policy expert of π0's action-expert size (a
ChunkTransformer of width 1024 and 16 layers, about 307M parameters, random weights: timing
depends on the size only), the median ms of an unguided chunk and of guided chunks (fused and
eager guidance step, identity and policy Jacobians) at `omniguide bench guidance`'s setting,
and their ratios, all on the GPU in one run. Without a CUDA device it says so and exits with
status 2, measuring nothing.
`--device cpu` runs the same on the CPU (to check the script; the expert is slow there).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import torch

from studio.bench.guidance import BenchSetting, chunk_timings, make_setup
from studio.policies.network import BasePolicy, TransformerShape, build_network

EXPERT = {"width": 1024, "layers": 16, "heads": 8, "mlp_ratio": 4}  # π0's expert: ~300M


def expert_policy(width: int, layers: int, heads: int, mlp_ratio: int) -> BasePolicy:
    """A randomly initialised ChunkTransformer policy of the given size."""
    torch.manual_seed(0)
    shape = TransformerShape(width=width, layers=layers, heads=heads, mlp_ratio=mlp_ratio)
    return BasePolicy(build_network("transformer", shape))


def measure(
    policy: BasePolicy | None, device: str, repeats: int, setting: BenchSetting
) -> dict[str, Any]:
    setup = make_setup(setting, policy, device)
    network = setup.policy.network
    timings = chunk_timings(setup, setting, repeats)
    medians = {name: t["median_ms"] for name, t in timings.items()}
    unguided = medians["unguided_chunk"]
    return {
        "parameters": sum(p.numel() for p in network.parameters()),
        "median_ms": medians,
        "over_unguided": {
            name: ms / unguided for name, ms in medians.items() if name != "unguided_chunk"
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studio.bench.gpu_check", description=__doc__)
    parser.add_argument("--device", choices=["cuda", "cpu"], default="cuda")
    parser.add_argument("--repeats", type=int, default=10, help="timed chunks of each kind")
    parser.add_argument("--json", metavar="PATH", help="also write the figures here")
    parser.add_argument(
        "--expert-width", type=int, default=EXPERT["width"], help="the large policy's width"
    )
    parser.add_argument(
        "--expert-layers", type=int, default=EXPERT["layers"], help="the large policy's layers"
    )
    args = parser.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        print(
            "gpu_check: no CUDA device is available (torch.cuda.is_available() is False, "
            f"torch {torch.__version__}); nothing was measured. Run it on a CUDA machine.",
            file=sys.stderr,
        )
        return 2
    setting = BenchSetting()
    expert = dict(EXPERT, width=args.expert_width, layers=args.expert_layers)
    report: dict[str, Any] = {
        "device": torch.cuda.get_device_name() if args.device == "cuda" else "cpu",
        "torch": torch.__version__,
        "setting": setting.__dict__,
        "policies": {},
    }
    for name, policy in (("bundled", None), ("expert", expert_policy(**expert))):
        result = measure(policy, args.device, args.repeats, setting)
        report["policies"][name] = result
        print(f"{name} policy ({result['parameters'] / 1e6:.1f}M parameters) on {report['device']}")
        for kind, ms in result["median_ms"].items():
            ratio = result["over_unguided"].get(kind)
            tail = "" if ratio is None else f"  {ratio:5.2f}x unguided"
            print(f"  {kind:30s} {ms:9.2f} ms{tail}")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
