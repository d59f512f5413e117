"""
Prioritized replay against SB3's uniform ``ReplayBuffer``, measured in the same process.

    python benchmarks/prioritized_replay.py                       # sample + update, then whole learn() runs
    python benchmarks/prioritized_replay.py --skip-learn --buffer-size 100000

1. ``sample()`` + ``update_priorities()`` of ``PrioritizedReplayBuffer`` against SB3's uniform ``sample()``, both on
   a full buffer of ``--buffer-size`` CartPole-shaped transitions (random priorities), at each ``--batch-sizes``;
   interleaved rounds, the best of ``--repeats`` each. Also printed: the sum tree's own part (find + update), and
   one gather of ``batch`` random leaves, the cost of a single pass over the tree's largest array (a tree of L
   levels reads or writes each of its levels a few times per step).
2. ``learn()`` of TEDQN on CartPole-v1 with this package's setting, with and without ``PrioritizedReplayBuffer``
   (same seed, ``--learn-steps`` env steps, alternated, the best of ``--learn-repeats`` each), and the same with
   a dueling head.

3. The target ensemble's batched call (K = 6, batch 64, [64, 64]) with a dueling head: the hand-batched MLP path
   against ``torch.func.vmap`` over the members (the path taken when the head is not a plain MLP).

Printed: microseconds (or seconds) and the ratios to uniform replay.
"""

import argparse
import time

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_tedqn import TEDQN, PrioritizedReplayBuffer

OBS_SPACE, ACTION_SPACE = spaces.Box(-np.inf, np.inf, (4,), np.float32), spaces.Discrete(2)


def full_buffer(cls: type, size: int, rng: np.random.Generator) -> ReplayBuffer:
    buffer = cls(size, OBS_SPACE, ACTION_SPACE, "cpu")
    buffer.observations[:] = rng.normal(size=buffer.observations.shape)
    buffer.next_observations[:] = rng.normal(size=buffer.next_observations.shape)
    buffer.actions[:] = rng.integers(0, 2, size=buffer.actions.shape)
    buffer.rewards[:] = 1.0
    buffer.full, buffer.pos = True, 0
    if isinstance(buffer, PrioritizedReplayBuffer):
        buffer.tree.update(np.arange(size), rng.random(size) + 0.01)
    return buffer


def per_call(function, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        function()
    return (time.perf_counter() - start) / calls


def sampling(size: int, batch_sizes: list[int], repeats: int, calls: int) -> None:
    rng = np.random.default_rng(0)
    uniform, prioritized = full_buffer(ReplayBuffer, size, rng), full_buffer(PrioritizedReplayBuffer, size, rng)
    tree = prioritized.tree
    for batch in batch_sizes:
        td = rng.random(batch)
        steps = {
            "uniform": lambda batch=batch: uniform.sample(batch),
            "prioritized": lambda batch=batch, td=td: prioritized.update_priorities(prioritized.sample(batch).leaves, td),
            "tree": lambda batch=batch, td=td: tree.update(tree.find(np.random.random_sample(batch) * tree.total()), td),
            # the floor of any tree over these leaves: one read of `batch` random leaves (float64, 8 MB a million)
            "gather": lambda batch=batch: tree.leaves[np.random.randint(0, size, batch)],
        }
        best = dict.fromkeys(steps, np.inf)
        for _ in range(repeats):
            for name, step in steps.items():
                best[name] = min(best[name], per_call(step, calls))
        print(f"buffer {size:,}, batch {batch}: uniform sample {best['uniform'] * 1e6:.1f} us; prioritized sample + "
              f"update {best['prioritized'] * 1e6:.1f} us (ratio {best['prioritized'] / best['uniform']:.2f}); of which the "
              f"sum tree (find + update) {best['tree'] * 1e6:.1f} us; one read of {batch} random leaves "
              f"{best['gather'] * 1e6:.1f} us", flush=True)  # fmt: skip


def learning(steps: int, repeats: int) -> None:
    kwargs = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1_000,
                  target_update_interval=100, train_freq=4, exploration_fraction=0.16, exploration_final_eps=0.04)  # fmt: skip
    cases = {
        "uniform": {},
        "prioritized": dict(replay_buffer_class=PrioritizedReplayBuffer),
        "uniform + dueling": dict(dueling=True),
        "prioritized + dueling": dict(replay_buffer_class=PrioritizedReplayBuffer, dueling=True),
    }
    best = dict.fromkeys(cases, np.inf)
    for _ in range(repeats):
        for name, case in cases.items():
            extra = dict(case)
            dueling = extra.pop("dueling", False)
            model = TEDQN("MlpPolicy", "CartPole-v1", seed=0, policy_kwargs=dict(net_arch=[64, 64], dueling=dueling),
                          **kwargs, **extra)  # fmt: skip
            start = time.perf_counter()
            model.learn(steps)
            best[name] = min(best[name], time.perf_counter() - start)
    for name, seconds in best.items():
        reference = best["uniform + dueling" if name == "prioritized + dueling" else "uniform"]
        print(f"CartPole-v1 learn({steps:,}), {name}: {seconds:.2f} s (ratio {seconds / reference:.2f})", flush=True)


def ensemble_paths(repeats: int, calls: int) -> None:
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=6, buffer_size=100, seed=0,
                  policy_kwargs=dict(net_arch=[64, 64], dueling=True))  # fmt: skip
    ensemble, obs = model.policy.target_ensemble, th.randn(64, 4)
    layers = ensemble._mlp
    best = {"hand-batched": np.inf, "vmap": np.inf}
    for _ in range(repeats):
        for name in best:
            ensemble._mlp = layers if name == "hand-batched" else None
            best[name] = min(best[name], per_call(lambda: ensemble(obs), calls))
    ensemble._mlp = layers
    hand, vmapped = best["hand-batched"], best["vmap"]
    print(f"dueling ensemble K = 6, batch 64: hand-batched {hand * 1e6:.1f} us, vmap {vmapped * 1e6:.1f} us "
          f"(vmap / hand-batched {vmapped / hand:.2f})", flush=True)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--calls", type=int, default=500)
    parser.add_argument("--learn-steps", type=int, default=20_000)
    parser.add_argument("--learn-repeats", type=int, default=2)
    parser.add_argument("--skip-learn", action="store_true")
    args = parser.parse_args()
    th.set_num_threads(1)
    sampling(args.buffer_size, args.batch_sizes, args.repeats, args.calls)
    ensemble_paths(args.repeats, args.calls)
    if not args.skip_learn:
        learning(args.learn_steps, args.learn_repeats)


if __name__ == "__main__":
    main()
