"""`omniguide report` renders the experiments page from the results files, byte for byte."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from studio.bench.policy import wilson
from studio.commands import report as report_command

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"


def eval_results(trials: int = 20) -> dict:
    """A results.json as `omniguide eval` writes it: rows with Wilson intervals, and episodes."""

    def rate(count: int) -> dict:
        return {"rate": count / trials, "count": count, "ci95": list(wilson(count, trials))}

    row = {
        "task": "clutter_pick", "condition": "full", "label": "", "trials": trials,
        "success": rate(17), "safe": rate(19), "safe_success": rate(16), "replan_ms": 81.4,
        "latency_ms": {"policy": 9.0}, "control_hz": 30.0, "replans": 11.0,
        "achieved": {"red_cube": 17, "None": 3}, "errors": 0,
    }  # fmt: skip
    return {
        "title": "clutter_pick: full", "command": "omniguide eval --task clutter_pick",
        "trials": trials, "seed": 0, "seconds": 12.5, "guidance": {"version": 2},
        "rows": [row], "episodes": [{"seed": 0, "success": True}],
    }  # fmt: skip


def test_the_checked_in_page_and_readme_table_are_what_report_renders() -> None:
    assert report_command.main(None, None, False, check=True) == 0
    page = (ROOT / "docs" / "experiments.md").read_text()
    assert page == report_command.render(RESULTS)
    readme = (ROOT / "README.md").read_text()
    assert report_command.headline(RESULTS) in readme


def test_a_stale_page_is_found_by_check(tmp_path: Path) -> None:
    page = tmp_path / "experiments.md"
    page.write_text(report_command.render(RESULTS).replace("safe success", "safe-success", 1))
    assert report_command.main(RESULTS, page, False, check=True) == 1


def test_an_eval_results_file_dropped_in_is_rendered_with_its_intervals(tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    (results / "new_run.json").write_text(json.dumps(eval_results()))
    page = report_command.render(results)
    assert "## new_run" in page and "`omniguide eval --task clutter_pick`" in page
    low, high = wilson(16, 20)
    assert f"| 80% [{low:.0%}, {high:.0%}] |" in page  # safe success, the file's own interval
    assert "| clutter_pick | full | 20 | 85% [" in page
    assert "episodes" not in page and "version" not in page  # per-episode lists, configs: left out
    assert report_command.render(results) == page  # deterministic


def test_a_bare_fraction_gets_its_interval_from_the_enclosing_trials(tmp_path: Path) -> None:
    (tmp_path / "rates.json").write_text(
        json.dumps({"bench": {"trials": 50, "scenes": {"single_pick": {"success": 0.92}}}})
    )
    low, high = wilson(46, 50)
    assert f"92% [{low:.0%}, {high:.0%}]" in report_command.render(tmp_path)


def test_out_replaces_its_own_page_but_not_a_users_file(tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(RESULTS, results)
    out = tmp_path / "page.md"
    out.write_text("my notes\n")
    with pytest.raises(FileExistsError, match="not made by"):
        report_command.main(results, out, False, check=False)
    assert out.read_text() == "my notes\n"
    assert report_command.main(results, out, True, check=False) == 0
    (results / "extra.json").write_text(json.dumps(eval_results()))
    assert report_command.main(results, out, False, check=False) == 0  # its own page: replaced
    assert out.read_text() == report_command.render(results) and "## extra" in out.read_text()


def two_rows_results() -> dict:
    """An eval results file with a base and a full row of different rates."""
    run = eval_results()
    base = dict(run["rows"][0], condition="base")
    base["safe_success"] = {"rate": 0.25, "count": 5, "ci95": list(wilson(5, 20))}
    run["rows"] = [base, run["rows"][0]]
    return run


def test_a_plot_draws_each_rows_safe_success_and_its_interval(tmp_path: Path) -> None:
    import xml.etree.ElementTree as ET

    from studio.commands import report_plots as plot

    (tmp_path / "new_run.json").write_text(json.dumps(two_rows_results()))
    made = report_command.plots(tmp_path)
    assert list(made) == ["new_run.svg"]
    assert "](plots/new_run.svg)" in report_command.render(tmp_path)
    root = ET.fromstring(made["new_run.svg"])
    ns = "{http://www.w3.org/2000/svg}"
    bars = [r for r in root.iter(f"{ns}rect") if r.get("height") == str(plot.ROW - 6)]
    whiskers = [w for w in root.iter(f"{ns}line") if w.get("stroke-width") == "1.5"]
    expected = [(0.25, wilson(5, 20)), (0.8, wilson(16, 20))]  # base, then full: file order
    assert len(bars) == len(whiskers) == 2
    for bar, whisker, (rate, (low, high)) in zip(bars, whiskers, expected, strict=True):
        assert float(bar.get("width")) == pytest.approx(plot.WIDTH * rate, abs=0.05)
        assert float(whisker.get("x1")) == pytest.approx(plot.LABEL + plot.WIDTH * low, abs=0.05)
        assert float(whisker.get("x2")) == pytest.approx(plot.LABEL + plot.WIDTH * high, abs=0.05)
    names = [t.text for t in root.iter(f"{ns}text")]
    assert "clutter_pick base" in names and "clutter_pick full" in names
    assert report_command.plots(tmp_path) == made  # the same bytes again


def test_check_finds_a_stale_plot_and_report_keeps_a_users_file(tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    (results / "new_run.json").write_text(json.dumps(two_rows_results()))
    page = tmp_path / "experiments.md"
    assert report_command.main(results, page, False, check=False) == 0
    plot = tmp_path / "plots" / "new_run.svg"
    assert report_command.main(results, page, False, check=True) == 0
    plot.write_text(plot.read_text().replace("80%", "81%"))
    assert report_command.main(results, page, False, check=True) == 1
    plot.unlink()
    assert report_command.main(results, page, False, check=True) == 1
    plot.write_text("<svg>my drawing</svg>\n")  # a user's file where a plot would go
    with pytest.raises(FileExistsError, match="not made by"):
        report_command.main(results, page, False, check=False)
    assert plot.read_text() == "<svg>my drawing</svg>\n"
    assert report_command.main(results, page, True, check=False) == 0
    (results / "new_run.json").unlink()
    (results / "other.json").write_text(json.dumps({"bench": {"ms": 1.0}}))
    assert report_command.main(results, page, False, check=False) == 0
    assert not plot.exists()  # a plot of ours that no file makes any more is removed


def test_a_drawer_run_shows_each_drawer(tmp_path: Path) -> None:
    run = eval_results()
    row = dict(run["rows"][0], task="drawer")
    part = {"rate": 0.5, "count": 5, "ci95": list(wilson(5, 10))}
    row["by_drawer"] = {"top": {"trials": 10, "success": part, "safe": part, "safe_success": part}}
    run["rows"] = [row]
    (tmp_path / "drawer_run.json").write_text(json.dumps(run))
    low, high = wilson(5, 10)
    cell = f"50% [{low:.0%}, {high:.0%}]"
    assert f"| drawer | full | top | 10 | {cell} | {cell} | {cell} |" in report_command.render(
        tmp_path
    )
