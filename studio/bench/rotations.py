"""`python -m studio.bench.rotations`: our rotation maps against the libraries', in one run.

energies.so3.exp_map (the relative decoder's step, forward and backward on (64, 16, 3)) against
pytorch_kinematics.transforms (and roma, where it is installed), with each one's derivative at
zero angle and its value error against scipy at small angles; energies.ik.rotation_error against
the same libraries' matrix -> rotation vector at the IK's batch sizes (1 target, 50 seeds) and
at 256. One thread; each time is the best of interleaved rounds. Ratios are library / ours.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from pytorch_kinematics.transforms import rotation_conversions as rc
from pytorch_kinematics.transforms import so3
from scipy.spatial.transform import Rotation

from energies.ik import rotation_error
from energies.so3 import exp_map, skew
from studio.bench import run_and_report

Fn = Callable[..., torch.Tensor]


def _exp_maps() -> dict[str, Fn]:
    maps: dict[str, Fn] = {
        "ours": exp_map,
        "pk axis_angle_to_matrix": rc.axis_angle_to_matrix,
        "pk so3_exp_map": lambda v: so3.so3_exp_map(v.reshape(-1, 3)).reshape(*v.shape, 3),
    }
    try:
        import roma  # pyright: ignore[reportMissingImports]

        maps["roma rotvec_to_rotmat"] = roma.rotvec_to_rotmat
    except ImportError:
        pass
    return maps


def _log_maps() -> dict[str, Fn]:
    def pk(current: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        quat = rc.matrix_to_quaternion(target @ current.transpose(-1, -2))
        return rc.quaternion_to_axis_angle(rc.standardize_quaternion(quat))

    maps: dict[str, Fn] = {"ours": rotation_error, "pk matrix_to_quaternion": pk}
    try:
        import roma  # pyright: ignore[reportMissingImports]

        maps["roma rotmat_to_rotvec"] = lambda c, t: roma.rotmat_to_rotvec(t @ c.transpose(-1, -2))
    except ImportError:
        pass
    return maps


def _best_us(runs: list[Callable[[], Any]], repeats: int, rounds: int = 15) -> list[float]:
    best = [math.inf] * len(runs)
    for _ in range(rounds):
        for i, run in enumerate(runs):
            start = time.perf_counter()
            for _ in range(repeats):
                run()
            best[i] = min(best[i], (time.perf_counter() - start) / repeats * 1e6)
    return best


def _rotations(n: int, seed: int) -> torch.Tensor:
    rotvecs = np.random.default_rng(seed).uniform(-1.8, 1.8, (n, 3))  # up to ~pi rad
    return torch.as_tensor(Rotation.from_rotvec(rotvecs).as_matrix())


def measure(repeats: int) -> dict[str, Any]:
    torch.set_num_threads(1)
    warnings.simplefilter("ignore", DeprecationWarning)  # pk's axis_angle_to_matrix warns
    report: dict[str, Any] = {"exp_map": {}, "log_map": {}}
    exps = _exp_maps()
    for dtype in (torch.float32, torch.float64):
        v = (0.3 * torch.randn(64, 16, 3, generator=torch.Generator().manual_seed(0))).to(dtype)
        v.requires_grad_()
        times = _best_us([lambda f=f, v=v: f(v).sum().backward() for f in exps.values()], repeats)
        report["exp_map"][str(dtype)] = {n: t for n, t in zip(exps, times, strict=True)}
    zero = torch.zeros(3, dtype=torch.float64)
    small = torch.tensor([[1e-3, -2e-3, 5e-4], [3e-5, 0.0, 0.0]], dtype=torch.float64)
    scipy = torch.as_tensor(Rotation.from_rotvec(small.numpy()).as_matrix())
    for name, f in exps.items():
        jac = torch.autograd.functional.jacobian(lambda x, f=f: f(x[None])[0], zero)
        assert isinstance(jac, torch.Tensor)  # one input, one output: (3, 3, 3)
        eye = torch.eye(3, dtype=torch.float64)
        error = max(float((jac[..., k] - skew(eye[k])).abs().max()) for k in range(3))
        report["exp_map"][f"{name} derivative error at 0"] = error
        report["exp_map"][f"{name} value error below 0.01 rad"] = float(
            (f(small) - scipy).abs().max()
        )
    logs = _log_maps()
    for n in (1, 50, 256):
        current, target = _rotations(n, seed=0), _rotations(n, seed=1)
        runs = [lambda f=f, c=current, t=target: f(c, t) for f in logs.values()]
        times = _best_us(runs, repeats)
        report["log_map"][f"N={n}"] = {k: t for k, t in zip(logs, times, strict=True)}
    return report


def show(report: dict[str, Any]) -> None:
    for kind, rows in report.items():
        for label, row in rows.items():
            if isinstance(row, dict):
                ours = row["ours"]
                cells = ", ".join(f"{k} {t:.0f} us ({t / ours:.2f}x)" for k, t in row.items())
                print(f"{kind} {label}: {cells}")
            else:
                print(f"{kind} {label}: {row:.1e}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studio.bench.rotations")
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--json", metavar="PATH")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    return run_and_report(lambda: measure(args.repeats), show, args.json, args.overwrite)


if __name__ == "__main__":
    raise SystemExit(main())
