"""
The off-tune page's tables for a complete grid, from its committed reports (``sensitivity.json``, ``sides.json``)
and the page's own predictions (its table "P(A > B) predicted", read from docs/off-tune.md):

    python -m benchmarks.off_tune_tables Acrobot-v1          # after `python -m benchmarks.off_tune --report ...`

It prints, in the page's form: the median final score of each arm on each configuration (bold where it works),
P(A > B) over the task's configurations, and the P's on each side beside their predictions; then, for the prose
below them, the P's on each configuration, the counts of configurations that work beside the predicted ones, and
the runs stopped on a non-finite value.
"""

import argparse
import json
import re
from pathlib import Path
from typing import Any

from benchmarks.off_tune import NAMES, PAIRS, RESULTS, TASKS, Task

PAGE = RESULTS.parent / "off-tune.md"
CONFIGS = {
    "entry": "entry",
    "learning_rate x0.25": "learning rate × 1/4",
    "learning_rate x4": "learning rate × 4",
    "learning_rate x16": "learning rate × 16",
    "target_update_interval x0.1": "target period × 1/10",
    "target_update_interval x4": "target period × 4",
}
ARMS = ("dqn", PAIRS[1][0], PAIRS[0][0])  # DQN, DQN + LN, recommended: the page's column order


def page_task(task: Task) -> str:
    """The task as the page's prediction table names it (``MinAtar Breakout-v1``)."""
    return task.env.replace("/", " ")


def number(value: float) -> str:
    return f"{value:,.1f}".replace("-", "−")


def p_text(p: dict[str, Any]) -> str:
    return f"{p['point']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]"


def above(p: dict[str, Any]) -> bool:
    """The 95% interval lies wholly above 0.5 (one that touches 0.5 is a tie)."""
    return p["ci95"][0] > 0.5


def below(p: dict[str, Any]) -> bool:
    return p["ci95"][1] < 0.5


def verdict(p: dict[str, Any]) -> str:
    return "**better**" if above(p) else "**worse**" if below(p) else "tie"


def predictions(page: str) -> dict[tuple[str, str], list[str]]:
    """(task, side) -> the three predicted "final / area" of the page's table, in the order of its pairs."""
    found = {}
    for row in re.findall(r"^\| (.+?) \| (fast|slow|both) \| (.+?) \| (.+?) \| (.+?) \|$", page, re.M):
        found[(row[0], row[1])] = list(row[2:])
    return found


def median_table(report: dict[str, Any]) -> str:
    rows = {(row["config"], row["arm"]): row for row in report["rows"]}
    lines = ["| configuration | DQN | DQN + LN | recommended |", "|---|---|---|---|"]
    for config, name in CONFIGS.items():
        if (config, "dqn") in rows:
            cells = [(rows[config, arm]["median_final"], rows[config, arm]["works"]) for arm in ARMS]
            lines.append(f"| {name} | " + " | ".join(f"**{number(v)}**" if w else number(v) for v, w in cells) + " |")
    lines.append("| configurations that work | "
                 + " | ".join(f"{report['works'][arm]} of {report['configs']}" for arm in ARMS) + " |")  # fmt: skip
    return "\n".join(lines)


def over_table(report: dict[str, Any]) -> str:
    lines = ["| pair | final | area |", "|---|---|---|"]
    for a, b in PAIRS:
        over = report["over_cells"][f"{a} > {b}"]
        lines.append(f"| {NAMES[a]} > {NAMES[b]} | {p_text(over['finals'])}, {verdict(over['finals'])} | "
                     f"{p_text(over['areas'])} |")  # fmt: skip
    return "\n".join(lines)


def sides_table(task: Task, sides: dict[str, Any], predicted: dict[tuple[str, str], list[str]]) -> str:
    names = list(sides)
    header = ["pair"]
    for i, side in enumerate(names):
        count = len(sides[side]["configs"])
        header += [f"{side} side ({count} configurations)" if i == 0 else f"{side} side ({count})", "predicted"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for i, (a, b) in enumerate(PAIRS):
        cells = [f"{NAMES[a]} > {NAMES[b]}"]
        for side in names:
            p = sides[side][f"{a} > {b}"]
            cells += [f"{p_text(p['finals'])} / {p_text(p['areas'])}", predicted[(page_task(task), side)][i]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def notes(task: Task, report: dict[str, Any], page: str) -> str:
    """What the prose below the tables reads from: each configuration's P's, the works counts and their
    predictions, the runs stopped on a non-finite value."""
    lines = []
    for a, b in PAIRS:
        per = report["per_cell"][f"{a} > {b}"]
        each = [f"{CONFIGS[c]} {p_text(p['finals'])} ({p_text(p['areas'])})" for c, p in per.items()]
        lines.append(f"{NAMES[a]} > {NAMES[b]}, final (area) per configuration: " + "; ".join(each))
    short = task.env.split("/")[-1].removesuffix("-v1") if task.env.startswith("MinAtar/") else task.env
    predicted = re.search(rf"{re.escape(short)} (\d+) / (\d+) / (\d+) of (\d+)", page)
    works = " / ".join(str(report["works"][arm]) for arm in ARMS)
    lines.append(f"configurations that work, DQN / DQN + LN / recommended: {works} of {report['configs']}"
                 + (f" (predicted {' / '.join(predicted.groups()[:3])})" if predicted else ""))  # fmt: skip
    stopped = [f"{CONFIGS[row['config']]}, {NAMES[row['arm']]}: {row['stopped']}" for row in report["rows"] if row["stopped"]]
    lines.append("runs stopped on a non-finite value: " + ("; ".join(stopped) if stopped else "none"))
    return "\n".join(lines)


def tables(task: Task, results: Path = RESULTS, page: str | None = None) -> list[str]:
    """The page's three tables for the task's complete grid (median final scores, P over its configurations, P's
    on each side beside their predictions), then the notes."""
    page = PAGE.read_text() if page is None else page
    report = json.loads((results / task.name / "sensitivity.json").read_text())
    sides = json.loads((results / task.name / "sides.json").read_text())
    return [median_table(report), over_table(report), sides_table(task, sides, predictions(page)),
            notes(task, report, page)]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("task", choices=list(TASKS), help="the task, as the study names it")
    parser.add_argument("--results", type=Path, default=RESULTS, help="the committed grids (docs/results)")
    args = parser.parse_args()
    print("\n\n".join(tables(TASKS[args.task], args.results)))


if __name__ == "__main__":
    main()
