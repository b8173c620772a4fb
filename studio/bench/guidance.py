"""`omniguide bench guidance`: what guidance costs at the default setting.

Setting: B = 8 chunks, H = 16, 8 action dims, 10 steps, initial-noise selection with N = 8 and 2
steps, collision + attractor terms, the bundled base policy, a 2 cm field over a 1.2 × 1.2 × 1.0 m
workspace built from a 200k-point tabletop cloud. Everything is measured in this one run, so the
ratios compare like with like; measurements that are compared (eager against fused, guided against
unguided) are timed in turns, repeat by repeat, so a change in the machine's load hits them alike.

"eager" is the autograd guidance step (sample(fused=False)), "fused" the closed-form one
(energies/fused.py, what sample() runs by default). The accuracy figures compare the two on this
setting in float32: the step's action gradient and the chunks sampled from the same noise.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
import torch

from energies import (
    AttractorEnergy,
    CollisionEnergy,
    Guidance,
    JointPositionDecoder,
    Panda,
    SamplerSettings,
    Term,
    VoxelDistanceField,
    fused_native,
    sample,
)
from energies.field_cache import FieldCache
from energies.fused import fuse
from studio.bench import run_and_report, torch_threads
from studio.policies.checkpoint import load_policy
from studio.policies.network import BasePolicy

WORKSPACE_LOWER = (-0.1, -0.6, -0.05)
WORKSPACE_UPPER = (1.1, 0.6, 0.95)

TARGETS_MS = {
    "guidance_step_overhead": 1.0,
    "guidance_step_fused": 1.0,
    "guided_chunk_identity": 30.0,
    "field_build_2cm": 30.0,
}
# Ratios of medians measured in this run: (numerator, denominator, bound, "min" or "max").
RATIO_TARGETS = {
    "step_eager_over_fused": ("guidance_step_overhead", "guidance_step_fused", 3.0, "min"),
    "guided_fused_over_unguided": ("guided_chunk_identity", "unguided_chunk", 2.5, "max"),
}
RATIOS = {
    **{name: (a, b) for name, (a, b, _, _) in RATIO_TARGETS.items()},
    "guided_eager_over_unguided": ("guided_chunk_identity_eager", "unguided_chunk"),
    "guided_policy_fused_over_unguided": ("guided_chunk_policy", "unguided_chunk"),
    "guided_policy_eager_over_unguided": ("guided_chunk_policy_eager", "unguided_chunk"),
    "chunk_eager_over_fused": ("guided_chunk_identity_eager", "guided_chunk_identity"),
    "field_build_over_reuse": ("field_build_2cm", "field_reuse_2cm"),
    "step_numpy_loops_over_c_loops": ("guidance_step_fused_numpy_loops", "guidance_step_fused"),
    "step_one_thread_over_threads": ("guidance_step_fused_one_thread", "guidance_step_fused"),
}


@dataclass(frozen=True)
class BenchSetting:
    batch: int = 8
    horizon: int = 16
    action_dim: int = 8
    steps: int = 10
    init_candidates: int = 8
    init_steps: int = 2
    cloud_points: int = 200_000


def tabletop_cloud(count: int, seed: int = 0) -> np.ndarray:
    """Points on a table top and on the faces of four boxes in front of the robot."""
    rng = np.random.default_rng(seed)
    boxes = [  # centre, half extents
        ((0.55, 0.0, -0.025), (0.5, 0.6, 0.025)),  # the table's top slab
        ((0.5, 0.25, 0.15), (0.05, 0.05, 0.15)),
        ((0.6, -0.2, 0.1), (0.08, 0.04, 0.1)),
        ((0.4, -0.05, 0.25), (0.03, 0.15, 0.03)),
        ((0.75, 0.05, 0.05), (0.04, 0.04, 0.05)),
    ]
    areas = np.array([8 * (h[0] * h[1] + h[1] * h[2] + h[0] * h[2]) for _, h in boxes])
    counts = rng.multinomial(count, areas / areas.sum())
    parts = []
    for (centre, half), n in zip(boxes, counts, strict=True):
        u = rng.uniform(-1.0, 1.0, (n, 3))
        axis = rng.integers(0, 3, n)
        u[np.arange(n), axis] = rng.choice([-1.0, 1.0], n)  # push onto a face
        parts.append(np.asarray(centre) + u * np.asarray(half))
    return np.concatenate(parts).astype(np.float32)


def timed(fn: Callable[[], Any], repeats: int, warmup: int = 2) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - start) * 1e3)
    return _stats(samples)


def _stats(samples: list[float]) -> dict[str, float]:
    quartiles = statistics.quantiles(samples, n=4) if len(samples) > 1 else samples * 3
    return {
        "median_ms": statistics.median(samples),
        "p25_ms": quartiles[0],
        "p75_ms": quartiles[2],
        "min_ms": min(samples),
        "max_ms": max(samples),
        "repeats": float(len(samples)),
    }


def timed_together(
    fns: dict[str, Callable[[], Any]], repeats: int, warmup: int = 2
) -> dict[str, dict[str, float]]:
    """Times each function once per round, in turns, for `repeats` rounds."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            samples[name].append((time.perf_counter() - start) * 1e3)
    return {name: _stats(values) for name, values in samples.items()}


@dataclass(frozen=True)
class Setup:
    """The bench's guidance problem on one device: policy, decoder, field and guidance."""

    robot: Panda
    policy: BasePolicy
    context: torch.Tensor
    decoder: JointPositionDecoder
    cloud: np.ndarray
    field: VoxelDistanceField
    guidance: Guidance
    device: torch.device


def make_setup(
    setting: BenchSetting, policy: BasePolicy | None = None, device: str = "cpu"
) -> Setup:
    """`policy` (default the bundled one) moved to `device`, with everything else there too."""
    robot = Panda(device=device)
    policy = (policy if policy is not None else load_policy()).to(device)
    # The observation the policy saw on average: its chunks decode to the poses it was trained on.
    context = policy.prepare(policy.observation_mean)
    decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
    cloud = tabletop_cloud(setting.cloud_points)
    field = VoxelDistanceField.from_points(
        cloud, WORKSPACE_LOWER, WORKSPACE_UPPER, 0.02, device=device
    )
    guidance = Guidance(
        [
            Term("collision", 0.02, CollisionEnergy(field, barrier=0.15)),
            Term("attractor", 5.0, AttractorEnergy((0.55, 0.1, 0.2), sigma=0.1)),
        ]
    )
    where = torch.zeros((), device=device).device
    return Setup(robot, policy, context, decoder, cloud, field, guidance, where)


def synced(fn: Callable[[], Any], device: torch.device) -> Callable[[], Any]:
    """fn, waiting for the device's queued work before returning (so a timer sees all of it)."""
    if device.type != "cuda":
        return fn

    def call() -> Any:
        out = fn()
        torch.cuda.synchronize(device)
        return out

    return call


def chunk_timings(
    setup: Setup, setting: BenchSetting, repeats: int, eager: bool = True
) -> dict[str, dict[str, float]]:
    """Unguided and guided chunks (identity and policy Jacobians, fused and eager), in turns."""
    identity = SamplerSettings(
        steps=setting.steps, init_candidates=setting.init_candidates, init_steps=setting.init_steps
    )
    through = replace(identity, jacobian="policy")
    generator = torch.Generator(device=setup.device).manual_seed(0)

    def chunk(
        guide: Guidance | None, settings: SamplerSettings, fused: bool = True
    ) -> Callable[[], Any]:
        call = partial(
            sample,
            setup.policy,
            setup.decoder,
            guide,
            setup.context,
            setting.batch,
            settings,
            generator,
            fused=fused,
            device=setup.device,
        )
        return synced(call, setup.device)

    fns = {
        "unguided_chunk": chunk(None, identity),
        "guided_chunk_identity": chunk(setup.guidance, identity),
        "guided_chunk_identity_eager": chunk(setup.guidance, identity, fused=False),
        "guided_chunk_policy": chunk(setup.guidance, through),
        "guided_chunk_policy_eager": chunk(setup.guidance, through, fused=False),
    }
    if not eager:
        fns = {k: f for k, f in fns.items() if not k.endswith("_eager")}
    return timed_together(fns, repeats)


def run(
    repeats: int = 20, setting: BenchSetting = BenchSetting(), device: str = "cpu"
) -> dict[str, Any]:
    torch.manual_seed(0)
    setup = make_setup(setting, device=device)
    robot, policy, context, decoder = setup.robot, setup.policy, setup.context, setup.decoder
    cloud, guidance, where = setup.cloud, setup.guidance, setup.device
    identity = SamplerSettings(
        steps=setting.steps, init_candidates=setting.init_candidates, init_steps=setting.init_steps
    )
    generator = torch.Generator(device=where).manual_seed(0)
    results: dict[str, dict[str, Any]] = dict(chunk_timings(setup, setting, repeats))
    # One guidance step on B chunks: decode (kinematics), energies (field queries), backward.
    clean = torch.randn(
        setting.batch, setting.horizon, setting.action_dim, generator=generator, device=where
    )
    step_repeats = repeats * 10
    leaf = clean.clone().requires_grad_(True)
    results["step_kinematics"] = timed(synced(lambda: decoder(leaf), where), step_repeats)
    trajectory = decoder(leaf)
    results["step_energies"] = timed(
        synced(lambda: guidance(trajectory).total, where), step_repeats
    )

    def backward() -> torch.Tensor:
        value = guidance(decoder(leaf)).total.sum()
        return torch.autograd.grad(value, leaf)[0]

    fast = fuse(decoder, guidance, torch.float32, where)
    assert fast is not None, "the bench's guidance is one the fused step covers"
    weights = {t.name: t.weight for t in guidance.terms}

    def fused_step() -> torch.Tensor:
        return fast.gradient(clean, weights)[1]

    contenders = {
        "guidance_step_overhead": synced(backward, where),
        "guidance_step_fused": synced(fused_step, where),
    }
    if fast.host is not None and fast.host.native:  # the same step with its loops in NumPy
        numpy_loops = fuse(decoder, guidance, torch.float32, where, native=False)
        assert numpy_loops is not None
        contenders["guidance_step_fused_numpy_loops"] = lambda: numpy_loops.gradient(
            clean, weights
        )[1]
    if fast.host is not None and fast.host.native and fused_native.parallel_threads() > 1:
        contenders["guidance_step_fused_one_thread"] = partial(_on_one_thread, fused_step)
    steps = timed_together(contenders, step_repeats)
    whole = steps["guidance_step_overhead"]
    results.update(steps)
    results["step_backward"] = {
        "median_ms": whole["median_ms"]
        - results["step_kinematics"]["median_ms"]
        - results["step_energies"]["median_ms"],
        "note": "overhead median minus the kinematics and energies medians",
    }
    tau = torch.zeros(setting.batch, device=where)
    results["policy_velocity_B8"] = timed(
        synced(lambda: policy.velocity(clean, tau, context), where), step_repeats
    )

    # The same kinematics through pytorch-kinematics' own forward_kinematics (the baseline).
    pk_step = _pytorch_kinematics_step(setting, clean.cpu())  # pytorch-kinematics on the CPU
    results["pk_kinematics_fwd_bwd"] = timed(pk_step, step_repeats)
    cpu_robot = robot if where.type == "cpu" else Panda()
    results["ours_kinematics_fwd_bwd"] = timed(
        _our_kinematics_step(cpu_robot, setting, clean.cpu()), step_repeats
    )

    for voxel, name in ((0.02, "field_build_2cm"), (0.01, "field_build_1cm")):
        results[name] = timed(
            lambda v=voxel: VoxelDistanceField.from_points(
                cloud, WORKSPACE_LOWER, WORKSPACE_UPPER, v
            ),
            max(3, repeats // 2),
            warmup=1,
        )

    results.update(_field_reuse(cloud, max(3, repeats // 2)))
    summary = {
        name: {
            "target_ms": target,
            "median_ms": results[name]["median_ms"],
            "met": results[name]["median_ms"] <= target,
        }
        for name, target in TARGETS_MS.items()
    }
    ratios = {
        name: results[a]["median_ms"] / results[b]["median_ms"]
        for name, (a, b) in RATIOS.items()
        if a in results and b in results  # no NumPy-loop figure where the C loops are not built
    }
    ratio_targets = {
        name: {
            "ratio": ratios[name],
            "bound": bound,
            "kind": kind,
            "met": ratios[name] >= bound if kind == "min" else ratios[name] <= bound,
        }
        for name, (_, _, bound, kind) in RATIO_TARGETS.items()
    }

    def chunk_from(noise: torch.Tensor, fused: bool) -> Any:
        return sample(
            policy, decoder, guidance, context, setting.batch, identity, noise=noise, fused=fused
        )

    candidates = torch.randn(
        setting.batch,
        setting.init_candidates,
        setting.horizon,
        setting.action_dim,
        generator=generator,
        device=where,
    )
    accuracy = _accuracy(backward(), fused_step(), chunk_from, candidates)
    ratio = (
        results["pk_kinematics_fwd_bwd"]["median_ms"]
        / results["ours_kinematics_fwd_bwd"]["median_ms"]
    )
    return {
        "setting": setting.__dict__,
        "device": str(where),
        "machine": {
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "c_loop_threads": fused_native.parallel_threads(),
            "torch": torch.__version__,
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "results": results,
        "targets": summary,
        "ratios": ratios,
        "ratio_targets": ratio_targets,
        "accuracy": accuracy,
        "kinematics_speedup_vs_pytorch_kinematics": ratio,
    }


def _on_one_thread(fn: Callable[[], Any]) -> Any:
    with torch_threads(1):
        return fn()


def _accuracy(
    eager_gradient: torch.Tensor,
    fused_gradient: torch.Tensor,
    chunk_from: Callable[[torch.Tensor, bool], Any],
    noise: torch.Tensor,
) -> dict[str, float]:
    """Fused against eager on this setting (float32): one step's gradient, and whole chunks
    sampled from the same noise candidates."""
    fused, eager = chunk_from(noise, True), chunk_from(noise, False)
    return {
        "step_gradient_max_abs_diff": float((fused_gradient - eager_gradient).abs().max()),
        "step_gradient_max_abs": float(eager_gradient.abs().max()),
        "chunk_max_abs_diff": float((fused.actions - eager.actions).abs().max()),
        "chunk_energy_max_abs_diff": float((fused.energy - eager.energy).abs().max()),
        "chunk_energy_max_abs": float(eager.energy.abs().max()),
    }


def _field_reuse(cloud: np.ndarray, repeats: int) -> dict[str, dict[str, float]]:
    """A field cache's hit (the cloud unchanged: its occupancy is compared, the distance transform
    skipped) against a fresh build, in turns."""
    cache = FieldCache()

    def reuse() -> Any:
        return cache.field(cloud, WORKSPACE_LOWER, WORKSPACE_UPPER, 0.02)

    reuse()
    timings = timed_together(
        {
            "field_build_2cm_again": lambda: VoxelDistanceField.from_points(
                cloud, WORKSPACE_LOWER, WORKSPACE_UPPER, 0.02
            ),
            "field_reuse_2cm": reuse,
        },
        repeats,
        warmup=1,
    )
    assert cache.builds == 1, "an unchanged cloud rebuilt the field"
    return timings


def _pytorch_kinematics_step(setting: BenchSetting, clean: torch.Tensor) -> Callable[[], None]:
    import contextlib
    import io

    import pytorch_kinematics as pk

    from energies.robot import urdf_text

    with contextlib.redirect_stderr(io.StringIO()):
        chain = pk.build_chain_from_urdf(urdf_text().encode())
    q = torch.zeros(setting.batch * setting.horizon, 9, requires_grad=True)
    with torch.no_grad():
        q[:, :7] = clean.reshape(-1, setting.action_dim)[:, :7]

    def step() -> None:
        frames = chain.forward_kinematics(q)
        total = sum(t.get_matrix()[:, :3, :].sum() for t in frames.values())
        torch.autograd.grad(total, q)  # type: ignore[arg-type]

    return step


def _our_kinematics_step(
    robot: Panda, setting: BenchSetting, clean: torch.Tensor
) -> Callable[[], None]:
    q = clean.reshape(-1, setting.action_dim)[:, :7].clone().requires_grad_(True)

    def step() -> None:
        state = robot.forward(q)
        total = state.frame_rot.sum() + state.frame_pos.sum() + state.sphere_centres.sum()
        torch.autograd.grad(total, q)

    return step


def print_report(report: dict[str, Any]) -> None:
    print(
        f"guidance benchmark  (torch {report['machine']['torch']}, "
        f"{report['machine']['torch_threads']} threads, {report['machine']['cpus']} CPUs, "
        f"C loops on {report['machine'].get('c_loop_threads', 0)} threads)"
    )
    print(f"{'measurement':32s} {'median ms':>10s} {'p25':>8s} {'p75':>8s} {'min':>8s}")
    for name, r in report["results"].items():
        if "p25_ms" in r:
            print(
                f"{name:32s} {r['median_ms']:10.3f} {r['p25_ms']:8.3f} {r['p75_ms']:8.3f} "
                f"{r['min_ms']:8.3f}"
            )
        else:
            print(f"{name:32s} {r['median_ms']:10.3f}   ({r['note']})")
    print(
        "our kinematics vs pytorch-kinematics: "
        f"{report['kinematics_speedup_vs_pytorch_kinematics']:.2f}x faster"
    )
    for name, value in report["ratios"].items():
        a, b = RATIOS[name]
        print(f"ratio {name:36s} {value:7.2f}x  ({a} / {b})")
    a = report["accuracy"]
    print(
        f"fused vs eager: step gradient max |diff| {a['step_gradient_max_abs_diff']:.2e} "
        f"(max |g| {a['step_gradient_max_abs']:.2f}); chunks from the same noise max |diff| "
        f"{a['chunk_max_abs_diff']:.2e}, energies {a['chunk_energy_max_abs_diff']:.2e} "
        f"(max {a['chunk_energy_max_abs']:.1f})"
    )
    for name, t in report["targets"].items():
        verdict = "met" if t["met"] else "MISSED"
        print(f"target {name}: {t['median_ms']:.2f} ms vs <= {t['target_ms']:.0f} ms: {verdict}")
    for name, t in report["ratio_targets"].items():
        verdict = "met" if t["met"] else "MISSED"
        sign = ">=" if t["kind"] == "min" else "<="
        print(f"target {name}: {t['ratio']:.2f}x vs {sign} {t['bound']:.1f}x: {verdict}")


def main(json_path: str | None, repeats: int, overwrite: bool, device: str = "cpu") -> int:
    """`omniguide bench guidance` (studio.cli refuses --device cuda without CUDA before this)."""
    return run_and_report(lambda: run(repeats, device=device), print_report, json_path, overwrite)
