"""
What a sweep of grids will cost, from the run times that committed grids recorded: each finished run's
``status.json`` holds its wall-clock ``seconds`` (measured with the grid's workers running side by side). For
each task, the mean minutes of a run of each arm in the reference grid, times the runs the sweep adds, divided by
the workers.

    python -m benchmarks.sweep_cost                  # the off-tune sweep's tasks, 5 configurations x 5 seeds
    python -m benchmarks.sweep_cost --workers 2 --seeds 5

A design calculation for a study's page, written before its runs. A run's time depends little on its
learning rate or target period (the arithmetic is the same), so the reference grid's times stand for every
configuration; runs that stop early on a non-finite value cost less.
"""

import argparse
import json
import statistics
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
ARMS = ("dqn", "dqn@layer_norm=true", "tedqn@layer_norm=true,target_decay=0.2")
#: task -> (reference grid, new configurations)
TASKS = {
    "CartPole-v1": ("CartPole-v1-adopt-confirm", 5),
    "MountainCar-v0": ("MountainCar-v0-adopt-confirm", 5),
    "Acrobot-v1": ("Acrobot-v1-adopt-confirm", 5),
    "LunarLander-v3": ("LunarLander-v3-adopt-confirm", 5),
    "MinAtar/Breakout-v1": ("MinAtar-Breakout-v1", 2),
    "MinAtar/Asterix-v1": ("MinAtar-Asterix-v1", 2),
}


def run_minutes(grid: Path, arm: str) -> list[float]:
    """The recorded minutes of each finished run of ``arm`` in a committed grid (runs without a time left out)."""
    minutes = []
    for path in sorted((grid / "runs" / arm).glob("seed*/status.json")):
        status = json.loads(path.read_text())
        if status.get("state") == "done" and "seconds" in status:
            minutes.append(status["seconds"] / 60)
    return minutes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    total = 0.0
    print("| task | reference grid | minutes a run (dqn, dqn + LN, recommended; runs timed) | new runs | hours, "
          f"{args.workers} workers |")  # fmt: skip
    print("|---|---|---|---|---|")
    for task, (grid, configurations) in TASKS.items():
        means, counts = [], []
        for arm in ARMS:
            minutes = run_minutes(RESULTS / grid, arm)
            if not minutes:
                raise SystemExit(f"{grid}: no timed run of {arm}")
            means.append(statistics.mean(minutes))
            counts.append(len(minutes))
        hours = configurations * args.seeds * sum(means) / 60 / args.workers
        total += hours
        runs = configurations * args.seeds * len(ARMS)
        times = ", ".join(f"{m:.1f}" for m in means)
        print(f"| {task} | {grid} | {times} ({', '.join(map(str, counts))}) | {runs} | {hours:.1f} |")
    print(f"| all | | | | {total:.1f} |")


if __name__ == "__main__":
    main()
