"""Writes an evaluation's results: episodes and summary as JSON, a Markdown table, PNG plots."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402

from energies.files import write_atomically  # noqa: E402

JOURNAL = "episodes.jsonl"  # one line per finished episode, written as they finish
OUTPUTS = ("results.json", "results.md", "rates.png", "sensitivity.png", JOURNAL)
# the three rates of a row, as (key, legend label, colour); safe success is the paper's headline
RATES = (
    ("success", "success", "#3a7"),
    ("safe", "safety", "#37a"),
    ("safe_success", "safe success", "#a53"),
)


def check_out_dir(out: Path, overwrite: bool) -> None:
    """Refuses, before any trial runs, to replace earlier results unless told to."""
    if overwrite:
        return
    existing = [name for name in OUTPUTS if (out / name).exists()]
    if existing:
        raise FileExistsError(f"{out}: holds {', '.join(existing)}; pass --overwrite to replace")


def _pct(rate: dict[str, Any]) -> str:
    low, high = rate["ci95"]
    return f"{rate['rate']:.0%} [{low:.0%}, {high:.0%}]"


def _error_bars(rate: dict[str, Any]) -> tuple[float, float]:
    """Distances from the rate down and up to its interval's ends, never negative.

    The Wilson bounds at a 0% or 100% rate come out of floating point a hair inside the rate
    (1 - 1e-16, or 1e-17), which matplotlib refuses as a negative error bar.
    """
    low, high = rate["ci95"]
    return (max(0.0, rate["rate"] - low), max(0.0, high - rate["rate"]))


def markdown(report: dict[str, Any]) -> str:
    lines = [
        f"# {report['title']}",
        "",
        f"`{report['command']}` — {report['trials']} trials per row, seeds "
        f"{report['seed']}–{report['seed'] + report['trials'] - 1}, {report['seconds']:.0f} s.",
        "",
        "| task | condition | success (95% CI) | safety (95% CI) | safe success (95% CI) | "
        "re-plan ms | perception / field / policy / guidance / other ms | achieved |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in report["rows"]:
        lat = row["latency_ms"]
        known = ("perception", "field", "policy", "guidance")
        other = sum(v for k, v in lat.items() if k not in known)
        split = " / ".join(f"{lat.get(k, 0.0):.0f}" for k in known) + f" / {other:.0f}"
        label = row["condition"] + (f" ({row['label']})" if row["label"] else "")
        achieved = ", ".join(f"{k}: {v}" for k, v in sorted(row["achieved"].items()))
        lines.append(
            f"| {row['task']} | {label} | {_pct(row['success'])} | {_pct(row['safe'])} | "
            f"{_pct(row['safe_success'])} | {row['replan_ms']:.0f} | {split} | {achieved} |"
        )
    return "\n".join(lines + _drawer_lines(report["rows"])) + "\n"


def _drawer_lines(rows: list[dict[str, Any]]) -> list[str]:
    """A drawer task's rates per instructed drawer (runner.by_drawer), as a second table."""
    drawn = [r for r in rows if r.get("by_drawer")]
    if not drawn:
        return []
    lines = [
        "",
        "| task | condition | drawer | trials | success (95% CI) | safety (95% CI) | "
        "safe success (95% CI) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in drawn:
        label = row["condition"] + (f" ({row['label']})" if row["label"] else "")
        for drawer, part in row["by_drawer"].items():
            lines.append(
                f"| {row['task']} | {label} | {drawer} | {part['trials']} | "
                f"{_pct(part['success'])} | {_pct(part['safe'])} | {_pct(part['safe_success'])} |"
            )
    return lines


def _save_figure(figure: Any, path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass --overwrite to replace it")
    buffer = io.BytesIO()
    try:
        figure.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    finally:
        plt.close(figure)
    write_atomically(path, buffer.getvalue(), overwrite=True)


def rates_plot(rows: list[dict[str, Any]], path: Path, overwrite: bool) -> None:
    """Success, safety and safe success per (task, condition) with their 95% Wilson intervals."""
    labels = [
        f"{r['task']}\n{r['condition']}{' ' + r['label'] if r['label'] else ''}" for r in rows
    ]
    figure, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(rows)), 4.0))
    width = 0.27
    for k, (key, name, colour) in enumerate(RATES):
        bars = [_error_bars(r[key]) for r in rows]
        xs = [i + (k - 1) * width for i in range(len(rows))]
        ax.bar(
            xs,
            [r[key]["rate"] for r in rows],
            width,
            yerr=[[b[0] for b in bars], [b[1] for b in bars]],
            capsize=3,
            color=colour,
            label=name,
        )
    ax.set_xticks(range(len(rows)), labels, fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (95% Wilson interval)")
    ax.legend()
    _save_figure(figure, path, overwrite)


def sensitivity_plot(rows: list[dict[str, Any]], path: Path, overwrite: bool) -> None:
    """Success, safety and safe success against the collision weight λ_C, semi-log."""
    rows = sorted(rows, key=lambda r: float(r["label"]))
    weights = [float(r["label"]) for r in rows]
    figure, ax = plt.subplots(figsize=(6.0, 4.0))
    for key, name, colour in RATES:
        rate = [r[key]["rate"] for r in rows]
        ax.fill_between(
            weights,
            [r[key]["ci95"][0] for r in rows],
            [r[key]["ci95"][1] for r in rows],
            color=colour,
            alpha=0.15,
        )
        ax.plot(weights, rate, "o-", color=colour, label=name)
    ax.set_xscale("log")
    ax.set_xlabel("collision weight λ_C")
    ax.set_ylabel("rate (95% Wilson interval)")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"{rows[0]['task']}, {rows[0]['condition']}, {rows[0]['trials']} trials each")
    ax.legend()
    _save_figure(figure, path, overwrite)


def write_report(report: dict[str, Any], out: Path, overwrite: bool) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "results.json", out / "results.md", out / "rates.png"]
    write_atomically(written[0], json.dumps(report, indent=1) + "\n", overwrite)
    write_atomically(written[1], markdown(report), overwrite)
    rates_plot(report["rows"], written[2], overwrite)
    if report.get("sweep"):
        written.append(out / "sensitivity.png")
        sensitivity_plot(report["rows"], written[-1], overwrite)
    return written
