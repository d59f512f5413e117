"""
Whole ``learn()`` runs of this package's classes against ``stable_baselines3.DQN``, in one process, interleaved.

    python -m benchmarks.learn_ratio                    # writes benchmarks/results/learn_ratio.json
    python -m benchmarks.learn_ratio --timesteps 2000 --rounds 1 --out /tmp/smoke.json   # a smoke run

Settings: the package's CartPole-v1 entry ([64, 64], batch 64) and Acrobot-v1's ([256, 256], batch 128, RL
Zoo's tuned values, one gradient step per env step) from ``hyperparams/tedqn.yml``, for 20,000 and 5,000 env steps
(``--timesteps`` sets one budget for both).
Variants in each: ``sb3_dqn`` (``stable_baselines3.DQN``), ``dqn`` (``sb3_tedqn.DQN``, K = 1, the same
computation bit for bit), ``tedqn_k3`` (TEDQN, the entry's ensemble), and on CartPole-v1 ``tedqn_k3_per``
(the same with ``PrioritizedReplayBuffer``, whose ratio is also given to ``tedqn_k3``). Then the next-action
buffer's ``add()`` against SB3's ``ReplayBuffer.add()`` (CartPole-shaped rows, one env).

Single-threaded torch; rounds alternate the order of the variants, so machine noise hits all of them. A
variant's time is its best over ``--rounds`` rounds, and its ratio is best / SB3 DQN's best (the paired median
ratio over rounds is written beside it). Take it on a quiet machine: pause training processes first.
"""

import argparse
import json
import os
import platform
import statistics
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.buffers import ReplayBuffer

from benchmarks.buffer_ops import time_adds, transitions
from benchmarks.train_step import interleaved_walls
from sb3_tedqn import DQN, TEDQN, PrioritizedReplayBuffer
from sb3_tedqn.buffers import NextActionReplayBuffer
from sb3_tedqn.compare.provenance import code_version, machine
from sb3_tedqn.zoo import hyperparams_file

ENSEMBLE_KEYS = ("n_targets", "target_decay", "target_mix")
BUDGETS = {"CartPole-v1": 20_000, "Acrobot-v1": 5_000}


def zoo_entry(env_id: str) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """(policy, DQN's arguments, the ensemble's arguments) of the env's entry in the package's tedqn.yml."""
    entry = dict(yaml.safe_load(hyperparams_file("tedqn").read_text())[env_id])
    entry.pop("n_timesteps")
    policy = entry.pop("policy")
    entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # the package's own file
    return policy, entry, {key: entry.pop(key) for key in ENSEMBLE_KEYS}


def builders(env_id: str, prioritized: bool) -> dict[str, Callable[[], Any]]:
    policy, dqn_args, ensemble = zoo_entry(env_id)
    made: dict[str, Callable[[], Any]] = {
        "sb3_dqn": lambda: SB3DQN(policy, env_id, seed=0, **dqn_args),
        "dqn": lambda: DQN(policy, env_id, seed=0, **dqn_args),
        "tedqn_k3": lambda: TEDQN(policy, env_id, seed=0, **ensemble, **dqn_args),
    }
    if prioritized:
        made["tedqn_k3_per"] = lambda: TEDQN(
            policy, env_id, seed=0, replay_buffer_class=PrioritizedReplayBuffer, **ensemble, **dqn_args
        )
    return made


def time_learn(made: dict[str, Callable[[], Any]], timesteps: int, rounds: int) -> dict[str, dict[str, Any]]:
    walls = interleaved_walls(made, timesteps, rounds, verbose=True)
    base = walls["sb3_dqn"]
    return {
        name: {
            "walls_s": w,
            "best_s": min(w),
            "ratio_to_sb3_dqn": min(w) / min(base),
            "paired_median_ratio": statistics.median(v / b for v, b in zip(w, base, strict=True)),
        }
        for name, w in walls.items()
    }


def time_buffer_add(rounds: int, adds: int = 20_000) -> dict[str, float]:
    rows = transitions(adds, 1, (4,), "float32")
    space, actions = spaces.Box(-np.inf, np.inf, (4,), dtype=np.float32), spaces.Discrete(2)
    best = {"sb3": np.inf, "next_action": np.inf}
    for _ in range(rounds):
        for name, cls in (("sb3", ReplayBuffer), ("next_action", NextActionReplayBuffer)):
            best[name] = min(best[name], time_adds(cls(adds, space, actions, "cpu"), rows))
    return {
        "sb3_us": best["sb3"] * 1e6,
        "next_action_us": best["next_action"] * 1e6,
        "ratio": best["next_action"] / best["sb3"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--timesteps", type=int, default=None, help="default: CartPole-v1 20,000, Acrobot-v1 5,000")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "learn_ratio.json"))
    args = parser.parse_args()
    th.set_num_threads(1)
    results: dict[str, Any] = {
        "machine": {**machine(), "platform": platform.platform(), "cpus": os.cpu_count(), "torch_threads": 1},
        "code": code_version(),
        "args": {"envs": args.envs, "rounds": args.rounds},
        "learn": {},
    }  # fmt: skip
    for env_id in args.envs:
        timesteps = args.timesteps or BUDGETS.get(env_id, 20_000)
        print(f"{env_id}, learn({timesteps}), best of {args.rounds}:", flush=True)
        runs = time_learn(builders(env_id, prioritized=env_id == "CartPole-v1"), timesteps, args.rounds)
        runs = {"timesteps": timesteps, "variants": runs}
        variants = runs["variants"]
        if "tedqn_k3_per" in variants:
            variants["tedqn_k3_per"]["ratio_to_uniform"] = variants["tedqn_k3_per"]["best_s"] / variants["tedqn_k3"]["best_s"]
        results["learn"][env_id] = runs
        for name, run in variants.items():
            print(f"  {name}: best {run['best_s']:.2f} s, {run['ratio_to_sb3_dqn']:.3f}x SB3's DQN", flush=True)
    results["buffer_add"] = time_buffer_add(args.rounds)
    print(f"next-action add(): {results['buffer_add']['ratio']:.2f}x SB3's add()")
    with open(args.out, "w") as f:
        json.dump(results, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
