"""Train TEDQN with the recommended setting (LayerNorm, λ = 0.2) on CartPole-v1, save it, load it back and evaluate it.

python examples/quickstart.py                 # 40k steps, well under a minute on one core of a 2-core VM
python examples/quickstart.py --steps 2000    # a smoke run
python examples/quickstart.py --threads 2     # torch's own default thread count instead of one

One torch thread by default: for networks this small a second thread gains little on a quiet machine and loses a
lot when another job holds a core (benchmarks/example_threads.py measures both).
"""

import argparse
import os
import tempfile

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_tedqn import TEDQN


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=40_000, help="training timesteps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "tedqn_cartpole.zip"), help="where to save")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: best for small MLPs)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    model = TEDQN(
        "MlpPolicy",
        make_vec_env("CartPole-v1", seed=args.seed),
        n_targets=3,  # K: the three most recent target snapshots
        target_decay=0.2,  # λ: recency weights 1, 0.2, 0.04 (the recommended setting; 1.0 is the paper's plain average)
        target_mix={"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3},  # β: the paper's three estimators
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=50_000,
        learning_starts=min(1_000, args.steps // 2),
        target_update_interval=100,
        train_freq=4,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[64, 64], layer_norm=True),  # LayerNorm in the hidden layers (the recommended setting)
        seed=args.seed,
        verbose=0,
    )
    model.learn(args.steps, progress_bar=False)
    model.save(args.out)
    print(f"saved to {args.out}")

    loaded = TEDQN.load(args.out)
    mean, std = evaluate_policy(loaded, make_vec_env("CartPole-v1", seed=args.seed + 100), n_eval_episodes=10)
    print(f"evaluation over 10 episodes: {mean:.1f} ± {std:.1f}")


if __name__ == "__main__":
    main()
