"""The experiments page's plots: per results file, the safe success of every eval row with its
95% Wilson interval, one bar each, in the order the page's tables list them.

Written as SVG text from the figures alone, with no plotting library: the same files give the
same bytes on any machine, so `omniguide report --check` can compare the plots as it compares
the page.
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import escape

MARK = "<!-- made by `omniguide report` from docs/results/*.json: edit those, not this plot -->"
ROW = 16  # px per bar
LABEL = 420  # px of row names left of the bars
WIDTH = 300  # px of the axis, 0 to 100%
TOP, BOTTOM, RIGHT = 34, 30, 60  # px: title and axis margins, the rate's text
FONT = 'font-family="monospace" font-size="11"'


def rows(
    runs: list[tuple[tuple[str, ...], list[dict[str, Any]]]],
) -> list[tuple[str, dict[str, Any]]]:
    """The rows with safe success and its interval of the eval runs a results file's walk found
    (where, rows), named by where they are and their task and condition, in file order."""
    found = []
    for path, listed in runs:
        where = " › ".join(path)
        for row in listed:
            rate = row.get("safe_success")
            if not (isinstance(rate, dict) and {"rate", "ci95"} <= rate.keys()):
                continue
            label = f" {row['label']}" if row.get("label") else ""
            name = f"{row['task']} {row['condition']}{label}"
            found.append((f"{where}: {name}" if where else name, row))
    return found


def _x(fraction: float) -> str:
    return f"{LABEL + WIDTH * min(max(fraction, 0.0), 1.0):.1f}"


def svg(title: str, entries: list[tuple[str, dict[str, Any]]]) -> str:
    """The plot of `entries` (name, eval row): a bar at the row's safe success, a whisker over
    its 95% interval."""
    height = TOP + ROW * len(entries) + BOTTOM
    total = LABEL + WIDTH + RIGHT
    lines = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{total}" height="{height}" '
        f'viewBox="0 0 {total} {height}">',
        MARK,
        f'<rect width="{total}" height="{height}" fill="white"/>',
        f'<text x="4" y="14" {FONT} font-weight="bold">{escape(title)}</text>',
    ]
    bottom = TOP + ROW * len(entries)
    for tick in (0.0, 0.25, 0.5, 0.75, 1.0):
        x = _x(tick)
        lines.append(f'<line x1="{x}" y1="{TOP - 4}" x2="{x}" y2="{bottom}" stroke="#ddd"/>')
        lines.append(
            f'<text x="{x}" y="{bottom + 14}" {FONT} text-anchor="middle">{tick:.0%}</text>'
        )
    lines.append(
        f'<text x="{_x(0.5)}" y="{bottom + 27}" {FONT} text-anchor="middle">'
        "safe success, 95% Wilson interval</text>"
    )
    for k, (name, row) in enumerate(entries):
        rate = row["safe_success"]
        low, high = rate["ci95"]
        y = TOP + ROW * k
        middle = f"{y + ROW / 2:.1f}"
        base = row["condition"] == "base"
        colour = "#9aa0a6" if base else "#1a73e8"
        lines += [
            f'<text x="{LABEL - 6}" y="{y + 12}" {FONT} text-anchor="end">{escape(name)}</text>',
            f'<rect x="{LABEL}" y="{y + 3}" width="{WIDTH * rate["rate"]:.1f}" '
            f'height="{ROW - 6}" fill="{colour}"/>',
            f'<line x1="{_x(low)}" y1="{middle}" x2="{_x(high)}" y2="{middle}" '
            'stroke="black" stroke-width="1.5"/>',
            f'<text x="{LABEL + WIDTH + 6}" y="{y + 12}" {FONT}>{rate["rate"]:.0%}</text>',
        ]
    lines.append("</svg>")
    return "\n".join(lines) + "\n"
