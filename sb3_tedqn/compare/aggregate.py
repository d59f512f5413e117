"""
P(A > B) over several tasks at once: each grid a task, rliable's probability of improvement averaged over the
tasks, with its 95% bootstrap interval stratified over them (runs are resampled within each task), on the final
score and on the area under the evaluation curve, for pairs of labels that every grid holds.

    sb3-tedqn report OUT --aggregate GRID [GRID ...] --pair A B [--pair A B ...]    # OUT/aggregate.md and .json

Every grid must be complete for the labels compared (the same number of finished seeds in each): rliable's
stratified bootstrap takes one (runs × tasks) matrix a label.
"""

import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tedqn.compare.report import (
    collect,
    draw_curves,
    probabilities_of_improvement,
    reading,
    summarise,
    value_scale,
)

#: the measures and the key of their per-seed values in a report's table
MEASURES = {"final": "finals", "area": "areas"}


def task_scores(grids: list[Path], labels: set[str]) -> tuple[list[str], dict[str, dict[str, np.ndarray]]]:
    """(the tasks' env ids, {measure: {label: a (seeds × tasks) matrix}}) of the finished runs of every grid."""
    envs: list[str] = []
    columns: dict[str, dict[str, list[np.ndarray]]] = {measure: {label: [] for label in labels} for measure in MEASURES}
    seeds: dict[str, int] = {}
    for grid_dir in grids:
        grid, runs = collect(grid_dir)
        table = summarise(grid["env"], runs)
        envs.append(grid["env"])
        for label in sorted(labels):
            if label not in table:
                raise ValueError(f"{grid_dir}: no finished run of {label!r}; labels: {', '.join(table) or 'none'}")
            n = table[label]["seeds"]
            if seeds.setdefault(label, n) != n:
                raise ValueError(
                    f"{grid_dir}: {n} finished seeds of {label!r} against {seeds[label]} in the grids before it; the "
                    "aggregate needs the same number in every task (complete grids)"
                )
            for measure, key in MEASURES.items():
                columns[measure][label].append(np.asarray(table[label][key], dtype=float))
    matrices = {m: {label: np.stack(cols, axis=1) for label, cols in by_label.items()} for m, by_label in columns.items()}
    return envs, matrices


def make_aggregate(
    grids: list[str | Path],
    pairs: list[tuple[str, str]],
    out: str | Path,
    reps: int = 2000,
    seed: int = 0,
    names: dict[str, str] | None = None,
) -> dict[str, Any]:
    """P(A > B) over the grids' tasks for each pair, into ``out/aggregate.md`` and ``out/aggregate.json``, and every
    task's curves into ``out/learning_curves.png``. The table, its readings and the figure's legend show a label by
    its entry in ``names``, if any; ``aggregate.json`` keeps the labels (``a``, ``b``) and records in ``names`` the
    name each label was shown by."""
    if not pairs:
        raise ValueError("--aggregate needs at least one --pair A B")
    grid_dirs = [Path(g) for g in grids]
    envs, matrices = task_scores(grid_dirs, {label for pair in pairs for label in pair})
    np.random.seed(seed)  # rliable's bootstrap draws from numpy's global stream
    finals = probabilities_of_improvement(matrices["final"], pairs, reps)
    areas = probabilities_of_improvement(matrices["area"], pairs, reps)
    name = (names or {}).get
    rows = [
        {"a": a, "b": b, "point": final["point"], "ci95": final["ci95"], "area_point": area["point"],
         "area_ci95": area["ci95"], "reading": reading(name(a, a), name(b, b), final["ci95"], area["ci95"]),
         "seeds": int(matrices["final"][a].shape[0])}
        for (a, b), final, area in zip(pairs, finals, areas, strict=True)
    ]  # fmt: skip
    lines = [f"# P(A > B) over {len(envs)} tasks", "",
             f"Tasks: {', '.join(envs)} ({', '.join(str(g) for g in grid_dirs)}). P(A > B) of each task averaged over "
             f"the tasks, on the final score and on the area under the evaluation curve, each with its 95% bootstrap "
             f"interval stratified over the tasks ({reps} resamples). Reading: A better (worse) when the final score's "
             "interval lies above (below) 0.5; otherwise A faster (slower) when the area's does; otherwise a tie.", "",
             "| A | B | P(A > B), final [95% CI] | P(A > B), area [95% CI] | seeds a task | reading |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        lines.append(
            f"| {name(row['a'], row['a'])} | {name(row['b'], row['b'])} | {row['point']:.2f} [{row['ci95'][0]:.2f}, "
            f"{row['ci95'][1]:.2f}] | "
            f"{row['area_point']:.2f} [{row['area_ci95'][0]:.2f}, {row['area_ci95'][1]:.2f}] | {row['seeds']} | "
            f"{row['reading']} |"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "aggregate.md").write_text("\n".join(lines) + "\n")
    labels = sorted({label for pair in pairs for label in pair})
    legend = plot_tasks(grid_dirs, labels, out / "learning_curves.png", names)
    result = {"tasks": envs, "grids": [str(g) for g in grid_dirs], "reps": reps, "pairs": rows,
              "names": dict(zip(labels, legend, strict=True))}  # fmt: skip
    (out / "aggregate.json").write_text(json.dumps(result, indent=2))
    print(f"aggregate: {out / 'aggregate.md'}, {out / 'learning_curves.png'}")
    return result


def plot_tasks(grids: list[Path], labels: list[str], path: Path, names: dict[str, str] | None = None) -> list[str]:
    """One panel a task: the evaluation curves of ``labels`` (mean, min–max over seeds), and below them the held-out
    max Q (mean over seeds; symlog where a run diverges), so that each task's learning and values sit side by side.
    Returns the legend's entries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(grids), figsize=(3.6 * len(grids), 6.5), squeeze=False, layout="constrained")
    for column, grid_dir in enumerate(grids):
        grid, runs = collect(grid_dir)
        shown = {label: runs[label] for label in labels if label in runs}
        top, bottom = axes[0][column], axes[1][column]
        draw_curves(top, shown)
        top.set(title=grid["env"], xlabel="environment steps", ylabel="evaluation return" if column == 0 else None)
        for label, seeds in shown.items():
            with_q = [r["q"] for r in seeds if "q" in r and len(r["q"]["timesteps"])]
            if with_q:
                n = min(len(q["timesteps"]) for q in with_q)
                bottom.plot(with_q[0]["timesteps"][:n], np.mean([q["heldout_q"][:n] for q in with_q], axis=0), label=label)
        bottom.set(xlabel="environment steps", ylabel="held-out max Q (mean)" if column == 0 else None)
        value_scale(bottom)
    handles, shown_labels = axes[0][0].get_legend_handles_labels()
    legend = [(names or {}).get(label, label) for label in (text.rsplit(" (", 1)[0] for text in shown_labels)]
    fig.legend(handles, legend, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return legend
