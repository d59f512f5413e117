"""
The next-action buffer's ``add()`` and ``sample()`` against SB3's ``ReplayBuffer``, in the same process.

    python benchmarks/buffer_ops.py                 # CartPole-shaped rows, n_envs 1 and 8
    python benchmarks/buffer_ops.py --obs-shape 84 84 4 --n-envs 1 --dtype uint8

The same pre-generated transitions (a random walk with episode ends, so the chain bookkeeping does its work) are
added to both buffers, interleaved, best of ``--repeats`` rounds; then the same number of ``sample()`` calls.
Printed: microseconds per call and the ratio to SB3's buffer.
"""

import argparse
import time

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_tedqn.buffers import NextActionReplayBuffer


def transitions(n: int, n_envs: int, shape: tuple[int, ...], dtype: str, seed: int = 0) -> list[tuple]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n_envs, *shape)).astype(dtype)
    rows = []
    for _ in range(n):
        next_obs = rng.normal(size=(n_envs, *shape)).astype(dtype)
        done = rng.random(n_envs) < 0.02
        action = rng.integers(0, 2, size=(n_envs,))
        rows.append((obs, next_obs, action, rng.normal(size=n_envs).astype(np.float32), done, [{} for _ in range(n_envs)]))
        obs = next_obs  # the next row starts where this one ended (as SB3's rollout stores them)
    return rows


def time_adds(buffer: ReplayBuffer, rows: list[tuple]) -> float:
    start = time.perf_counter()
    for row in rows:
        buffer.add(*row)
    return (time.perf_counter() - start) / len(rows)


def time_samples(buffer: ReplayBuffer, calls: int, batch_size: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        buffer.sample(batch_size)
    return (time.perf_counter() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--obs-shape", type=int, nargs="+", default=[4])
    parser.add_argument("--dtype", default="float32")
    parser.add_argument("--n-envs", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--adds", type=int, default=20_000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    shape = tuple(args.obs_shape)
    low, high = (0, 255) if args.dtype == "uint8" else (-np.inf, np.inf)
    observation_space = spaces.Box(low, high, shape, dtype=args.dtype)
    action_space = spaces.Discrete(2)
    for n_envs in args.n_envs:
        rows = transitions(args.adds, n_envs, shape, args.dtype)
        best = {"sb3": [np.inf, np.inf], "next-action": [np.inf, np.inf]}
        for _ in range(args.repeats):
            for name, cls in (("sb3", ReplayBuffer), ("next-action", NextActionReplayBuffer)):
                buffer = cls(args.adds * n_envs // 2, observation_space, action_space, "cpu", n_envs=n_envs)
                best[name][0] = min(best[name][0], time_adds(buffer, rows))
                np.random.seed(0)
                best[name][1] = min(best[name][1], time_samples(buffer, 2_000, args.batch_size))
        (sb3_add, sb3_sample), (add, sample) = best["sb3"], best["next-action"]
        print(f"n_envs {n_envs}, obs {shape} {args.dtype}: add {add * 1e6:.2f} us vs SB3 {sb3_add * 1e6:.2f} us "
              f"(ratio {add / sb3_add:.2f}); sample({args.batch_size}) {sample * 1e6:.1f} us vs SB3 "
              f"{sb3_sample * 1e6:.1f} us (ratio {sample / sb3_sample:.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
