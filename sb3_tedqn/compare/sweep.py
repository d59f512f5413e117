"""
A one-hyperparameter sweep read across a grid: per algorithm and value of ``key``, the IQM final score with its
95% interval, the fraction of seeds whose held-out max Q exceeds the bound on true values, and the mean member
spread; one figure over the values.

    sb3-tedqn report runs/CartPole-v1-target-update --sweep target_update_interval --default 100

Labels ``algo@key=value`` give the value; a plain ``algo`` has the entry's own value (``--default``). The bound on
true values is r_max / (1 - γ), given by ``--value-bound`` (CartPole-v1: reward 1 a step, γ = 0.99: 100). The
member spread (``train/member_spread``, averaged over the run) is read from each run's tensorboard log where it is
still there, and kept in ``member_spread.json`` beside ``grid.json``, so that a clone re-renders it.
"""

import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tedqn.compare.grid import parse_label, run_status
from sb3_tedqn.compare.report import collect, interval_estimates, q_summary, summarise


def _tensorboard_spread(out: Path, label: str, seed: int) -> float | None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = []
    for events in (out / "tb" / f"{label}_seed{seed}").glob("**/events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events.parent))
        accumulator.Reload()
        if "train/member_spread" in accumulator.Tags().get("scalars", []):
            values += [event.value for event in accumulator.Scalars("train/member_spread")]
    return float(np.mean(values)) if values else None


def member_spreads(out: Path, grid: dict[str, Any]) -> dict[str, dict[str, float]]:
    """
    label -> seed -> mean member spread over the run, from the tensorboard logs of finished runs (cached in
    member_spread.json; a run still running is read once it is done).
    """
    cache = out / "member_spread.json"
    spreads: dict[str, dict[str, float]] = json.loads(cache.read_text()) if cache.exists() else {}
    for label in grid["algos"]:
        for seed in grid["seeds"]:
            finished = (run_status(out / "runs" / label / f"seed{seed}") or {}).get("state") == "done"
            if finished and str(seed) not in spreads.get(label, {}):  # a running run's log is not its whole run
                value = _tensorboard_spread(out, label, seed)
                if value is not None:
                    spreads.setdefault(label, {})[str(seed)] = value
    cache.write_text(json.dumps(spreads, indent=1, sort_keys=True))
    return spreads


def _improvement_over(rows: list[dict[str, Any]], finals: dict[str, list[float]], reference: str, reps: int) -> None:
    """
    Each row's P(it > ``reference`` at the same value) with its 95% CI (rliable), in place. Where the reference
    was run at one value only (the swept key is not one of its own, e.g. DQN in a sweep of λ), every row is
    compared with that run.
    """
    from rliable import library as rly
    from rliable import metrics

    base: dict[Any, str] = {row["value"]: row["label"] for row in rows if row["algo"] == reference}
    only = next(iter(base.values())) if len(base) == 1 else None
    pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for i, row in enumerate(rows):
        against = base.get(row["value"], only)
        if row["algo"] != reference and against is not None:
            pairs[str(i)] = (np.asarray(finals[row["label"]]).reshape(-1, 1), np.asarray(finals[against]).reshape(-1, 1))
    if not pairs:
        return
    np.random.seed(0)
    point, interval = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=reps)
    for i, row in enumerate(rows):
        if str(i) in pairs:
            row[f"p_over_{reference}"] = {
                "point": float(point[str(i)]),
                "ci95": [float(v) for v in np.ravel(interval[str(i)])],
            }


def sweep_table(
    out: str | Path, key: str, default: Any, value_bound: float, reps: int = 2000, reference: str = "dqn"
) -> list[dict[str, Any]]:
    out = Path(out)
    grid, runs = collect(out)
    table = summarise(grid["env"], runs)
    intervals = interval_estimates(table, reps=reps)["iqm"]
    values = q_summary(runs)
    spreads = member_spreads(out, grid)
    rows = []
    for label in runs:
        algo, overrides = parse_label(label)
        others = ",".join(f"{k}={v}" for k, v in overrides.items() if k != key)
        algo = f"{algo}@{others}" if others else algo  # the line this run belongs to: its label without the key
        heldout = values.get(label, {}).get("heldout_q", [])
        spread = list(spreads.get(label, {}).values())
        rows.append({
            "label": label, "algo": algo, "value": overrides.get(key, default), "seeds": len(runs[label]),
            "iqm": intervals[label]["point"], "ci95": intervals[label]["ci95"],
            "final": table[label]["final"], "reached": table[label]["reached"],
            "reach_step": table[label]["reach_step"],
            "diverged": float(np.mean(np.asarray(heldout) > value_bound)) if heldout else None,
            "heldout_median": float(np.median(heldout)) if heldout else None,
            "member_spread": float(np.mean(spread)) if spread else None, "spread_seeds": len(spread),
        })  # fmt: skip
    rows = sorted(rows, key=lambda row: (row["algo"], float(row["value"])))
    _improvement_over(rows, {label: table[label]["finals"] for label in runs}, reference, reps)
    return rows


def render(rows: list[dict[str, Any]], key: str, reference: str = "dqn") -> str:
    lines = [
        f"| algorithm | {key} | seeds | IQM final [95% CI] | mean ± std final | P(it > {reference}) [95% CI] | threshold "
        "reached | first step (mean) | held-out max Q > bound | held-out max Q (median) | member spread (seeds) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        reach = f"{row['reach_step']['mean']:.0f}" if row["reach_step"] else "—"
        spread = f"{row['member_spread']:.3f} ({row['spread_seeds']})" if row["member_spread"] is not None else "—"
        diverged = "—" if row["diverged"] is None else f"{row['diverged']:.0%}"
        heldout = "—" if row["heldout_median"] is None else f"{row['heldout_median']:.1f}"
        p = row.get(f"p_over_{reference}")
        improvement = f"{p['point']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]" if p else "—"
        lines.append(
            f"| {row['algo']} | {row['value']} | {row['seeds']} | {row['iqm']:.1f} [{row['ci95'][0]:.1f}, "
            f"{row['ci95'][1]:.1f}] | {row['final']['mean']:.1f} ± {row['final']['std']:.1f} | {improvement} | "
            f"{row['reached']}/{row['seeds']} | {reach} | {diverged} | {heldout} | {spread} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], key: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_score, ax_div) = plt.subplots(1, 2, figsize=(10, 3.8))
    for algo in sorted({row["algo"] for row in rows}):
        mine = [row for row in rows if row["algo"] == algo]
        x = [float(row["value"]) for row in mine]
        iqm = np.array([row["iqm"] for row in mine])
        low, high = np.array([row["ci95"][0] for row in mine]), np.array([row["ci95"][1] for row in mine])
        line = ax_score.plot(x, iqm, marker="o", label=algo)[0]
        ax_score.fill_between(x, low, high, color=line.get_color(), alpha=0.15)
        ax_div.plot(x, [100 * (row["diverged"] or 0.0) for row in mine], marker="o", color=line.get_color(), label=algo)
    values = sorted({float(row["value"]) for row in rows})
    for ax in (ax_score, ax_div):
        ax.set_xscale("log")
        ax.set_xticks(values, [f"{v:g}" for v in values])
        ax.minorticks_off()
        ax.set_xlabel(f"{key} (log scale)")
        ax.grid(alpha=0.3)
    ax_score.set_ylabel("IQM final score (95% CI)")
    ax_div.set_ylabel("% of seeds with held-out max Q > bound")
    ax_score.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_sweep_report(out: str | Path, key: str, default: Any, value_bound: float, reps: int = 2000) -> str:
    out = Path(out)
    rows = sweep_table(out, key, default, value_bound, reps=reps)
    text = render(rows, key)
    (out / f"sweep_{key}.md").write_text(text)
    (out / f"sweep_{key}.json").write_text(json.dumps(rows, indent=1))
    plot(rows, key, out / f"sweep_{key}.png")
    print(text)
    return text
