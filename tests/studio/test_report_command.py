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
