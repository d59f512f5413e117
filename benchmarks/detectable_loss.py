"""
What size of loss a grid of N seeds an arm can detect with the reading rule's interval: how often the 95%
stratified bootstrap interval of P(A > B) (rliable) lies wholly below 0.5 when A's true P(A > B) is p, on one game
and aggregated over five games (each a task, the bootstrap stratified over them). Scores are drawn as
A ~ N(d, 1), B ~ N(0, 1) with d = √2 Φ⁻¹(p), so that P(A > B) = p; 20 simulated grids for each p.

    python -m benchmarks.detectable_loss            # 7 seeds, about 3 minutes
    python -m benchmarks.detectable_loss --seeds 5
    python -m benchmarks.detectable_loss --seeds 5 --tasks 3 6 30 --ps 0.5 0.4 0.35 0.3 0.2   # cells as tasks

By symmetry, the rate at which the interval lies wholly above 0.5 when the true P is 1 - p is the same as the
rate printed for p. A design calculation for a study's page, written before its runs; its figures are rough (20 grids each).
"""

import argparse

import numpy as np
from rliable import library as rly
from rliable import metrics
from scipy.stats import norm


def detection_rate(p: float, seeds: int, tasks: int, sims: int, reps: int, rng: np.random.Generator) -> float:
    d = np.sqrt(2) * norm.ppf(p)
    hits = 0
    for _ in range(sims):
        a, b = rng.normal(d, 1, (seeds, tasks)), rng.normal(0, 1, (seeds, tasks))
        _, interval = rly.get_interval_estimates({"x": (a, b)}, metrics.probability_of_improvement, reps=reps)
        hits += float(np.ravel(interval["x"])[1]) < 0.5
    return hits / sims


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=7)
    parser.add_argument("--sims", type=int, default=20)
    parser.add_argument("--reps", type=int, default=500)
    parser.add_argument("--tasks", type=int, nargs="+", default=[1, 5], help="tasks (games, or cells) aggregated")
    parser.add_argument("--ps", type=float, nargs="+", default=None, help="true P(A > B) values (default: by tasks)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    np.random.seed(0)  # rliable's bootstrap draws from numpy's global stream
    for tasks in args.tasks:
        ps = args.ps or ((0.5, 0.3, 0.2, 0.15, 0.1) if tasks == 1 else (0.5, 0.45, 0.4, 0.35, 0.3))
        for p in ps:
            rate = detection_rate(p, args.seeds, tasks, args.sims, args.reps, rng)
            where = "one task" if tasks == 1 else f"aggregate over {tasks} tasks"
            print(f"{where}, {args.seeds} seeds, true P(A > B) = {p:.2f}: interval wholly below 0.5 in {rate:.0%} of grids",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
