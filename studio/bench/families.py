"""`omniguide bench families`: which draw of each seed the obstacle-aware expert solves.

For each family and seed, draws are tried in order until the expert solves one
(studio.sim.families.search); the kept draw is recorded in the family file ("kept"), so evaluation
and the studio load that layout without running the expert. Prints, per family, the share of
seeds whose first draw was fair, the draws tried per seed and the smallest clearance kept.
"""

from __future__ import annotations

import json
import time
from typing import Any

from energies.files import write_atomically
from studio import paths
from studio.bench import run_and_report
from studio.bench.solvability import parse_seeds
from studio.sim.families import kept_attempt, search, with_kept
from studio.sim.scene import load, load_named, shipped_scenes, to_json
from studio.workers import one_thread_pool


def family_names() -> list[str]:
    return [n for n in shipped_scenes() if load_named(n).generator is not None]


def _search(job: tuple[str, int]) -> dict[str, Any]:
    name, seed = job
    attempt, tried = search(load_named(name), seed)
    return {"family": name, "seed": seed, "attempt": attempt, "tried": tried}


def record(name: str, found: dict[int, int]) -> str:
    """Adds `found` to the family file's table: the source in a checkout, else the user's copy."""
    source = paths.find("scenes", f"{name}.json")
    assert source is not None
    scene = with_kept(load(source), found)
    folder = paths.scenes_dir() if paths.checkout_root() else paths.user_folder("scenes")
    target = folder / f"{name}.json"
    text = json.dumps(to_json(scene), indent=1) + "\n"
    write_atomically(target, text, overwrite=target.exists())
    return str(target)


def run(seeds: range, names: list[str], workers: int) -> dict[str, Any]:
    start = time.perf_counter()
    jobs = []
    for name in names:
        scene = load_named(name)
        jobs += [(name, s) for s in seeds if kept_attempt(scene, s) is None]
    with one_thread_pool(workers) as pool:
        results = pool.map(_search, jobs, chunksize=1)
    report: dict[str, Any] = {"seeds": [seeds.start, seeds.stop - 1], "families": {}}
    for name in names:
        mine = [r for r in results if r["family"] == name]
        wrote = record(name, {r["seed"]: r["attempt"] for r in mine})
        scene = load_named(name)
        attempts = [kept_attempt(scene, s) for s in seeds]
        kept_checks = [r["tried"][-1] for r in mine]
        clearances = [c["clearance"] for c in kept_checks if c["clearance"] is not None]
        report["families"][name] = {
            "file": wrote,
            "searched": len(mine),
            "first_draw_fair": sum(a == 0 for a in attempts) / len(attempts),
            "mean_draws": sum((a or 0) + 1 for a in attempts) / len(attempts),
            "min_clearance": min(clearances, default=None),
        }
    report["seconds"] = time.perf_counter() - start
    return report


def print_report(report: dict[str, Any]) -> None:
    lo, hi = report["seeds"]
    print(f"fair draws, seeds {lo}-{hi} ({report['seconds']:.0f} s)")
    print(
        f"{'family':18s} {'searched':>9s} {'first fair':>11s} {'draws/seed':>11s} {'min gap':>8s}"
    )
    for name, r in report["families"].items():
        gap = "-" if r["min_clearance"] is None else f"{r['min_clearance'] * 100:.1f} cm"
        print(
            f"{name:18s} {r['searched']:9d} {r['first_draw_fair']:11.0%} "
            f"{r['mean_draws']:11.2f} {gap:>8s}"
        )
        print(f"  recorded in {r['file']}")


def main(
    seeds: str, names: str | None, workers: int, json_path: str | None, overwrite: bool
) -> int:
    chosen = names.split(",") if names else family_names()
    unknown = [n for n in chosen if n not in family_names()]
    if unknown:
        raise ValueError(f"--scenes: not families {unknown}; the families are {family_names()}")
    return run_and_report(
        lambda: run(parse_seeds(seeds), chosen, workers), print_report, json_path, overwrite
    )
