"""`omniguide report`: renders docs/experiments.md from the results files in docs/results/.

Every figure in the experiments page is a figure in a results file, so the page is never edited
by hand: a run's results file is checked in under docs/results/ and the page rendered again.
The renderer reads any JSON object there and finds what it knows by its shape, not by its name,
so a results.json that `omniguide eval` writes can be dropped in as it is:
- an evaluation run: an object with a "command" and "rows" of eval's summary rows (task,
  condition, trials, and the three rates with their counts and 95% Wilson intervals);
- a group of rates: an object whose members hold rates (a {"rate", "count", "ci95"} object, or
  a bare fraction under a rate's name with the trials known from an enclosing "trials");
- every other figure: listed under its file with its path, so nothing measured is left out.
An "about" object at a file's top (command, commit, date, machine, note) heads its section.
Per-episode lists ("episodes") and guidance configs ("guidance") are not rendered. A file with
eval rows gets a plot too (studio.commands.report_plots), in plots/ beside the page.

The output depends only on the files (sorted by name, members in file order), so rendering
twice gives the same bytes, and `--check` compares the page, its plots and the README's headline
table with what they render.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from energies.files import write_atomically
from studio.commands import report_plots

PLOTS = "plots"  # the folder beside the page that holds its plots

MARK = "<!-- made by `omniguide report` from docs/results/*.json: edit those, not this page -->"
HEADLINE_BEGIN = "<!-- headline: made by `omniguide report` from docs/results/headline.json -->"
HEADLINE_END = "<!-- /headline -->"
# the rates an eval row carries, as (key, column name); safe success is the paper's headline
ROW_RATES = (("success", "success"), ("safe", "safety"), ("safe_success", "safe success"))
# beside them, where a run has it, the lenient count (contacts with static geometry only)
LENIENT_RATES = (
    ("safe_static", "safety, static only"),
    ("safe_success_static", "safe success, static only"),
)
RATE_NAMES = ("success", "safe", "safe_success", "achieved_any", "committed")
SKIPPED = ("episodes", "guidance")
# The headline: each experiment's base row against the default system's guided row (the bundled
# policy with the experiment's shipped config), from the headline's results file.
HEADLINE_FILE = "headline.json"
HEADLINE_ROWS = (
    ("collision", "full"),
    ("semantic", "full"),
    ("composition", "semantic+collision"),
    ("imitation", "full"),
    ("reactivity", "full"),
    ("families", "full"),
)


def _wilson(count: int, trials: int) -> tuple[float, float]:
    from studio.eval.rates import wilson  # here: the other commands' start stays quick

    return wilson(count, trials)


def _pct(value: float) -> str:
    return f"{value:.0%}"


def _rate_text(value: Any, trials: int | None) -> str:
    """A rate with its 95% Wilson interval where the file gives it or the trials are known."""
    if isinstance(value, dict):
        low, high = value.get("ci95") or _wilson(value["count"], trials or 0)
        return f"{_pct(value['rate'])} [{_pct(low)}, {_pct(high)}]"
    if trials:
        low, high = _wilson(round(value * trials), trials)
        return f"{_pct(value)} [{_pct(low)}, {_pct(high)}]"
    return _pct(value)


def _is_rate(key: str, value: Any) -> bool:
    if isinstance(value, dict):
        return "rate" in value and "count" in value
    return key in RATE_NAMES and isinstance(value, float) and 0.0 <= value <= 1.0


def _is_row(value: Any) -> bool:
    return isinstance(value, dict) and {"task", "condition", "success"} <= value.keys()


def _is_run(node: dict[str, Any]) -> bool:
    rows = node.get("rows")
    return isinstance(rows, list) and bool(rows) and all(_is_row(r) for r in rows)


def _is_rates(node: dict[str, Any]) -> bool:
    return any(_is_rate(k, v) for k, v in node.items())


def _is_plain(value: Any) -> bool:
    """A figure that fits a cell: a scalar, or a short list of scalars."""
    if isinstance(value, list):
        return len(value) <= 8 and all(_is_plain(v) and not isinstance(v, list) for v in value)
    return not isinstance(value, dict)


def _is_record(value: Any) -> bool:
    return isinstance(value, dict) and bool(value) and all(_is_plain(v) for v in value.values())


def _figure(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    if isinstance(value, (int, str)):
        return str(value)
    return json.dumps(value, ensure_ascii=False)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _achieved(value: Any) -> str:
    if not isinstance(value, dict):
        return ""
    return ", ".join(f"{k}: {v}" for k, v in sorted(value.items()))


def run_table(run: dict[str, Any]) -> list[str]:
    """An eval run's rows as a table: the three rates with their intervals, re-plan ms, achieved."""
    lines = [f"`{_cell(run['command'])}`"] if run.get("command") else []
    lenient = any("safe_static" in row for row in run["rows"])
    columns = ROW_RATES + (LENIENT_RATES if lenient else ())
    lines += [
        "",
        "| task | condition | trials | "
        + " | ".join(f"{name} (95% CI)" for _, name in columns)
        + " | ms per re-plan | achieved |",
        "|" + "---|" * (5 + len(columns)),
    ]
    for row in run["rows"]:
        label = row["condition"] + (f" {row['label']}" if row.get("label") else "")
        trials = row.get("trials")
        rates = " | ".join(_rate_text(row[key], trials) if key in row else "" for key, _ in columns)
        ms = _figure(round(row["replan_ms"])) if "replan_ms" in row else ""
        lines.append(
            f"| {row['task']} | {_cell(label)} | {trials} | {rates} | {ms} | "
            f"{_cell(_achieved(row.get('achieved')))} |"
        )
    return lines + drawer_table(run["rows"])


def drawer_table(rows: list[dict[str, Any]]) -> list[str]:
    """The drawer rows' rates per instructed drawer (eval's by_drawer), if any row has them."""
    drawn = [r for r in rows if isinstance(r.get("by_drawer"), dict)]
    if not drawn:
        return []
    lines = [
        "",
        "| task | condition | drawer | trials | "
        + " | ".join(f"{name} (95% CI)" for _, name in ROW_RATES)
        + " |",
        "|" + "---|" * (4 + len(ROW_RATES)),
    ]
    for row in drawn:
        label = row["condition"] + (f" {row['label']}" if row.get("label") else "")
        for drawer, part in row["by_drawer"].items():
            rates = " | ".join(_rate_text(part[k], part["trials"]) for k, _ in ROW_RATES)
            lines.append(
                f"| {row['task']} | {_cell(label)} | {drawer} | {part['trials']} | {rates} |"
            )
    return lines


def rates_table(members: list[tuple[str, dict[str, Any], int | None]]) -> list[str]:
    """Objects that hold rates, one row each: their rates, then their other plain figures."""
    rate_keys: list[str] = []
    other_keys: list[str] = []
    for _, node, _ in members:
        for key, value in node.items():
            if _is_rate(key, value):
                rate_keys += [key] if key not in rate_keys else []
            elif not isinstance(value, (dict, list)) or key == "achieved":
                other_keys += [key] if key not in other_keys and key not in rate_keys else []
    other_keys = [k for k in other_keys if k not in rate_keys]
    head = ["", *rate_keys, *other_keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, node, trials in members:
        cells = [_cell(name)]
        for key in rate_keys:
            value = node.get(key)
            rate = key in node and _is_rate(key, value)
            cells.append(_rate_text(value, trials) if rate else "–" if key in node else "")
        for key in other_keys:
            value = node.get(key)
            text = _achieved(value) if key == "achieved" else "" if key not in node else value
            cells.append(_cell(text if isinstance(text, str) else _figure(text)))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


class _Page:
    """Walks one results file and collects its tables and its other figures, in file order."""

    def __init__(self) -> None:
        self.blocks: list[list[str]] = []
        self.figures: list[str] = []
        self.runs: list[tuple[tuple[str, ...], list[dict[str, Any]]]] = []  # eval runs' rows
        self._group: tuple[str, list[tuple[str, dict[str, Any], int | None]]] | None = None

    def _flush(self) -> None:
        if self._group is not None:
            where, members = self._group
            self.blocks.append([f"**{where or 'rates'}**", "", *rates_table(members)])
            self._group = None

    def _records(self, path: tuple[str, ...], records: list[tuple[str, dict[str, Any]]]) -> None:
        """Objects of plain figures side by side: one row each, one column per member."""
        self._flush()
        keys: list[str] = []
        for _, record in records:
            keys += [k for k in record if k not in keys]
        lines = [f"**{' › '.join(path)}**", "", "| | " + " | ".join(keys) + " |"]
        lines.append("|" + "---|" * (len(keys) + 1))
        for name, record in records:
            cells = [_cell(_figure(record[k])) if k in record else "" for k in keys]
            lines.append(f"| {_cell(name)} | " + " | ".join(cells) + " |")
        self.blocks.append(lines)

    def walk(self, node: Any, path: tuple[str, ...], trials: int | None) -> None:
        if isinstance(node, dict):
            if isinstance(node.get("trials"), int):
                trials = node["trials"]
            if _is_run(node):
                self._flush()
                self.runs.append((path, node["rows"]))
                where = " › ".join(path) or "run"
                title = node.get("title")
                block = [f"**{where}**" + (f": {title}" if title and title != where else "")]
                rest = {k: v for k, v in node.items() if k not in ("rows", "command", "title")}
                plain = {k: v for k, v in rest.items() if _is_plain(v) and k not in SKIPPED}
                block += run_table(node)
                if plain:
                    block += ["", "; ".join(f"{k}: {_figure(v)}" for k, v in plain.items())]
                self.blocks.append(block)
                for key, value in rest.items():
                    if key not in plain and key not in SKIPPED:
                        self.walk(value, (*path, key), trials)
                return
            if _is_rates(node) and path:
                where = " › ".join(path[:-1])
                if self._group is None or self._group[0] != where:
                    self._flush()
                    self._group = (where, [])
                self._group[1].append((path[-1], node, trials))
                return
            if len(node) >= 2 and all(_is_record(v) for v in node.values()):
                self._records(path, list(node.items()))
                return
            for key, value in node.items():
                if key not in SKIPPED:
                    self.walk(value, (*path, key), trials)
            return
        if isinstance(node, list) and len(node) >= 2 and all(_is_record(v) for v in node):
            self._records(path, [(str(k), v) for k, v in enumerate(node)])
            return
        if isinstance(node, list) and any(isinstance(v, (dict, list)) for v in node):
            for k, value in enumerate(node):
                self.walk(value, (*path, str(k)), trials)
            return
        self._flush()
        self.figures.append(f"- `{' › '.join(path)}`: {_cell(_figure(node))}")


def _about(data: dict[str, Any]) -> list[str]:
    about = data.get("about")
    if not isinstance(about, dict):
        return [f"Command: `{data['command']}`"] if isinstance(data.get("command"), str) else []
    names = (("command", "Command"), ("commit", "Commit"), ("date", "Date"), ("machine", "Machine"))
    lines = [f"- {label}: `{about[k]}`" for k, label in names[:1] if k in about]
    lines += [f"- {label}: {about[k]}" for k, label in names[1:] if k in about]
    return lines + ([f"- {about['note']}"] if "note" in about else [])


def _walked(path: Path) -> tuple[dict[str, Any], _Page]:
    """A results file and its walk."""
    data = json.loads(path.read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a results file holds a JSON object, got {type(data).__name__}")
    page = _Page()
    page.walk({k: v for k, v in data.items() if k != "about"}, (), None)
    page._flush()
    return data, page


def render_file(path: Path) -> tuple[str, str | None]:
    """A results file's section of the page and its plot (None without eval rows), from one walk."""
    data, page = _walked(path)
    entries = report_plots.rows(page.runs)
    out = [f"## {path.stem}", "", f"From `docs/results/{path.name}`.", "", *_about(data), ""]
    if entries:
        out += [f"![{path.stem}: safe success of every row]({PLOTS}/{path.stem}.svg)", ""]
    for block in page.blocks:
        out += [*block, ""]
    if page.figures:
        out += ["Other figures:", "", *page.figures, ""]
    plot = report_plots.svg(f"{path.stem}: safe success", entries) if entries else None
    return "\n".join(out), plot


def results_files(results: Path) -> list[Path]:
    files = sorted(results.glob("*.json"))
    if not files:
        raise FileNotFoundError(f"{results}: no results files (*.json)")
    return files


def rendered(results: Path) -> tuple[str, dict[str, str]]:
    """The experiments page (one section per results file, in the files' name order) and its
    plots by file name (one per results file with eval rows), each file read once."""
    files = results_files(results)
    sections, made = [], {}
    for path in files:
        section, plot = render_file(path)
        sections.append(section)
        if plot is not None:
            made[f"{path.stem}.svg"] = plot
    head = [
        MARK,
        "# Experiments",
        "",
        "Every table and plot here is rendered by `omniguide report` from the results files in",
        "docs/results/; rates carry 95% Wilson intervals where the file gives the counts or the",
        "trials. Safe success is success and no contact in the same episode. What the figures",
        "mean and which choices they decided: docs/calibration.md.",
        "",
        "Files: " + ", ".join(f"[{p.stem}](#{p.stem})" for p in files) + ".",
        "",
    ]
    return "\n".join(head) + "\n" + "\n".join(sections), made


def render(results: Path) -> str:
    """The experiments page (see rendered)."""
    return rendered(results)[0]


def plots(results: Path) -> dict[str, str]:
    """The page's plots by file name (see rendered)."""
    return rendered(results)[1]


def _stale_plots(folder: Path, made: dict[str, str]) -> list[Path]:
    """Plots in `folder` that differ from what renders, are missing, or are ours and no longer
    made."""
    differ = [folder / n for n, text in made.items() if not _same(folder / n, text)]
    return differ + _orphans(folder, made)


def _orphans(folder: Path, made: dict[str, str]) -> list[Path]:
    """Plots in `folder` this command made that no results file makes any more."""
    if not folder.is_dir():
        return []
    return [p for p in sorted(folder.glob("*.svg")) if p.name not in made and _ours(p)]


def _same(path: Path, text: str) -> bool:
    return path.is_file() and path.read_text(errors="replace") == text


def _ours(path: Path) -> bool:
    """Whether `path` is a plot this command made (its mark on the second line)."""
    head = path.read_text(errors="replace").splitlines()[:2] if path.is_file() else []
    return report_plots.MARK in head


def _write_plots(folder: Path, made: dict[str, str], overwrite: bool) -> None:
    """Writes the plots atomically, replacing only plots this command made unless told to, and
    removes the ones it made that no results file makes any more."""
    foreign = [folder / n for n in made if (folder / n).exists() and not _ours(folder / n)]
    if foreign and not overwrite:
        raise FileExistsError(f"{foreign[0]}: exists and was not made by `omniguide report`; "
                              "pass --overwrite")  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in made.items():
        if not _same(folder / name, text):
            write_atomically(folder / name, text, overwrite=True)
    for path in _orphans(folder, made):
        path.unlink()


def headline(results: Path) -> str:
    """The README's table: each experiment's base row against the default system's guided row."""
    data = json.loads((results / HEADLINE_FILE).read_text())
    lines = [
        "| experiment | task | condition | "
        + " | ".join(f"{name} (95% CI)" for _, name in ROW_RATES)
        + " |",
        "|---|---|---|---|---|---|",
    ]
    for experiment, guided in HEADLINE_ROWS:
        for row in data[experiment]["rows"]:
            if row["condition"] in ("base", guided):
                rates = " | ".join(_rate_text(row[k], row["trials"]) for k, _ in ROW_RATES)
                lines.append(f"| {experiment} | {row['task']} | {row['condition']} | {rates} |")
    about = data["about"]
    sizes = f" ({about['trials']})" if "trials" in about else ""
    made = f"Made by `{about['command']}` for each row pair above{sizes}."
    return "\n".join(lines) + f"\n\n{made}\n"


def with_headline(readme: str, table: str) -> str:
    """The README with the text between its headline markers replaced by `table`."""
    start, end = readme.find(HEADLINE_BEGIN), readme.find(HEADLINE_END)
    if start < 0 or end < start:
        raise ValueError(f"README.md: no {HEADLINE_BEGIN} ... {HEADLINE_END} block")
    return readme[: start + len(HEADLINE_BEGIN)] + "\n" + table + readme[end:]


def _write_page(out: Path, text: str, overwrite: bool) -> None:
    """Writes the page atomically; replaces only a page this command made, unless told to."""
    made_here = out.is_file() and out.read_text().startswith(MARK)
    if out.exists() and not (made_here or overwrite):
        raise FileExistsError(
            f"{out}: exists and was not made by `omniguide report`; pass --overwrite"
        )
    write_atomically(out, text, overwrite=True)


def main(results: Path | None, out: Path | None, overwrite: bool, check: bool) -> int:
    from studio.paths import checkout_root

    root = checkout_root()
    if results is None:
        if root is None:
            raise ValueError("report: not run from a checkout; pass --results DIR")
        results = root / "docs" / "results"
    readme = root / "README.md" if root is not None and out is None else None
    page = out or (root / "docs" / "experiments.md" if root is not None else None)
    if page is None:
        raise ValueError("report: not run from a checkout; pass --out FILE")
    text, made = rendered(results)
    if check:
        stale = [] if page.is_file() and page.read_text() == text else [page]
        stale += _stale_plots(page.parent / PLOTS, made)
        if readme is not None and readme.read_text() != with_headline(
            readme.read_text(), headline(results)
        ):
            stale.append(readme)
        for path in stale:
            print(f"{path}: not what `omniguide report` renders; run it again", file=sys.stderr)
        return 1 if stale else 0
    _write_page(page, text, overwrite)
    _write_plots(page.parent / PLOTS, made, overwrite)
    print(f"wrote {page} and {len(made)} plots in {page.parent / PLOTS}")
    if readme is not None:
        current = readme.read_text()
        updated = with_headline(current, headline(results))
        if updated != current:
            write_atomically(readme, updated, overwrite=True)
            print(f"wrote {readme}'s headline table")
    return 0
