"""
What the non-finite guard (``check_finite=True``, the default) costs: whole CartPole-v1 runs with it on and off.

    python benchmarks/finite_guard.py                 # 3 rounds of learn(20_000), TEDQN K = 3 and DQN
    python benchmarks/finite_guard.py --rounds 5 --timesteps 50000
    python benchmarks/finite_guard.py --ops           # the guard's own operations, against SB3's steps

Each run is ``learn()`` with the package's CartPole-v1 entry in this process, single-threaded torch, seed 0,
no evaluation. In each round every algorithm runs with the guard on and off, in alternating order; the ratio
is the median over rounds of (time with the guard / time without) within the same round. SB3's DQN is timed in
each round too, as the reference the other benchmarks use. The guard reads the loss (already read for the log),
the gradient norm that clipping returns, and one float64 sum of each env step's reward and observation.
"""

import argparse
import json
import statistics
import time

import torch as th
import yaml
from stable_baselines3 import DQN as SB3DQN

from sb3_tedqn import DQN, TEDQN
from sb3_tedqn.zoo import hyperparams_file


def entry() -> dict:
    with open(hyperparams_file("tedqn")) as file:
        values = dict(yaml.safe_load(file)["CartPole-v1"])
    values.pop("n_timesteps")
    values["policy_kwargs"] = eval(values["policy_kwargs"])
    return values


def timed(make, timesteps: int) -> float:
    model = make()
    start = time.perf_counter()
    model.learn(timesteps)
    return time.perf_counter() - start


def guard_ops(repeats: int) -> None:
    """
    The guard's own work, timed apart (robust on a loaded machine): per gradient step ``math.isfinite`` of the
    loss and the gradient norm's ``.item()`` (the clipping returns it anyway), per env step a float64 sum of the
    reward and of the observation; each against SB3's DQN gradient step and env step, timed in the same process.
    """
    import math
    import timeit

    import numpy as np

    plain = {k: v for k, v in entry().items() if k not in ("n_targets", "target_decay", "target_mix", "policy")}
    model = SB3DQN("MlpPolicy", "CartPole-v1", seed=0, **plain)
    model.learn(2_000)  # a filled buffer, past learning_starts
    step = lambda: model.train(gradient_steps=50, batch_size=model.batch_size)  # noqa: E731
    train = min(timeit.repeat(step, number=1, repeat=repeats)) / 50
    env = model.get_env()
    obs = env.reset()

    def env_step() -> None:
        nonlocal obs
        action, _ = model.predict(obs)
        obs, _, _, _ = env.step(action)

    rollout = min(timeit.repeat(env_step, number=200, repeat=repeats)) / 200
    loss, norm = th.tensor(0.5), th.tensor(3.0)
    reward, observation = np.ones(1, dtype=np.float32), np.ones((1, 4), dtype=np.float32)
    n = 20_000
    checks = lambda: (math.isfinite(loss.item()), math.isfinite(norm.item()))  # noqa: E731
    per_gradient = min(timeit.repeat(checks, number=n, repeat=repeats)) / n
    per_gradient -= min(timeit.repeat(lambda: loss.item(), number=n, repeat=repeats)) / n  # read for the log anyway
    sums = lambda: (math.isfinite(reward.sum(dtype=np.float64)), math.isfinite(observation.sum(dtype=np.float64)))  # noqa: E731
    per_env = min(timeit.repeat(sums, number=n, repeat=repeats)) / n  # what sb3_tedqn.finite.check_env_output does
    print(f"SB3 DQN gradient step {train * 1e6:.1f} us; the guard adds {per_gradient * 1e6:.2f} us "
          f"({per_gradient / train:.2%})")  # fmt: skip
    print(f"SB3 DQN env step (predict + step) {rollout * 1e6:.1f} us; the guard adds {per_env * 1e6:.2f} us "
          f"({per_env / rollout:.2%})")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--ops", action="store_true", help="time the guard's own operations apart (robust to load)")
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.ops:
        guard_ops(max(args.rounds, 3))
        return
    base = entry()
    ensemble = {k: base[k] for k in ("n_targets", "target_decay", "target_mix")}
    plain = {k: v for k, v in base.items() if k not in ensemble and k != "policy"}
    variants = {
        "tedqn_guard": lambda: TEDQN("MlpPolicy", "CartPole-v1", seed=0, **plain, **ensemble),
        "tedqn_no_guard": lambda: TEDQN("MlpPolicy", "CartPole-v1", seed=0, check_finite=False, **plain, **ensemble),
        "dqn_guard": lambda: DQN("MlpPolicy", "CartPole-v1", seed=0, **plain),
        "dqn_no_guard": lambda: DQN("MlpPolicy", "CartPole-v1", seed=0, check_finite=False, **plain),
        "sb3_dqn": lambda: SB3DQN("MlpPolicy", "CartPole-v1", seed=0, **plain),
    }
    times: dict[str, list[float]] = {name: [] for name in variants}
    for round_ in range(args.rounds):
        order = list(variants) if round_ % 2 == 0 else list(reversed(variants))
        for name in order:
            times[name].append(timed(variants[name], args.timesteps))
        print(f"round {round_ + 1}: " + ", ".join(f"{n} {times[n][-1]:.1f} s" for n in variants), flush=True)
    ratios = {
        algo: statistics.median(g / n for g, n in zip(times[f"{algo}_guard"], times[f"{algo}_no_guard"], strict=True))
        for algo in ("tedqn", "dqn")
    }
    vs_sb3 = statistics.median(d / s for d, s in zip(times["dqn_guard"], times["sb3_dqn"], strict=True))
    for algo, ratio in ratios.items():
        print(f"{algo}: guard on / off, median over {args.rounds} rounds: {ratio:.3f}")
    print(f"dqn (guard on) / SB3's DQN: {vs_sb3:.3f}")
    print(json.dumps({"timesteps": args.timesteps, "rounds": args.rounds, "seconds": times, "guard_ratio": ratios,
                      "dqn_guard_vs_sb3": vs_sb3}))  # fmt: skip


if __name__ == "__main__":
    main()
