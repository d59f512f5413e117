"""
One summary across tasks, rendered from the grids' committed ``report.json`` files (no training, no bootstrap):
P(TEDQN > X) with its 95% interval per task and baseline, in rliable's style, and each task's IQM of the final
score with its interval. ``sb3-tedqn report --summary GRID [GRID ...] --out FOLDER`` writes ``summary.md``,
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
        tasks.append({
            "env": report["env"],
            "grid": grid.name,
            "seeds": {label: row["seeds"] for label, row in table.items()},
            "poi": {b: poi[b] for b in BASELINES if b in poi},
            "iqm": {label: intervals["iqm"][label] for label in ("tedqn", *BASELINES) if label in intervals["iqm"]},
        })  # fmt: skip
    envs = [task["env"] for task in tasks]
    for task in tasks:  # a task run in two grids (a confirmation on fresh seeds) is told apart by the grid's name
        suffix = task["grid"].removeprefix(task["env"]).strip("-_ ") or task["grid"]
        alone = envs.count(task["env"]) == 1 or task["grid"] == task["env"]
        task["label"] = task["env"] if alone else f"{task['env']} ({suffix})"
    return {"tasks": tasks}


def verdict(ci: list[float]) -> str:
    low, high = ci
    return "TEDQN better" if low > 0.5 else "TEDQN worse" if high < 0.5 else "tie"


def render_summary(summary: dict[str, Any]) -> str:
    lines = ["| task | vs | P(TEDQN > it) [95% CI] | reading | IQM final, TEDQN [95% CI] | IQM final, it [95% CI] "
             "| seeds (TEDQN, it) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for task in summary["tasks"]:
        iqm = task["iqm"]
        for baseline, poi in task["poi"].items():
            ours, theirs = iqm["tedqn"], iqm[baseline]
            lines.append(
                f"| {task['label']} | {baseline} | {poi['point']:.2f} [{poi['ci95'][0]:.2f}, {poi['ci95'][1]:.2f}] | "
                f"{verdict(poi['ci95'])} | {ours['point']:.1f} [{ours['ci95'][0]:.1f}, {ours['ci95'][1]:.1f}] | "
                f"{theirs['point']:.1f} [{theirs['ci95'][0]:.1f}, {theirs['ci95'][1]:.1f}] | "
                f"{task['seeds']['tedqn']}, {task['seeds'][baseline]} |"
            )
    return "\n".join(lines) + "\n"


def plot_summary(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = summary["tasks"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.9 + 0.55 * sum(len(t["poi"]) for t in tasks)),
                             gridspec_kw={"width_ratios": [3, 2]})  # fmt: skip
    colors = {"dqn": "tab:blue", "ddqn": "tab:orange", "dsn": "tab:green", "adqn": "tab:purple"}
    labels, y = [], 0
    for task in tasks:
        for baseline, poi in task["poi"].items():
            low, high = poi["ci95"]
            axes[0].plot([low, high], [y, y], color=colors[baseline], linewidth=6, alpha=0.6, solid_capstyle="butt")
            axes[0].plot([poi["point"]], [y], "k|", markersize=14)
            labels.append(f"{task['label']} vs {baseline} ({task['seeds']['tedqn']}/{task['seeds'][baseline]} seeds)")
            y += 1
    axes[0].axvline(0.5, color="grey", linestyle="--")
    axes[0].set(xlim=(0, 1), yticks=range(len(labels)), yticklabels=labels, xlabel="P(TEDQN > baseline), 95% CI")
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
    fig.tight_layout()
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
