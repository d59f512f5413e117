"""Run a small TEDQN vs DQN / DDQN / DSN grid on CartPole-v1 from Python and print its report.

python examples/compare_cartpole.py                    # 3 seeds x 15k steps x 4 algorithms, a few minutes
python examples/compare_cartpole.py --steps 2000 --seeds 1
"""

import argparse

from sb3_tedqn.compare import GridSpec, run_grid
from sb3_tedqn.compare.report import make_report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default="runs/example_cartpole")
    args = parser.parse_args()

    grid = GridSpec(
        env="CartPole-v1",
        algos=("dqn", "ddqn", "dsn", "tedqn"),
        seeds=tuple(range(args.seeds)),
        n_timesteps=args.steps,
        eval_freq=max(500, args.steps // 10),
        eval_episodes=5,
        q_eval_freq=max(500, args.steps // 10),
    )
    statuses = run_grid(grid, args.out, workers=2, interval=15)
    print(f"{sum(s['state'] == 'done' for s in statuses)} of {len(statuses)} runs finished")
    make_report(args.out, reps=1000)


if __name__ == "__main__":
    main()
