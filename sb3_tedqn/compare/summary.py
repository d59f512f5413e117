"""
One summary across tasks, rendered from the grids' committed ``report.json`` files (no training, no bootstrap):
P(TEDQN > X) with its 95% interval per task and baseline, in rliable's style, on the final score and (where the
report has it) on the area under the evaluation curve; each task's IQM of the final score with its interval; and
the first step at the threshold (median over the seeds that reach it, as a share of the budget).
``sb3-tedqn report --summary GRID [GRID ...] --out FOLDER`` writes ``summary.md``,
``summary.json`` and ``summary.png`` there.
"""

import json
from pathlib import Path
from typing import Any

BASELINES = ("dqn", "ddqn", "dsn", "adqn")


def collect_summary(grids: list[Path]) -> dict[str, Any]:
    tasks = []
    for grid in grids:
        report = json.loads((grid / "report.json").read_text())
        intervals, table = report["intervals"], report["table"]
        poi = intervals.get("probability_of_improvement", {})
        poi_area = intervals.get("probability_of_improvement_area", {})
        shown = [label for label in ("tedqn", *BASELINES) if label in table]
        tasks.append({
            "env": report["env"],
            "grid": grid.name,
            "seeds": {label: row["seeds"] for label, row in table.items()},
            "poi": {b: poi[b] for b in BASELINES if b in poi},
            "poi_area": {b: poi_area[b] for b in BASELINES if b in poi_area},
            "iqm": {label: intervals["iqm"][label] for label in ("tedqn", *BASELINES) if label in intervals["iqm"]},
            "first_step": {label: _first_step(table[label]) for label in shown},
        })  # fmt: skip
    envs = [task["env"] for task in tasks]
    for task in tasks:  # a task run in two grids (a confirmation on fresh seeds) is told apart by the grid's name
        suffix = task["grid"].removeprefix(task["env"]).strip("-_ ") or task["grid"]
        alone = envs.count(task["env"]) == 1 or task["grid"] == task["env"]
        task["label"] = task["env"] if alone else f"{task['env']} ({suffix})"
    return {"tasks": tasks}


def _first_step(row: dict[str, Any]) -> dict[str, Any] | None:
    """The median first step at the threshold over the seeds that reach it, with how many do, and the budget."""
    reach, budget = row.get("reach_step_range"), row.get("budget")
    if budget is None:  # a report rendered before the learning-speed measures
        return None
    median = None if reach is None else reach["median"]
    return {"median": median, "reached": row["reached"], "seeds": row["seeds"], "budget": budget}


def verdict(ci: list[float]) -> str:
    low, high = ci
    return "TEDQN better" if low > 0.5 else "TEDQN worse" if high < 0.5 else "tie"


def speed_verdict(ci: list[float]) -> str:
    low, high = ci
    return "TEDQN faster" if low > 0.5 else "TEDQN slower" if high < 0.5 else "tie"


def _ci(estimate: dict[str, Any] | None, digits: int) -> str:
    if estimate is None:
        return "—"
    return f"{estimate['point']:.{digits}f} [{estimate['ci95'][0]:.{digits}f}, {estimate['ci95'][1]:.{digits}f}]"


def _first(step: dict[str, Any] | None) -> str:
    if step is None:
        return "—"
    median = "never" if step["median"] is None else f"{step['median']:,.0f}"
    return f"{median} ({step['reached']}/{step['seeds']})"


def render_summary(summary: dict[str, Any]) -> str:
    lines = ["| task | vs | P(TEDQN > it) [95% CI] | reading | P(TEDQN > it), area [95% CI] | area reading "
             "| IQM final, TEDQN [95% CI] | IQM final, it [95% CI] | first step at the threshold, TEDQN / it "
             "| seeds (TEDQN, it) |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for task in summary["tasks"]:
        iqm, first = task["iqm"], task.get("first_step", {})
        for baseline, poi in task["poi"].items():
            area = task.get("poi_area", {}).get(baseline)
            lines.append(
                f"| {task['label']} | {baseline} | {_ci(poi, 2)} | {verdict(poi['ci95'])} | {_ci(area, 2)} | "
                f"{speed_verdict(area['ci95']) if area else '—'} | {_ci(iqm['tedqn'], 1)} | {_ci(iqm[baseline], 1)} | "
                f"{_first(first.get('tedqn'))} / {_first(first.get(baseline))} | "
                f"{task['seeds']['tedqn']}, {task['seeds'][baseline]} |"
            )
    return "\n".join(lines) + "\n"


def plot_summary(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = summary["tasks"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.9 + 0.55 * sum(len(t["poi"]) for t in tasks)),
                             gridspec_kw={"width_ratios": [3, 2, 1.4]}, layout="constrained")  # fmt: skip
    colors = {"dqn": "tab:blue", "ddqn": "tab:orange", "dsn": "tab:green", "adqn": "tab:purple"}
    labels, y = [], 0
    for task in tasks:
        for baseline, poi in task["poi"].items():
            area = task.get("poi_area", {}).get(baseline)
            for estimate, offset, style in ((poi, -0.15 if area else 0.0, "-"), (area, 0.15, ":")):
                if estimate is None:
                    continue
                low, high = estimate["ci95"]
                axes[0].plot([low, high], [y + offset, y + offset], color=colors[baseline], linewidth=5,
                             alpha=0.6 if style == "-" else 0.35, linestyle=style, solid_capstyle="butt")  # fmt: skip
                axes[0].plot([estimate["point"]], [y + offset], "k|", markersize=10)
            labels.append(f"{task['label']} vs {baseline} ({task['seeds']['tedqn']}/{task['seeds'][baseline]} seeds)")
            y += 1
    axes[0].axvline(0.5, color="grey", linestyle="--")
    axes[0].set(xlim=(0, 1), yticks=range(len(labels)), yticklabels=labels,
                xlabel="P(TEDQN > baseline), 95% CI\n(upper bar: final score; lower, dotted: area)")  # fmt: skip
    axes[0].invert_yaxis()
    for row, task in enumerate(tasks):  # IQM, scaled per task to [0, 1] by the task's own range of points
        names = list(task["iqm"])
        points = [task["iqm"][n]["point"] for n in names]
        low, high = min(min(task["iqm"][n]["ci95"]) for n in names), max(max(task["iqm"][n]["ci95"]) for n in names)
        span = (high - low) or 1.0
        for offset, name in enumerate(names):
            a, b = task["iqm"][name]["ci95"]
            yy = row + (offset - (len(names) - 1) / 2) * 0.15
            color = "black" if name == "tedqn" else colors.get(name, "grey")
            axes[1].plot([(a - low) / span, (b - low) / span], [yy, yy], color=color, linewidth=4, alpha=0.6)
            axes[1].plot([(points[offset] - low) / span], [yy], "|", color=color, markersize=10)
    axes[1].set(yticks=range(len(tasks)), yticklabels=[t["label"] for t in tasks],
                xlabel="IQM final score, 95% CI\n(scaled per task)")  # fmt: skip
    axes[1].invert_yaxis()
    handles = [plt.Line2D([], [], color="black", linewidth=4, label="tedqn")]
    handles += [plt.Line2D([], [], color=c, linewidth=4, label=n) for n, c in colors.items()]
    axes[1].legend(handles=handles, loc="lower right", fontsize=8)
    for row, task in enumerate(tasks):  # the first step at the threshold, as a share of the budget
        names = list(task.get("first_step", {}))
        for offset, name in enumerate(names):
            step = task["first_step"][name]
            if step is None:
                continue
            yy = row + (offset - (len(names) - 1) / 2) * 0.15
            color = "black" if name == "tedqn" else colors.get(name, "grey")
            if step["median"] is None:  # no seed reached the threshold: a cross past the budget
                axes[2].plot([1.08], [yy], "x", color=color, markersize=6)
            else:
                axes[2].plot([step["median"] / step["budget"]], [yy], "o", color=color, markersize=5)
    axes[2].set(xlim=(0, 1.12), yticks=range(len(tasks)), yticklabels=[],
                xlabel="first step at the threshold\n(median, share of the budget;\nx: no seed reached it)")  # fmt: skip
    axes[2].invert_yaxis()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_summary(grids: list[str | Path], out: str | Path) -> dict[str, Any]:
    out = Path(out)
    missing = [str(g) for g in grids if not (Path(g) / "report.json").is_file()]
    if missing:
        raise ValueError(f"--summary: no report.json in {', '.join(missing)} (render each grid's report first)")
    summary = collect_summary([Path(g) for g in grids])
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(render_summary(summary))
    plot_summary(summary, out / "summary.png")
    print(render_summary(summary))
    return summary
