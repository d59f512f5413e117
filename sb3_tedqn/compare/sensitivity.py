"""
The sensitivity report of a sweep: which arm still works when one hyperparameter is off its entry's value.

A sweep is a ``compare`` grid whose labels are arms, each on the entry and with one swept key changed:
``dqn``, ``dqn@learning_rate=0.0092``, ``tedqn@layer_norm=true,target_decay=0.2,target_update_interval=10``. A
label's arm is the label without its swept key; its configuration is the key and the multiplier of the entry's
value (read from the grid's hyperparameter files), or the entry itself.

    sb3-tedqn report runs/CartPole-v1-sweep --sensitivity learning_rate target_update_interval \\
        --pair tedqn@layer_norm=true,target_decay=0.2 dqn --threshold 475
    sb3-tedqn report runs/all --sensitivity learning_rate target_update_interval --grids runs/a runs/b \\
        --pair tedqn@layer_norm=true,target_decay=0.2 dqn        # over every grid's cells, from their reports

Per grid (``sensitivity.md``, ``.json``, ``.png``): the final score's IQM with its 95% interval against the
multiplier, one panel a key and one line an arm, with the threshold drawn; which arm **works** on which
configuration (the median final score over its seeds reaches the threshold); and each pair's P(A > B) on the
final score and on the area, per configuration and over the grid's configurations (each a task, the bootstrap
stratified over them; rliable). A run that the non-finite guard stopped scores the grid's floor (the lowest
evaluation mean of any of its runs, or ``--floor``) at every evaluation it did not reach. Over several grids
(``--grids``): the same P's over every grid's configurations, and one row a grid.
"""

import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tedqn.compare.grid import SETTLED, GridSpec, parse_label, run_entry, run_status
from sb3_tedqn.compare.report import area, env_threshold

ENTRY = "entry"


def split_label(label: str, keys: tuple[str, ...]) -> tuple[str, str | None, Any]:
    """``tedqn@layer_norm=true,learning_rate=0.01`` -> (``tedqn@layer_norm=true``, ``learning_rate``, 0.01)."""
    algo, overrides = parse_label(label)
    swept = [key for key in overrides if key in keys]
    if len(swept) > 1:
        raise ValueError(f"{label!r} changes {swept}: a sensitivity sweep changes one key at a time")
    _, _, spec = label.partition("@")
    kept = [item for item in spec.split(",") if item and item.split("=", 1)[0].strip() not in keys]
    arm = algo + ("@" + ",".join(kept) if kept else "")
    return (arm, swept[0], overrides[swept[0]]) if swept else (arm, None, None)


def _scores(folder: Path) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """A settled run's evaluation steps and means, and whether the non-finite guard stopped it."""
    status = run_status(folder)
    if not status or status.get("state") not in SETTLED or not (folder / "result.json").exists():
        return None
    saved = json.loads((folder / "result.json").read_text())
    returns = saved["episode_returns"]
    means = np.asarray([np.mean(episodes) for episodes in returns], dtype=float)
    return np.asarray(saved["timesteps"], dtype=float), means, "stopped" in saved


def grid_cells(out: Path, keys: tuple[str, ...], floor: float | None = None) -> dict[str, Any]:
    """Every settled run's final score and area, by arm and configuration, with the floor applied to stopped runs."""
    grid = json.loads((out / "grid.json").read_text())
    spec = GridSpec(env=grid["env"], algos=tuple(grid["algos"]), seeds=tuple(grid["seeds"]), setting=grid.get("setting"),
                    conf_dir=grid.get("conf_dir"))  # fmt: skip
    loaded: dict[tuple[str, str], list[tuple[int, np.ndarray, np.ndarray, bool]]] = {}
    for label in grid["algos"]:
        arm, key, value = split_label(label, keys)
        config = ENTRY
        if key is not None:
            multiplier = float(value) / float(run_entry(spec, arm, "")[key])
            config = f"{key} x{multiplier:.4g}"
        for seed in grid["seeds"]:
            scores = _scores(out / "runs" / label / f"seed{seed}")
            if scores is not None:
                loaded.setdefault((arm, config), []).append((seed, *scores))
    if not loaded:
        raise ValueError(f"{out}: no finished run")
    schedule = max((steps for runs in loaded.values() for _, steps, _, _ in runs), key=len)
    lowest = min(float(means.min()) for runs in loaded.values() for _, _, means, _ in runs if len(means))
    floor = lowest if floor is None else float(floor)
    cells: dict[str, dict[str, Any]] = {}
    for (arm, config), runs in loaded.items():
        finals, areas, seeds, stopped = [], [], [], 0
        for seed, _, means, was_stopped in sorted(runs, key=lambda run: run[0]):
            full = np.concatenate([means, np.full(len(schedule) - len(means), floor)]) if was_stopped else means
            finals.append(float(full[-1]))
            areas.append(area({"timesteps": schedule[: len(full)], "scores": full}))
            seeds.append(seed)
            stopped += was_stopped
        cells.setdefault(config, {})[arm] = {"seeds": seeds, "finals": finals, "areas": areas, "stopped": stopped}
    return {"env": grid["env"], "floor": floor, "cells": cells}


def _multiplier(config: str) -> float:
    return 1.0 if config == ENTRY else float(config.rsplit(" x", 1)[1])


def _p(pairs: dict[str, tuple[np.ndarray, np.ndarray]], reps: int) -> dict[str, dict[str, Any]]:
    from rliable import library as rly
    from rliable import metrics

    if not pairs:
        return {}
    np.random.seed(0)  # rliable's bootstrap draws from numpy's global stream
    point, interval = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=reps)
    return {name: {"point": float(point[name]), "ci95": [float(v) for v in np.ravel(interval[name])]} for name in pairs}


def improvement(cells: list[dict[str, Any]], a: str, b: str, measure: str, reps: int) -> dict[str, Any] | None:
    """P(a > b) on ``measure`` ("finals" or "areas") with the cells as tasks (stratified over them; the seeds cut
    to the fewest any cell has), or None where no cell has both arms."""
    both = [cell for cell in cells if a in cell and b in cell]
    if not both:
        return None
    n = min(min(len(cell[a][measure]), len(cell[b][measure])) for cell in both)
    x = np.array([cell[a][measure][:n] for cell in both]).T
    y = np.array([cell[b][measure][:n] for cell in both]).T
    return {**_p({"p": (x, y)}, reps)["p"], "cells": len(both), "seeds": n}


def _iqm(values: list[float], reps: int) -> dict[str, Any]:
    from rliable import library as rly
    from rliable import metrics

    np.random.seed(0)
    scores = {"x": np.asarray(values, dtype=float).reshape(-1, 1)}
    point, interval = rly.get_interval_estimates(scores, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps)
    return {"point": float(point["x"][0]), "ci95": [float(v) for v in np.ravel(interval["x"])]}


def sensitivity(
    out: str | Path, keys: tuple[str, ...], pairs: list[tuple[str, str]], threshold: float | None = None,
    floor: float | None = None, reps: int = 2000,
) -> dict[str, Any]:  # fmt: skip
    out = Path(out)
    found = grid_cells(out, keys, floor)
    threshold = env_threshold(found["env"]) if threshold is None else float(threshold)
    if threshold is None:
        raise ValueError(f"{found['env']} has no reward_threshold: give the score that counts as working (--threshold)")
    cells = found["cells"]
    arms = sorted({arm for cell in cells.values() for arm in cell})
    for a, b in pairs:
        if a not in arms or b not in arms:
            raise ValueError(f"--pair {a} {b}: the grid's arms are {', '.join(arms)}")
    rows = []
    for config in sorted(cells, key=lambda c: (c != ENTRY, c.rsplit(" x", 1)[0], _multiplier(c))):
        for arm, runs in sorted(cells[config].items()):
            median = float(np.median(runs["finals"]))
            rows.append({"config": config, "arm": arm, "seeds": len(runs["finals"]), "median_final": median,
                         "works": median >= threshold, "iqm_final": _iqm(runs["finals"], reps),
                         "stopped": runs["stopped"]})  # fmt: skip
    per_cell = {
        f"{a} > {b}": {config: {measure: improvement([cell], a, b, measure, reps) for measure in ("finals", "areas")}
                       for config, cell in cells.items()}
        for a, b in pairs
    }  # fmt: skip
    over = {f"{a} > {b}": {m: improvement(list(cells.values()), a, b, m, reps) for m in ("finals", "areas")}
            for a, b in pairs}  # fmt: skip
    works = {arm: sum(row["works"] for row in rows if row["arm"] == arm) for arm in arms}
    return {"env": found["env"], "keys": list(keys), "threshold": threshold, "floor": found["floor"],
            "configs": len(cells), "rows": rows, "works": works, "per_cell": per_cell, "over_cells": over,
            "cells": cells}  # fmt: skip


def _fmt(p: dict[str, Any] | None) -> str:
    return "—" if p is None else f"{p['point']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]"


def render(report: dict[str, Any], names: dict[str, str]) -> str:
    name = lambda arm: names.get(arm, arm)  # noqa: E731
    lines = [f"# Sensitivity: {report['env']}", "",
             f"Threshold {report['threshold']:g}: a configuration works for an arm when its median final score "
             f"reaches it. Floor for runs stopped on a non-finite value: {report['floor']:g}.", "",
             "| configuration | arm | seeds | median final | IQM final [95% CI] | works | stopped non-finite |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in report["rows"]:
        iqm, works = row["iqm_final"], "yes" if row["works"] else "no"
        interval = f"{iqm['point']:.1f} [{iqm['ci95'][0]:.1f}, {iqm['ci95'][1]:.1f}]"
        lines.append(f"| {row['config']} | {name(row['arm'])} | {row['seeds']} | {row['median_final']:.1f} | "
                     f"{interval} | {works} | {row['stopped']} |")  # fmt: skip
    total = report["configs"]
    counts = ", ".join(f"{name(a)} {n} of {total}" for a, n in report["works"].items())
    lines += ["", f"Configurations that work: {counts}", ""]
    for pair, by_config in report["per_cell"].items():
        a, b = pair.split(" > ")
        lines += [f"## P({name(a)} > {name(b)})", "", "| configuration | final score | area |", "|---|---|---|"]
        for config, p in by_config.items():
            lines.append(f"| {config} | {_fmt(p['finals'])} | {_fmt(p['areas'])} |")
        over = report["over_cells"][pair]
        lines += [f"| over the {total} configurations | {_fmt(over['finals'])} | {_fmt(over['areas'])} |", ""]
    return "\n".join(lines)


def plot(report: dict[str, Any], names: dict[str, str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = report["keys"]
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.8), squeeze=False, sharey=True)
    arms = sorted(report["works"])
    colors = {arm: f"C{i}" for i, arm in enumerate(arms)}
    for ax, key in zip(axes[0], keys, strict=True):
        on_key = [r for r in report["rows"] if r["config"] == ENTRY or r["config"].startswith(f"{key} x")]
        for arm in arms:
            mine = sorted((r for r in on_key if r["arm"] == arm), key=lambda r: _multiplier(r["config"]))
            x = [_multiplier(r["config"]) for r in mine]
            iqm = [r["iqm_final"]["point"] for r in mine]
            ax.plot(x, iqm, marker="o", color=colors[arm], label=names.get(arm, arm))
            ax.fill_between(x, [r["iqm_final"]["ci95"][0] for r in mine], [r["iqm_final"]["ci95"][1] for r in mine],
                            color=colors[arm], alpha=0.15)  # fmt: skip
        ax.axhline(report["threshold"], color="k", linestyle="--", linewidth=1, label="threshold")
        ax.set_xscale("log")
        ticks = sorted({_multiplier(r["config"]) for r in on_key})
        ax.set_xticks(ticks, [f"×{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel(f"{key}, multiple of the entry's")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("IQM final score (95% CI)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)  # clear of the lines
    fig.suptitle(report["env"])
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_sensitivity(
    out: str | Path, keys: tuple[str, ...], pairs: list[tuple[str, str]], names: dict[str, str],
    threshold: float | None = None, floor: float | None = None, reps: int = 2000,
) -> dict[str, Any]:  # fmt: skip
    out = Path(out)
    report = sensitivity(out, keys, pairs, threshold=threshold, floor=floor, reps=reps)
    text = render(report, names)
    (out / "sensitivity.md").write_text(text)
    (out / "sensitivity.json").write_text(json.dumps(report, indent=1))
    plot(report, names, out / "sensitivity.png")
    print(text)
    return report


def make_sensitivity_aggregate(grids: list[str], out: str | Path, pairs: list[tuple[str, str]], names: dict[str, str],
                               reps: int = 2000) -> dict[str, Any]:  # fmt: skip
    """Over every grid's configurations, from each grid's ``sensitivity.json``; one row a grid and a figure."""
    out = Path(out)
    reports = []
    for grid in grids:
        path = Path(grid) / "sensitivity.json"
        if not path.exists():
            raise ValueError(f"{grid} has no sensitivity report: run `sb3-tedqn report {grid} --sensitivity ...` first")
        reports.append(json.loads(path.read_text()))
    every = [cell for report in reports for cell in report["cells"].values()]
    over = {f"{a} > {b}": {m: improvement(every, a, b, m, reps) for m in ("finals", "areas")} for a, b in pairs}
    tasks = [{"env": r["env"], "configs": r["configs"], "works": r["works"],
              "p": {f"{a} > {b}": improvement(list(r["cells"].values()), a, b, "finals", reps) for a, b in pairs}}
             for r in reports]  # fmt: skip
    name = lambda arm: names.get(arm, arm)  # noqa: E731
    arms = sorted({arm for r in reports for arm in r["works"]})
    lines = [f"# Sensitivity over {len(reports)} grids, {len(every)} configurations", "",
             "| task | configurations | " + " | ".join(f"P({name(a)} > {name(b)}), final" for a, b in pairs) + " | "
             + " | ".join(f"{name(arm)} works" for arm in arms) + " |",
             "|---|---|" + "---|" * (len(pairs) + len(arms))]  # fmt: skip
    for task in tasks:
        lines.append(f"| {task['env']} | {task['configs']} | " + " | ".join(_fmt(task["p"][k]) for k in task["p"]) + " | "
                     + " | ".join(str(task["works"].get(arm, "—")) for arm in arms) + " |")  # fmt: skip
    lines.append(f"| every configuration | {len(every)} | " + " | ".join(_fmt(over[k]["finals"]) for k in over) + " |"
                 + " |" * len(arms))  # fmt: skip
    lines += ["", "Over every configuration, the area: " + "; ".join(f"P({name(k.split(' > ')[0])} > "
              f"{name(k.split(' > ')[1])}) {_fmt(v['areas'])}" for k, v in over.items()), ""]  # fmt: skip
    summary = {"grids": [str(g) for g in grids], "over_cells": over, "tasks": tasks}
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensitivity.md").write_text("\n".join(lines))
    (out / "sensitivity.json").write_text(json.dumps(summary, indent=1))
    _plot_aggregate(tasks, over, pairs, names, out / "sensitivity.png")
    print("\n".join(lines))
    return summary


def _plot_aggregate(tasks: list[dict[str, Any]], over: dict[str, Any], pairs: list[tuple[str, str]],
                    names: dict[str, str], path: Path) -> None:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [task["env"] for task in tasks] + ["every configuration"]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 0.45 * len(rows) + 1.4), squeeze=False,
                             sharey=True)  # fmt: skip
    for ax, (a, b) in zip(axes[0], pairs, strict=True):
        key = f"{a} > {b}"
        estimates = [task["p"][key] for task in tasks] + [over[key]["finals"]]
        for y, p in enumerate(estimates):
            if p is not None:
                ax.errorbar(p["point"], y, xerr=[[p["point"] - p["ci95"][0]], [p["ci95"][1] - p["point"]]], fmt="o",
                            color="C3" if y == len(tasks) else "C0", capsize=3)  # fmt: skip
        ax.axvline(0.5, color="k", linestyle="--", linewidth=1)
        ax.set_xlim(0, 1)
        ax.set_title(f"P({names.get(a, a)} > {names.get(b, b)})", fontsize=9)
        ax.set_xlabel("final score, over configurations")
        ax.grid(alpha=0.3)
    axes[0][0].set_yticks(range(len(rows)), rows)
    axes[0][0].invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
