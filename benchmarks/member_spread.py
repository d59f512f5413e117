"""
Do the K target snapshots differ? TEDQN's logged train/member_spread under RL Zoo's tuned CartPole-v1 DQN
setting (target update every 10 steps, training every 256) and under this package's CartPole-v1 entry.

    python benchmarks/member_spread.py [--steps 20000]

Under the zoo's setting the snapshots pushed between two training bursts are copies of one network, so the
spread at the bootstrap action is exactly 0 and TEDQN is DQN; the package's entry pushes one every 25
gradient steps.
"""

import argparse
import csv
import tempfile

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN

SHARED = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1_000, gamma=0.99,
              exploration_fraction=0.16, exploration_final_eps=0.04, seed=0, n_targets=3)  # fmt: skip
SETTINGS = {
    "RL Zoo tuned DQN (target every 10, train_freq 256, gradient_steps 128, [256, 256])": dict(
        target_update_interval=10, train_freq=256, gradient_steps=128, policy_kwargs=dict(net_arch=[256, 256])
    ),
    "sb3-tedqn entry (target every 100, train_freq 4, gradient_steps 1, [64, 64])": dict(
        target_update_interval=100, train_freq=4, gradient_steps=1, policy_kwargs=dict(net_arch=[64, 64])
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    for name, setting in SETTINGS.items():
        folder = tempfile.mkdtemp()
        model = TEDQN("MlpPolicy", "CartPole-v1", **SHARED, **setting)
        model.set_logger(configure(folder, ["csv"]))
        model.learn(args.steps, log_interval=1)
        with open(f"{folder}/progress.csv") as file:
            spreads = [float(row["train/member_spread"]) for row in csv.DictReader(file) if row.get("train/member_spread")]
        print(
            f"{name}: train/member_spread mean {np.mean(spreads):.4g}, max {np.max(spreads):.4g} over {len(spreads)} records"
        )


if __name__ == "__main__":
    main()
