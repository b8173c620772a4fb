"""The evaluation report: rows with three rates, the Markdown table and the plots, at every rate."""

import json
import math
from typing import Any

import pytest

from studio.eval.report import markdown, write_report
from studio.eval.runner import safe_success, summarise


def episode(seed: int, success: bool, safe: bool, label: str = "") -> dict[str, Any]:
    """A hand-made episode dict with the fields summarise reads."""
    return {
        "task": "single_pick",
        "condition": "full",
        "label": label,
        "seed": seed,
        "success": success,
        "safe": safe,
        "timings": {"perception": 90.0, "field": 5.0, "policy": 7.0, "guidance": 14.0},
        "sampling_ms": 120.0,
        "control_hz": 8.0,
        "replans": 11,
        "achieved": "red_cube" if success else None,
    }


def report_of(episodes: list[dict[str, Any]], sweep: list[float] | None = None) -> dict[str, Any]:
    return {
        "title": "test",
        "command": "omniguide eval --task single_pick",
        "trials": len(episodes) // max(1, len(sweep or [])),
        "seed": 0,
        "seconds": 1.0,
        "sweep": sweep or [],
        "rows": summarise(episodes),
        "episodes": episodes,
    }


def test_safe_success_counts_episodes_that_are_both_successful_and_safe():
    # 3 of 4 succeed, 2 of those safely; the failure is safe and must not count
    episodes = [
        episode(0, True, True),
        episode(1, True, True),
        episode(2, True, False),
        episode(3, False, True),
    ]
    (row,) = summarise(episodes)
    assert (row["success"]["count"], row["safe"]["count"]) == (3, 3)
    assert row["safe_success"]["count"] == 2
    assert row["safe_success"]["rate"] == 0.5
    low, high = row["safe_success"]["ci95"]
    assert 0.0 < low < 0.5 < high < 1.0
    assert safe_success(episodes) == row["safe_success"]
    table = markdown(report_of(episodes))
    assert "safe success (95% CI)" in table
    assert "| 75% [30%, 95%] | 75% [30%, 95%] | 50% [15%, 85%] |" in table


@pytest.mark.parametrize("trials", [1, 6, 11, 50])
@pytest.mark.parametrize("outcome", [True, False], ids=["rate 100%", "rate 0%"])
def test_report_is_written_at_rates_of_exactly_zero_and_one(tmp_path, trials, outcome):
    """6 of 6 gave a Wilson upper bound of 1 - 1e-16 and 0 of 11 a lower bound of 3e-17:
    negative error bars, which matplotlib refused after results.json was written."""
    episodes = [episode(s, outcome, outcome) for s in range(trials)]
    written = write_report(report_of(episodes), tmp_path, overwrite=False)
    assert [p.name for p in written] == ["results.json", "results.md", "rates.png"]
    (row,) = json.loads((tmp_path / "results.json").read_text())["rows"]
    for key in ("success", "safe", "safe_success"):
        assert row[key]["rate"] == float(outcome)
    assert (tmp_path / "rates.png").stat().st_size > 1000
    text = (tmp_path / "results.md").read_text()
    expected = "100% [" if outcome else "| 0% [0%, "
    assert text.count(expected) == 3


def test_sensitivity_plot_is_written_with_rates_of_zero_and_one(tmp_path):
    sweep = [0.01, 0.1, 1.0]
    episodes = [
        episode(s, success=w >= 1.0, safe=w >= 0.1, label=f"{w:.3g}")
        for w in sweep
        for s in range(6)
    ]
    written = write_report(report_of(episodes, sweep), tmp_path, overwrite=False)
    assert (tmp_path / "sensitivity.png") in written
    assert (tmp_path / "sensitivity.png").stat().st_size > 1000
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert [r["safe_success"]["rate"] for r in rows] == [0.0, 0.0, 1.0]
    with pytest.raises(FileExistsError):
        write_report(report_of(episodes, sweep), tmp_path, overwrite=False)


@pytest.mark.parametrize(("k", "n"), [(0, 50), (50, 50), (10, 50), (1, 2), (3, 7)])
def test_the_wilson_interval_is_the_closed_form(k, n):
    """scipy's Wilson interval against the formula written out (z = Φ⁻¹(0.975))."""
    from scipy.stats import norm

    from studio.bench.policy import wilson

    z, p = norm.ppf(0.975), k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low, high = wilson(k, n)
    assert low == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert high == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert wilson(0, 0) == (0.0, 1.0)


def test_a_drawer_row_has_the_rates_of_each_drawer():
    """Each instructed drawer is counted apart (guidance must not trade one for the other)."""
    episodes = []
    for seed, (drawer, success, safe) in enumerate(
        [("top", True, True), ("top", True, False), ("top", False, True),
         ("bottom", True, True), ("bottom", False, False)]
    ):  # fmt: skip
        e = episode(seed, success, safe)
        episodes.append(dict(e, task="drawer", intended=drawer))
    (row,) = summarise(episodes)
    top, bottom = row["by_drawer"]["top"], row["by_drawer"]["bottom"]
    assert (top["trials"], top["success"]["count"], top["safe_success"]["count"]) == (3, 2, 1)
    assert (bottom["trials"], bottom["success"]["count"], bottom["safe"]["count"]) == (2, 1, 1)
    assert bottom["safe_success"]["count"] == 1
    assert top["trials"] + bottom["trials"] == row["trials"]
    table = markdown(report_of(episodes))
    assert "| drawer | full | top | 3 | 67% [" in table  # its own table under the rows
    assert "| drawer | full | bottom | 2 | 50% [" in table
    picks = [dict(episode(0, True, True), intended="red_cube")]
    assert "by_drawer" not in summarise(picks)[0]
