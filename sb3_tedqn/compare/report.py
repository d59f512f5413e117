"""
The comparison report, rendered from the files of finished runs (no training): Markdown, JSON, PNG figures.

Per algorithm, over seeds: mean ± std of the final evaluation score and of the best policy's score (the paper's
Table 1 form); the step and episode at which the evaluation score first reaches the env's reward threshold,
with how many seeds got there; TEDQN's improvement and standard-deviation reduction over each baseline in %;
IQM with 95% stratified-bootstrap confidence intervals and the probability of improvement (rliable).

Learning speed, beside the final score: the **area** under the evaluation curve divided by the budget (the mean of
a run's evaluations, each standing for the ``eval_freq`` steps before it), with its IQM and P(TEDQN > it) as for
the final score, and the first step at the threshold with its median and range over the seeds that reach it.
Figures: learning curves (mean, min–max band) and held-out predicted Q next to the actual discounted return.
For runs of ``TEDQN(engage=...)``: how many seeds engaged the ensemble, at which steps, and by which check.
"""

import json
from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_tedqn.compare.grid import run_status
from sb3_tedqn.compare.provenance import describe, describe_machines

CENTRAL = "tedqn"
FILE_BUDGET = "the hyperparameter file's n_timesteps"


def load_run(folder: Path) -> dict[str, Any] | None:
    """The series of one finished run (its ``result.json``), or None if it did not finish."""
    status = run_status(folder)
    if not status or status.get("state") != "done" or not (folder / "result.json").exists():
        return None
    saved = json.loads((folder / "result.json").read_text())
    run: dict[str, Any] = {
        "timesteps": np.asarray(saved["timesteps"]),
        "scores": np.asarray(saved["episode_returns"], dtype=float).mean(axis=1),
        "code": status.get("code"),
        "machine": status.get("machine"),
    }
    if "episode_ends" in saved:
        run["episode_ends"] = np.asarray(saved["episode_ends"])
    if "q" in saved:
        run["q"] = {key: np.asarray(value) for key, value in saved["q"].items()}
    if "engage" in saved:
        run["engage"] = saved["engage"]
    return run


def collect(out: Path, first_seeds: int | None = None) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    """The grid's spec and its finished runs per label; with ``first_seeds``, only the grid's first N seeds."""
    grid = json.loads((out / "grid.json").read_text())
    if first_seeds is not None:
        grid = {**grid, "seeds": grid["seeds"][:first_seeds]}
    runs: dict[str, list[dict[str, Any]]] = {}
    for label in grid["algos"]:
        for seed in grid["seeds"]:
            run = load_run(out / "runs" / label / f"seed{seed}")
            if run is not None:
                run["seed"] = seed
                runs.setdefault(label, []).append(run)
    return grid, runs


def _mean_std(values: list[float]) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "std": float(np.std(values)), "n": len(values)}


def area(run: dict[str, Any]) -> float:
    """The area under a run's evaluation curve divided by its budget: the mean of its evaluations, each standing for
    the steps since the one before (the first for the steps since 0), which are equally spaced in a grid."""
    steps, scores = np.asarray(run["timesteps"], dtype=float), np.asarray(run["scores"], dtype=float)
    widths = np.diff(steps, prepend=0.0)
    return float(np.sum(widths * scores) / steps[-1])


def reached(row: dict[str, Any]) -> str:
    """How many seeds reached the threshold, "k/n"; "no threshold" where there is none to reach (not a failure)."""
    return "no threshold" if row.get("threshold") is None else f"{row['reached']}/{row['seeds']}"


def _median_min_max(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def env_threshold(env: str) -> float | None:
    """The env's ``reward_threshold``; none for an env this Python cannot find (a grid's files read where its env
    is not installed), whose report then gives no first step unless given a threshold."""
    if env.startswith("MinAtar/"):
        from sb3_tedqn.minatar import register_minatar_envs

        register_minatar_envs()  # MinAtar's package does not register its games with gymnasium itself
    try:
        return gym.spec(env).reward_threshold
    except gym.error.Error:
        return None


def summarise(env: str, runs: dict[str, list[dict[str, Any]]], threshold: float | None = None) -> dict[str, Any]:
    """The report's table: per label, the final score, the area, the best policy and the first step at ``threshold``
    (default: the env's ``reward_threshold``, which MinAtar's games, for one, do not have)."""
    threshold = env_threshold(env) if threshold is None else float(threshold)
    table: dict[str, Any] = {}
    for algo, seeds in runs.items():
        finals = [float(r["scores"][-1]) for r in seeds]
        areas = [area(r) for r in seeds]
        bests = [float(r["scores"].max()) for r in seeds]
        reach_steps, reach_episodes = [], []
        if threshold is not None:
            for r in seeds:
                hits = np.nonzero(r["scores"] >= threshold)[0]
                if len(hits):
                    step = float(r["timesteps"][hits[0]])
                    reach_steps.append(step)
                    if "episode_ends" in r:
                        reach_episodes.append(float(np.searchsorted(r["episode_ends"], step, side="right")))
        table[algo] = {
            "final": _mean_std(finals), "best": _mean_std(bests), "finals": finals, "bests": bests,
            "threshold": threshold, "reached": len(reach_steps), "seeds": len(seeds),
            "reach_step": _mean_std(reach_steps) if reach_steps else None,
            "reach_episode": _mean_std(reach_episodes) if reach_episodes else None,
            "areas": areas, "area": _mean_std(areas), "reach_steps": reach_steps,
            "budget": float(max(r["timesteps"][-1] for r in seeds)),
            "reach_step_range": _median_min_max(reach_steps) if reach_steps else None,
        }  # fmt: skip
    if CENTRAL in table:
        central = table[CENTRAL]
        for algo, row in table.items():
            if algo == CENTRAL:
                continue
            base_mean, base_std = row["final"]["mean"], row["final"]["std"]
            row["tedqn_improvement_pct"] = 100 * (central["final"]["mean"] - base_mean) / abs(base_mean) if base_mean else None
            spread_known = base_std and central["final"]["n"] >= 2 and row["final"]["n"] >= 2  # one seed has no spread
            row["tedqn_std_reduction_pct"] = 100 * (1 - central["final"]["std"] / base_std) if spread_known else None
    return table


def q_summary(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per algorithm and seed: held-out max Q and predicted vs actual discounted return at the last diagnostic, and
    the predicted − actual gap averaged over all of the run's diagnostics (overestimation during training)."""
    summary: dict[str, Any] = {}
    for algo, seeds in runs.items():
        histories = [r["q"] for r in seeds if "q" in r and len(r["q"]["timesteps"])]
        if histories:
            summary[algo] = {
                key: [float(q[key][-1]) for q in histories] for key in ("heldout_q", "predicted_q", "discounted_return")
            }
            summary[algo]["gap_over_run"] = [
                float(np.mean(np.subtract(q["predicted_q"], q["discounted_return"]))) for q in histories
            ]
            summary[algo]["heldout_q_peak"] = [_peak(q["heldout_q"]) for q in histories]
    return summary


def _peak(values: list[float]) -> float:
    """The highest of a run's held-out max Q; a non-finite one (a diverged network) counts as infinite."""
    array = np.asarray(values, dtype=float)
    return float(np.max(np.where(np.isfinite(array), array, np.inf)))


#: The per-run measures that get interval estimates: the key of their per-seed values in a table row, and the
#: suffix of their keys in ``interval_estimates`` (the final score's keys have none)
MEASURES = {"final": ("finals", ""), "area": ("areas", "_area")}


def engage_summary(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """For the labels whose runs have an ``engage`` rule: how many seeds engaged the ensemble, at which steps, and
    which check engaged it."""
    summary = {}
    for algo, seeds in runs.items():
        records = [run["engage"] for run in seeds if "engage" in run]
        if records:
            engaged = [r for r in records if r["engaged"]]
            summary[algo] = {
                "engaged": len(engaged),
                "seeds": len(records),
                "steps": [r["engaged_at"] for r in engaged],
                "reasons": dict(Counter(r["reason"] for r in engaged)),
            }
    return summary


def _scores(table: dict[str, Any], measure: str) -> dict[str, np.ndarray]:
    key = MEASURES[measure][0]
    return {algo: np.asarray(row[key], dtype=float).reshape(-1, 1) for algo, row in table.items()}


def probabilities_of_improvement(
    scores: dict[str, np.ndarray], pairs: list[tuple[str, str]], reps: int
) -> list[dict[str, Any]]:
    """P(A > B) with its 95% stratified bootstrap interval (rliable) for each pair of labels of ``scores``."""
    from rliable import library as rly
    from rliable import metrics

    if not pairs:
        return []
    indexed = {str(i): (scores[a], scores[b]) for i, (a, b) in enumerate(pairs)}  # labels may hold commas
    point, interval = rly.get_interval_estimates(indexed, metrics.probability_of_improvement, reps=reps)
    return [{"point": float(point[str(i)]), "ci95": [float(v) for v in np.ravel(interval[str(i)])]} for i in range(len(pairs))]


def interval_estimates(table: dict[str, Any], reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """
    IQM with 95% stratified bootstrap CIs, and P(TEDQN > baseline), with rliable: of the final scores (keys ``iqm``,
    ``probability_of_improvement``), then of the areas (``iqm_area``, ``probability_of_improvement_area``). One
    random stream from ``seed``, the final score's draws first, so that adding a measure leaves its figures as
    they were.
    """
    from rliable import library as rly
    from rliable import metrics

    np.random.seed(seed)
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    result: dict[str, Any] = {}
    for measure, (key, suffix) in MEASURES.items():
        if not all(key in row for row in table.values()):  # a table without this measure's per-seed values
            continue
        scores = _scores(table, measure)
        point, intervals = rly.get_interval_estimates(scores, iqm, reps=reps)
        result["iqm" + suffix] = {
            a: {"point": float(point[a][0]), "ci95": [float(v) for v in intervals[a][:, 0]]} for a in scores
        }
        if CENTRAL in scores:
            others = [a for a in scores if a != CENTRAL]
            if others:
                estimates = probabilities_of_improvement(scores, [(CENTRAL, a) for a in others], reps)
                result["probability_of_improvement" + suffix] = dict(zip(others, estimates, strict=True))
    return result


def _median_range(values: np.ndarray) -> str:
    return f"{np.median(values):.1f} [{values.min():.1f}, {values.max():.1f}]"


def _fmt(stat: dict[str, float] | None, digits: int = 1) -> str:
    return "—" if stat is None else f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def render_markdown(
    env: str,
    grid: dict[str, Any],
    table: dict[str, Any],
    intervals: dict[str, Any],
    figures: list[str],
    q: dict[str, Any],
    engaged: dict[str, Any] | None = None,
    value_bound: float | None = None,
) -> str:
    threshold = next(iter(table.values()))["threshold"] if table else None
    stated = (f"reward threshold {threshold}." if threshold is not None
              else "no reward threshold (the env has none: give --threshold to count the seeds that reach one).")  # fmt: skip
    lines = [f"# {env}: {', '.join(table)}", "",
             f"Seeds {grid['seeds']}; budget: {grid.get('n_timesteps') or FILE_BUDGET} steps; "
             f"evaluation every {grid['eval_freq']} steps over {grid['eval_episodes']} episodes; {stated}", "",
             f"Code: {grid.get('code_summary', 'unrecorded')}.", "",
             f"Machines: {grid.get('machine_summary', 'unrecorded')} (runs are bit for bit the same only on the "
             "same kind of processor).", "",
             "| algorithm | final score | best policy | threshold reached | first step (mean ± std) | first episode | "
             "IQM final [95% CI] | P(TEDQN > it) [95% CI] | TEDQN vs it: mean | std |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for algo, row in table.items():
        iqm = intervals.get("iqm", {}).get(algo)
        poi = intervals.get("probability_of_improvement", {}).get(algo)
        imp, red = row.get("tedqn_improvement_pct"), row.get("tedqn_std_reduction_pct")
        lines.append(
            f"| {algo} | {_fmt(row['final'])} | {_fmt(row['best'])} | {reached(row)} | "
            f"{_fmt(row['reach_step'], 0)} | {_fmt(row['reach_episode'], 0)} | "
            + (f"{iqm['point']:.1f} [{iqm['ci95'][0]:.1f}, {iqm['ci95'][1]:.1f}]" if iqm else "—")
            + " | "
            + (f"{poi['point']:.2f} [{poi['ci95'][0]:.2f}, {poi['ci95'][1]:.2f}]" if poi else "—")
            + " | "
            + (f"{imp:+.1f}%" if imp is not None else "—")
            + " | "
            + (f"{red:+.1f}%" if red is not None else "—")
            + " |"
        )
    lines += ["", "Final score: the last evaluation's mean return; best policy: the best evaluation. "
              "\"TEDQN vs it\": (TEDQN − it) / |it| of the mean final score, and 1 − std(TEDQN) / std(it) "
              "of its spread over seeds.", ""]  # fmt: skip
    lines += _speed_lines(table, intervals)
    if q:
        lines += ["Value estimates at the last diagnostic, per seed (held-out max Q; on greedy episodes, predicted max Q "
                  "and the discounted return actually obtained from the same states):", "",
                  "| algorithm | held-out max Q: median [min, max] | predicted Q − actual return: median [min, max] "
                  "| predicted − actual, mean over the run: median [min, max] |",
                  "|---|---|---|---|"]  # fmt: skip
        for algo, values in q.items():
            held = np.asarray(values["heldout_q"])
            gap = np.asarray(values["predicted_q"]) - np.asarray(values["discounted_return"])
            run_gap = np.asarray(values["gap_over_run"])
            lines.append(f"| {algo} | {_median_range(held)} | {_median_range(gap)} | {_median_range(run_gap)} |")
        lines += ["", "Mean over the run: each seed's predicted − actual gap averaged over all its diagnostics "
                  "(one every q_eval_freq steps), then the median and range over seeds.", ""]  # fmt: skip
        lines += _peak_lines(q, value_bound)
    if engaged:
        lines += ["Engagement (`engage=...`): the seeds whose rule engaged the ensemble, the step at which it did, and "
                  "the check that engaged it:", "",
                  "| algorithm | engaged | step: median [min, max] | by |", "|---|---|---|---|"]  # fmt: skip
        for algo, row in engaged.items():
            at = np.asarray(row["steps"])
            steps = f"{np.median(at):,.0f} [{at.min():,}, {at.max():,}]" if len(at) else "—"
            reasons = ", ".join(f"{name} {count}" for name, count in sorted(row["reasons"].items())) or "—"
            lines.append(f"| {algo} | {row['engaged']}/{row['seeds']} | {steps} | {reasons} |")
        lines.append("")
    lines += [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    return "\n".join(lines) + "\n"


def _peak_lines(q: dict[str, Any], value_bound: float | None) -> list[str]:
    """The highest held-out max Q of each seed over its run, and (with a bound on true values) how many passed it."""
    peaks = {algo: np.asarray(values["heldout_q_peak"]) for algo, values in q.items() if "heldout_q_peak" in values}
    if not peaks:
        return []
    bound = "" if value_bound is None else f" | seeds above the bound {value_bound:g} at a diagnostic"
    lines = ["The held-out max Q at its highest over each run (every diagnostic, not only the last)"
             + ("" if value_bound is None else f", against the bound on true values r_max / (1 − γ) = {value_bound:g}")
             + ":", "", f"| algorithm | highest held-out max Q: median [min, max]{bound} |",
             "|---|---|" + ("---|" if bound else "")]  # fmt: skip
    for algo, peak in peaks.items():
        over = "" if value_bound is None else f" | {int(np.sum(peak > value_bound))}/{len(peak)}"
        lines.append(f"| {algo} | {_median_range(peak)}{over} |")
    return [*lines, ""]


def _interval(estimate: dict[str, Any] | None, digits: int) -> str:
    if estimate is None:
        return "—"
    return f"{estimate['point']:.{digits}f} [{estimate['ci95'][0]:.{digits}f}, {estimate['ci95'][1]:.{digits}f}]"


def _speed_lines(table: dict[str, Any], intervals: dict[str, Any]) -> list[str]:
    """The learning-speed table: the area under the evaluation curve and the first step at the threshold."""
    lines = ["Learning speed: the area under the evaluation curve divided by the budget (the mean of the run's "
             "evaluations), and the first evaluation step at or above the threshold over the seeds that reach it.", "",
             "| algorithm | area (mean ± std) | IQM area [95% CI] | P(TEDQN > it), area [95% CI] | threshold reached "
             "| first step: median [min, max] |", "|---|---|---|---|---|---|"]  # fmt: skip
    for algo, row in table.items():
        reach = row.get("reach_step_range")
        first = "—" if reach is None else f"{reach['median']:,.0f} [{reach['min']:,.0f}, {reach['max']:,.0f}]"
        lines.append(
            f"| {algo} | {_fmt(row['area'])} | {_interval(intervals.get('iqm_area', {}).get(algo), 1)} | "
            f"{_interval(intervals.get('probability_of_improvement_area', {}).get(algo), 2)} | "
            f"{reached(row)} | {first} |"
        )
    return [*lines, ""]


def draw_curves(ax: Any, runs: dict[str, list[dict[str, Any]]]) -> None:
    """Each label's evaluation curve on ``ax``: the mean over seeds, and the min–max band."""
    for algo, seeds in runs.items():
        steps = seeds[0]["timesteps"]
        n = min(len(r["scores"]) for r in seeds)
        scores = np.stack([r["scores"][:n] for r in seeds])
        ax.plot(steps[:n], scores.mean(axis=0), label=f"{algo} ({len(seeds)} seeds)")
        ax.fill_between(steps[:n], scores.min(axis=0), scores.max(axis=0), alpha=0.2)


#: the largest |value| a value axis shows on a linear scale; past it (a diverging run), symlog
LINEAR_VALUES_UP_TO = 100.0


def value_scale(axis: Any) -> None:
    """A linear value axis while every value drawn on ``axis`` is within ``LINEAR_VALUES_UP_TO``, otherwise symlog
    (linear within ±10): a diverging run's values lie orders of magnitude above the others', and a linear axis
    would flatten them, while symlog on small values (MinAtar's, within a few units) reads poorly."""
    values = [np.abs(np.asarray(line.get_ydata(), dtype=float)) for line in axis.get_lines()]
    largest = max((float(np.nanmax(v)) for v in values if v.size), default=0.0)
    if largest > LINEAR_VALUES_UP_TO:
        axis.set_yscale("symlog", linthresh=10.0)


def plot(env: str, runs: dict[str, list[dict[str, Any]]], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    files = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_curves(ax, runs)
    ax.set(xlabel="environment steps", ylabel="evaluation return", title=f"{env}: mean, min–max over seeds")
    ax.legend()
    fig.tight_layout()
    files.append(str(out / f"learning_curves_{env.replace('/', '-')}.png"))  # a namespaced id (MinAtar/...) in one name
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    with_q = {a: [r for r in s if "q" in r and len(r["q"]["timesteps"])] for a, s in runs.items()}
    with_q = {a: s for a, s in with_q.items() if s}
    if with_q:
        fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
        for index, (algo, seeds) in enumerate(with_q.items()):
            n = min(len(r["q"]["timesteps"]) for r in seeds)
            steps = seeds[0]["q"]["timesteps"][:n]
            mean = lambda key, seeds=seeds, n=n: np.mean([r["q"][key][:n] for r in seeds], axis=0)  # noqa: E731
            color = f"C{index}"
            left.plot(steps, mean("heldout_q"), color=color, label=algo)
            right.plot(steps, mean("predicted_q"), color=color)
            right.plot(steps, mean("discounted_return"), color=color, linestyle="--")
        left.set(xlabel="environment steps", ylabel="mean max Q", title="held-out states (the paper's Fig. 2b)")
        right.set(xlabel="environment steps", ylabel="value", title="greedy episodes: predicted vs actual, same states")
        for axis in (left, right):
            value_scale(axis)
        left.legend(fontsize=8)  # the arms' colours, the same on the right, whose legend gives the line styles
        styles = [Line2D([], [], color="black"), Line2D([], [], color="black", linestyle="--")]
        right.legend(styles, ["predicted max Q", "actual discounted return"], fontsize=8)
        fig.suptitle(f"{env}: value estimates (mean over seeds)")
        fig.tight_layout()
        files.append(str(out / f"q_values_{env.replace('/', '-')}.png"))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


def print_table(table: dict[str, Any]) -> None:
    print(f"{'algorithm':>10} | {'final score':>16} | {'best policy':>16} | reached | {'TEDQN vs it':>12}")
    for algo, row in table.items():
        imp = row.get("tedqn_improvement_pct")
        print(f"{algo:>10} | {_fmt(row['final']):>16} | {_fmt(row['best']):>16} | {reached(row):>7} | "
              + (f"{imp:+11.1f}%" if imp is not None else f"{'—':>12}"))  # fmt: skip


def make_report(
    out: str | Path,
    reps: int = 2000,
    first_seeds: int | None = None,
    threshold: float | None = None,
    value_bound: float | None = None,
) -> dict[str, Any]:
    """
    Render the report of the finished runs under ``out`` into ``out/report.md``, ``report.json`` and PNGs. With
    ``first_seeds`` N, the report of the grid's first N seeds only (how it read before it grew), into
    ``report_first<N>.md`` / ``.json``, without figures. ``threshold``: the score whose first step is reported
    (default: the env's ``reward_threshold``). ``value_bound``: r_max / (1 − γ), against which each seed's highest
    held-out max Q is counted.
    """
    out = Path(out)
    grid, runs = collect(out, first_seeds)
    if not runs:
        raise ValueError(f"No finished run under {out}")
    env = grid["env"]
    every = [run for seeds in runs.values() for run in seeds]
    grid = {**grid, "code_summary": describe([run.get("code") or {} for run in every]),
            "machine_summary": describe_machines([run.get("machine") for run in every])}  # fmt: skip
    table = summarise(env, runs, threshold)
    intervals = interval_estimates(table, reps=reps)
    figures = plot(env, runs, out) if first_seeds is None else []
    q, engaged = q_summary(runs), engage_summary(runs)
    name = "report" if first_seeds is None else f"report_first{first_seeds}"
    (out / f"{name}.md").write_text(render_markdown(env, grid, table, intervals, figures, q, engaged, value_bound))
    report = {"env": env, "grid": grid, "table": table, "intervals": intervals, "q_values": q,
              "figures": [Path(f).name for f in figures]}  # fmt: skip
    if value_bound is not None:
        report["value_bound"] = value_bound
    if engaged:
        report["engage"] = engaged
    (out / f"{name}.json").write_text(json.dumps(report, indent=2))
    print_table(table)
    print(f"\nreport: {out / f'{name}.md'}")
    return report


def reading(a: str, b: str, final_ci: list[float], area_ci: list[float]) -> str:
    """
    The reading of A against B from P(A > B) on the final score and on the area (95% intervals): better / worse when
    the final score's interval excludes 0.5 (the area's reading said beside it), else faster / slower when the
    area's does, else a tie.
    """

    def side(ci: list[float]) -> int:
        return 1 if ci[0] > 0.5 else -1 if ci[1] < 0.5 else 0

    final, speed = side(final_ci), side(area_ci)
    if final:
        extra = (
            {1: ", and faster", -1: ", but slower", 0: ""}[speed]
            if final > 0
            else {1: ", but faster", -1: ", and slower", 0: ""}[speed]
        )
        return f"{a} {'better' if final > 0 else 'worse'}{extra}"
    return {1: f"{a} faster", -1: f"{a} slower", 0: "tie"}[speed]


def make_pairs(
    out: str | Path, pairs: list[tuple[str, str]], reps: int = 2000, seed: int = 0, first_seeds: int | None = None
) -> dict[str, Any]:
    """
    P(A > B) with its 95% bootstrap interval (rliable's probability of improvement), on the final score and on the
    area under the evaluation curve, for each pair (A, B) of labels of the grid under ``out``, into
    ``out/pairs.md`` and ``pairs.json`` (with ``first_seeds`` N, over the grid's first N seeds only, into
    ``pairs_first<N>.*``). The reading: A better (or worse) when the final score's interval excludes 0.5, else A
    faster (or slower) when the area's does, else a tie.
    """
    out = Path(out)
    grid, runs = collect(out, first_seeds)
    table = summarise(grid["env"], runs)
    for label in {label for pair in pairs for label in pair}:
        if label not in table:
            raise ValueError(f"no finished run of {label!r} under {out}; labels: {', '.join(table)}")
    np.random.seed(seed)
    finals = probabilities_of_improvement(_scores(table, "final"), pairs, reps)
    areas = probabilities_of_improvement(_scores(table, "area"), pairs, reps)
    rows = []
    for (a, b), final, speed in zip(pairs, finals, areas, strict=True):
        rows.append({"a": a, "b": b, "point": final["point"], "ci95": final["ci95"],
                     "area_point": speed["point"], "area_ci95": speed["ci95"],
                     "reading": reading(a, b, final["ci95"], speed["ci95"]),
                     "final_a": table[a]["final"], "final_b": table[b]["final"],
                     "area_a": table[a]["area"], "area_b": table[b]["area"],
                     "seeds_a": table[a]["seeds"], "seeds_b": table[b]["seeds"]})  # fmt: skip
    lines = [f"# {grid['env']}: pairwise comparisons", "",
             f"Seeds {grid['seeds']}; P(A > B): the probability that a run of A ends above a run of B, on the final "
             "score and on the area under the evaluation curve (the mean of its evaluations), each with its 95% "
             f"stratified bootstrap interval ({reps} resamples). Reading: A better (worse) when the final score's "
             "interval lies above (below) 0.5; otherwise A faster (slower) when the area's does; otherwise a tie.", "",
             "| A | B | P(A > B), final [95% CI] | P(A > B), area [95% CI] | final score A | final score B | area A "
             "| area B | seeds (A, B) | reading |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        lines.append(
            f"| {row['a']} | {row['b']} | {row['point']:.2f} [{row['ci95'][0]:.2f}, {row['ci95'][1]:.2f}] | "
            f"{row['area_point']:.2f} [{row['area_ci95'][0]:.2f}, {row['area_ci95'][1]:.2f}] | "
            f"{_fmt(row['final_a'])} | {_fmt(row['final_b'])} | {_fmt(row['area_a'])} | {_fmt(row['area_b'])} | "
            f"{row['seeds_a']}, {row['seeds_b']} | {row['reading']} |"
        )
    name = "pairs" if first_seeds is None else f"pairs_first{first_seeds}"
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    result = {"env": grid["env"], "seeds": grid["seeds"], "pairs": rows}
    (out / f"{name}.json").write_text(json.dumps(result, indent=2))
    print(f"pairs: {out / f'{name}.md'}")
    return result
