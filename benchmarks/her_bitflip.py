"""
SB3's HER performance check (tests/test_her.py::test_performance_her: BitFlippingEnv, 10 bits, 1,500 steps,
"future" goals, success > 0.9 over the last 50 episodes at seed 0), over several seeds, for SB3's DQN and every
sb3_tedqn class.

    python benchmarks/her_bitflip.py --seeds 0 1 2 3 4
"""

import argparse

import numpy as np
import stable_baselines3 as sb3
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.her import HerReplayBuffer

import sb3_tedqn

CLASSES = ("dqn", "ddqn", "dsn", "edqn", "adqn", "tedqn")
ALGOS = {"sb3_dqn": sb3.DQN, **{name: getattr(sb3_tedqn, name.upper()) for name in CLASSES}}


def success(algo, seed: int, n_bits: int = 10) -> float:
    env = make_vec_env(lambda: BitFlippingEnv(n_bits=n_bits, continuous=False), 2)
    model = algo("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                 replay_buffer_kwargs=dict(n_sampled_goal=5, goal_selection_strategy="future"), learning_rate=2e-3,
                 train_freq=1, gradient_steps=2, learning_starts=20, exploration_final_eps=0.02,
                 target_update_interval=100, seed=seed, batch_size=32, buffer_size=int(1e5), stats_window_size=50)  # fmt: skip
    model.learn(total_timesteps=1500)
    return float(np.mean(model.ep_success_buffer))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    args = parser.parse_args()
    th.set_num_threads(1)
    print(f"{'algorithm':10s} " + " ".join(f"seed {s:<3d}" for s in args.seeds) + "  mean   seeds > 0.9")
    for name in args.algos:
        scores = [success(ALGOS[name], seed) for seed in args.seeds]
        cells = " ".join(f"{score:8.2f}" for score in scores)
        print(f"{name:10s} {cells}  {np.mean(scores):.2f}   {sum(s > 0.9 for s in scores)}/{len(scores)}", flush=True)


if __name__ == "__main__":
    main()
