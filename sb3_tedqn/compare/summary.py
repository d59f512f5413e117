"""
One summary across tasks, rendered from the grids' committed ``report.json`` files (no training, no bootstrap):
P(TEDQN > X) with its 95% interval per task and baseline, in rliable's style, on the final score and (where the
report has it) on the area under the evaluation curve; each task's IQM of the final score with its interval; and
the first step at the threshold (median over the seeds that reach it, as a share of the budget).
``sb3-tedqn report --summary GRID [GRID ...] --out FOLDER`` writes ``summary.md``,
``summary.json`` and ``summary.png`` there.

Another label can stand in TEDQN's place (``--candidate``, against ``--baselines``): its P(A > B) then come from
each grid's ``pairs.json`` (``sb3-tedqn report GRID --pair A B``), and ``--name LABEL NAME`` names a label in
the table and the figure, for example the recommended setting::

    sb3-tedqn report OUT --summary GRID ... --candidate tedqn@layer_norm=true,target_decay=0.2 \
        --baselines dqn dqn@layer_norm=true --name tedqn@layer_norm=true,target_decay=0.2 recommended
"""

import json
from pathlib import Path
from typing import Any

from sb3_tedqn.compare.grid import split_top_level

BASELINES = ("dqn", "ddqn", "dsn", "adqn")
#: the label whose P(it > baseline) every report.json holds (the report's central algorithm)
CENTRAL = "tedqn"


def shared_overrides(labels: list[str]) -> tuple[dict[str, str], str]:
    """
    ({label: the label without the overrides every label of the grid has}, those overrides): a grid run with one
    change for all its arms (``dqn@target_update_interval=10``, ``tedqn@target_update_interval=10,layer_norm=true``)
    compares the same arms as one without it (``dqn``, ``tedqn@layer_norm=true``).
    """
    parts = {label: label.partition("@") for label in labels}
    items = {label: split_top_level(spec) for label, (_, _, spec) in parts.items()}
    common = [item for item in items[labels[0]] if all(item in rest for rest in items.values())] if labels else []
    reduced = {}
    for label, (algo, _, _) in parts.items():
        rest = [item for item in items[label] if item not in common]
        reduced[label] = f"{algo}@{','.join(rest)}" if rest else algo
    return reduced, ",".join(common)


def _pairs_of(
    grid: Path, candidate: str, baselines: tuple[str, ...], reduced: dict[str, str]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """P(candidate > b) on the final score and on the area, for each baseline b, from ``grid/pairs.json``."""
    path = grid / "pairs.json"
    if not path.is_file():
        raise ValueError(f"--summary: no pairs.json in {grid} (render it with: sb3-tedqn report {grid} --pair {candidate} B)")
    rows = {reduced.get(row["b"], row["b"]): row for row in json.loads(path.read_text())["pairs"]
            if reduced.get(row["a"], row["a"]) == candidate}  # fmt: skip
    if not rows.keys() & set(baselines):
        raise ValueError(f"--summary: {path} holds no pair of {candidate!r} against any of {', '.join(baselines)}")
    final = {b: {"point": rows[b]["point"], "ci95": rows[b]["ci95"]} for b in baselines if b in rows}
    area = {b: {"point": rows[b]["area_point"], "ci95": rows[b]["area_ci95"]} for b in baselines if b in rows}
    return final, area


def collect_summary(
    grids: list[Path], candidate: str = CENTRAL, baselines: tuple[str, ...] = BASELINES, names: dict[str, str] | None = None
) -> dict[str, Any]:
    tasks = []
    for grid in grids:
        report = json.loads((grid / "report.json").read_text())
        reduced, shared = shared_overrides(list(report["table"]))
        table = {reduced[label]: row for label, row in report["table"].items()}
        intervals = {key: {reduced.get(k, k): v for k, v in value.items()} for key, value in report["intervals"].items()}
        if candidate == CENTRAL:
            poi = intervals.get("probability_of_improvement", {})
            poi_area = intervals.get("probability_of_improvement_area", {})
        else:
            poi, poi_area = _pairs_of(grid, candidate, baselines, reduced)
        shown = [label for label in (candidate, *baselines) if label in table]
        tasks.append({
            "env": report["env"],
            "grid": grid.name,
            "shared": shared,
            "seeds": {label: row["seeds"] for label, row in table.items()},
            "poi": {b: poi[b] for b in baselines if b in poi},
            "poi_area": {b: poi_area[b] for b in baselines if b in poi_area},
            "iqm": {label: intervals["iqm"][label] for label in shown if label in intervals["iqm"]},
            "first_step": {label: _first_step(table[label]) for label in shown},
        })  # fmt: skip
    keys = [(task["env"], task["shared"]) for task in tasks]
    for task in tasks:  # a task run in two grids (a confirmation on fresh seeds) is told apart by the grid's name
        name = f"{task['env']} ({task['shared']})" if task["shared"] else task["env"]
        suffix = task["grid"].removeprefix(task["env"]).strip("-_ ") or task["grid"]
        alone = keys.count((task["env"], task["shared"])) == 1 or task["grid"] == task["env"]
        task["label"] = name if alone else f"{name} ({suffix})"
    names = {CENTRAL: "TEDQN", **(names or {})}
    return {"candidate": candidate, "names": {label: names.get(label, label) for label in (candidate, *baselines)},
            "tasks": tasks}  # fmt: skip


def _first_step(row: dict[str, Any]) -> dict[str, Any] | None:
    """The median first step at the threshold over the seeds that reach it, with how many do, and the budget."""
    reach, budget = row.get("reach_step_range"), row.get("budget")
    if budget is None:  # a report rendered before the learning-speed measures
        return None
    median = None if reach is None else reach["median"]
    step = {"median": median, "reached": row["reached"], "seeds": row["seeds"], "budget": budget}
    return {**step, "no_threshold": True} if row.get("threshold", 0) is None else step


def verdict(ci: list[float], name: str = "TEDQN") -> str:
    low, high = ci
    return f"{name} better" if low > 0.5 else f"{name} worse" if high < 0.5 else "tie"


def speed_verdict(ci: list[float], name: str = "TEDQN") -> str:
    low, high = ci
    return f"{name} faster" if low > 0.5 else f"{name} slower" if high < 0.5 else "tie"


def _names(summary: dict[str, Any]) -> tuple[str, dict[str, str]]:
    """The candidate's label and the names shown for labels."""
    return summary["candidate"], summary["names"]


def _ci(estimate: dict[str, Any] | None, digits: int) -> str:
    if estimate is None:
        return "—"
    return f"{estimate['point']:.{digits}f} [{estimate['ci95'][0]:.{digits}f}, {estimate['ci95'][1]:.{digits}f}]"


def _first(step: dict[str, Any] | None) -> str:
    if step is None:
        return "—"
    if step.get("no_threshold"):
        return "no threshold"
    median = "never" if step["median"] is None else f"{step['median']:,.0f}"
    return f"{median} ({step['reached']}/{step['seeds']})"


def render_summary(summary: dict[str, Any]) -> str:
    c, names = _names(summary)
    n = names.get(c, c)
    lines = [f"| task | vs | P({n} > it) [95% CI] | reading | P({n} > it), area [95% CI] | area reading "
             f"| IQM final, {n} [95% CI] | IQM final, it [95% CI] | first step at the threshold, {n} / it "
             f"| seeds ({n}, it) |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for task in summary["tasks"]:
        iqm, first = task["iqm"], task.get("first_step", {})
        for baseline, poi in task["poi"].items():
            area = task.get("poi_area", {}).get(baseline)
            lines.append(
                f"| {task['label']} | {names.get(baseline, baseline)} | {_ci(poi, 2)} | {verdict(poi['ci95'], n)} | "
                f"{_ci(area, 2)} | {speed_verdict(area['ci95'], n) if area else '—'} | {_ci(iqm[c], 1)} | "
                f"{_ci(iqm[baseline], 1)} | {_first(first.get(c))} / {_first(first.get(baseline))} | "
                f"{task['seeds'][c]}, {task['seeds'][baseline]} |"
            )
    return "\n".join(lines) + "\n"


def _blocks(tasks: list[dict[str, Any]]) -> list[tuple[int, int]]:
    """Each task's rows on the figure's shared y axis: (first row, number of rows), a row per pair of the task."""
    blocks, start = [], 0
    for task in tasks:
        rows = max(1, len(task["poi"]))
        blocks.append((start, rows))
        start += rows
    return blocks


def _spread(start: int, rows: int, count: int) -> list[float]:
    """``count`` marks spread over a task's block of ``rows`` rows (the middle 80% of it), top to bottom."""
    center, band = start + (rows - 1) / 2, 0.8 * rows if rows > 1 else 0.6
    step = band / max(count, 1)
    return [center - band / 2 + step * (k + 0.5) for k in range(count)]


def _draw_pairs(ax: Any, tasks: list[dict[str, Any]], blocks: list[tuple[int, int]], colors: dict[str, str], c: str,
                shown_as: dict[str, str]) -> list[str]:  # fmt: skip
    """P(candidate > baseline) per pair, a row each (the final score's bar above the area's); the rows' labels."""
    labels = []
    for task, (start, _) in zip(tasks, blocks, strict=True):
        for y, (baseline, poi) in enumerate(task["poi"].items(), start=start):
            area = task.get("poi_area", {}).get(baseline)
            for estimate, offset, style in ((poi, -0.15 if area else 0.0, "-"), (area, 0.15, ":")):
                if estimate is None:
                    continue
                low, high = estimate["ci95"]
                alpha = 0.6 if style == "-" else 0.35
                ax.plot([low, high], [y + offset, y + offset], color=colors[baseline], linewidth=5,
                        alpha=alpha, linestyle=style, solid_capstyle="butt")  # fmt: skip
                if high == low:  # an interval of one point (every pair of seeds one way) would draw nothing: a dot
                    ax.plot([low], [y + offset], "o", color=colors[baseline], markersize=7, alpha=alpha)
                ax.plot([estimate["point"]], [y + offset], "k|", markersize=10)
            seeds = f"{task['seeds'][c]}/{task['seeds'][baseline]} seeds"
            labels.append(f"{task['label']} vs {shown_as.get(baseline, baseline)} ({seeds})")
    return labels


def _draw_iqm(ax: Any, tasks: list[dict[str, Any]], blocks: list[tuple[int, int]], colors: dict[str, str], c: str) -> None:
    """Each arm's IQM final score with its interval, spread over its task's block."""
    for task, (start, rows) in zip(tasks, blocks, strict=True):  # IQM, scaled per task to [0, 1] by its own range
        names = list(task["iqm"])
        points = [task["iqm"][n]["point"] for n in names]
        low, high = min(min(task["iqm"][n]["ci95"]) for n in names), max(max(task["iqm"][n]["ci95"]) for n in names)
        span = (high - low) or 1.0
        for yy, name, point in zip(_spread(start, rows, len(names)), names, points, strict=True):
            a, b = task["iqm"][name]["ci95"]
            color = "black" if name == c else colors.get(name, "grey")
            ax.plot([(a - low) / span, (b - low) / span], [yy, yy], color=color, linewidth=4, alpha=0.6)
            ax.plot([(point - low) / span], [yy], "|", color=color, markersize=10)


def _draw_first_steps(ax: Any, tasks: list[dict[str, Any]], blocks: list[tuple[int, int]], colors: dict[str, str],
                      c: str) -> None:  # fmt: skip
    """Each arm's median first step at the threshold, as a share of the budget (a cross: no seed reached it)."""
    for task, (start, rows) in zip(tasks, blocks, strict=True):  # the first step at the threshold, a share of the budget
        names = list(task.get("first_step", {}))
        for yy, name in zip(_spread(start, rows, len(names)), names, strict=True):
            step = task["first_step"][name]
            if step is None or step.get("no_threshold"):  # nothing to reach: no mark (not a failure to learn)
                continue
            color = "black" if name == c else colors.get(name, "grey")
            if step["median"] is None:  # no seed reached the threshold: a cross past the budget
                ax.plot([1.08], [yy], "x", color=color, markersize=6)
            else:
                ax.plot([step["median"] / step["budget"]], [yy], "o", color=color, markersize=5)


def plot_summary(summary: dict[str, Any], path: Path) -> None:
    """Three panels on one y axis, a block of rows a task (a row per pair), so that a task's rows line up across
    them at any number of tasks: P(candidate > baseline) per pair; each arm's IQM final score, scaled per task;
    each arm's first step at the threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = summary["tasks"]
    c, shown_as = _names(summary)
    blocks = _blocks(tasks)
    n_rows = sum(rows for _, rows in blocks)
    fig, axes = plt.subplots(1, 3, figsize=(15, 1.6 + 0.42 * n_rows), sharey=True,
                             gridspec_kw={"width_ratios": [3, 2, 1.4]}, layout="constrained")  # fmt: skip
    colors = {"dqn": "tab:blue", "ddqn": "tab:orange", "dsn": "tab:green", "adqn": "tab:purple"}
    spare = iter(["tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:grey"])
    for baseline in dict.fromkeys(b for task in tasks for b in task["poi"]):  # other labels: the next free colours
        if baseline not in colors:
            colors[baseline] = next(spare, "grey")
    labels = _draw_pairs(axes[0], tasks, blocks, colors, c, shown_as)
    axes[0].axvline(0.5, color="grey", linestyle="--")
    axes[0].set(
        xlim=(-0.02, 1.02),  # room for the dot or tick of an interval at 0 or 1
        yticks=range(n_rows),
        yticklabels=labels,
        ylim=(n_rows - 0.5, -0.5),  # the first task on top
        xlabel=f"P({shown_as.get(c, c)} > baseline), 95% CI\n(upper bar: final score; lower, dotted: area)",
    )
    _draw_iqm(axes[1], tasks, blocks, colors, c)
    axes[1].set(xlabel="IQM final score, 95% CI\n(scaled per task)")
    shown = dict.fromkeys(b for task in tasks for b in task["poi"])
    handles = [plt.Line2D([], [], color="black", linewidth=4, label=shown_as.get(c, c))]
    handles += [plt.Line2D([], [], color=colors[b], linewidth=4, label=shown_as.get(b, b)) for b in shown]
    axes[1].legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize=8)  # above, clear of rows
    _draw_first_steps(axes[2], tasks, blocks, colors, c)
    axes[2].set(xlim=(0, 1.12), xlabel="first step at the\nthreshold (median,\nshare of the budget;\nx: no seed reached it)")
    for ax in axes:  # a line between tasks, across the three panels
        for start, _ in blocks[1:]:
            ax.axhline(start - 0.5, color="grey", linewidth=0.6, alpha=0.5)
        ax.tick_params(axis="y", length=0)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_summary(
    grids: list[str | Path],
    out: str | Path,
    candidate: str = CENTRAL,
    baselines: tuple[str, ...] = BASELINES,
    names: dict[str, str] | None = None,
) -> dict[str, Any]:
    out = Path(out)
    missing = [str(g) for g in grids if not (Path(g) / "report.json").is_file()]
    if missing:
        raise ValueError(f"--summary: no report.json in {', '.join(missing)} (render each grid's report first)")
    summary = collect_summary([Path(g) for g in grids], candidate, tuple(baselines), names)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(render_summary(summary))
    plot_summary(summary, out / "summary.png")
    print(render_summary(summary))
    return summary
