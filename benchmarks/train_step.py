"""
Cost of TEDQN against stable_baselines3.DQN, measured in one process with the variants interleaved.

    python benchmarks/train_step.py                       # full run, writes benchmarks/results/train_step.json
    python benchmarks/train_step.py --quick               # a short smoke run

Measures, with single-threaded torch:
1. time per gradient step (``model.train``) of SB3's DQN and of TEDQN for K in {1, 3, 6, 10}, Q-networks [64, 64]
   and [256, 256], on the same replay data (CartPole-v1 transitions), every variant with K distinct snapshots:
   ``tedqn_k<K>`` with the default blend (dqn + sarsa + ddqn), ``ensemble_k<K>_dqn`` with the max estimator only
   (the ensemble's own cost), ``tedqn_k1_dqn`` the K = 1 DQN case;
2. wall time and steps per second of a full ``learn()`` on CartPole-v1 with this package's zoo hyperparameters;
3. the memory held by the target snapshots.
``tedqn_k6_compiled`` is K = 6 with ``compile_train_step=True`` (its learn() wall time includes the compilation).
Prints the ratios to SB3's DQN and writes them as JSON. Rounds alternate the variants so machine noise hits all;
a ratio is the median over rounds of (variant time / SB3 DQN time in the same round), a paired statistic that a
slow round does not move (the ratio of the medians is written beside it).
"""

import argparse
import copy
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
import yaml
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN
from sb3_tedqn.zoo import hyperparams_file

MIX = {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3}


def zoo_cartpole() -> dict[str, Any]:
    entry = dict(yaml.safe_load(hyperparams_file("tedqn").read_text())["CartPole-v1"])
    for key in ("n_timesteps", "policy", "n_targets", "target_decay", "target_mix"):
        entry.pop(key)
    entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # our own file
    return entry


def make_variants(net_arch: list[int], ks: list[int], device: str = "cpu", compiled_ks: list[int] = ()) -> dict[str, Any]:
    common = dict(
        learning_starts=0, buffer_size=20_000, batch_size=64, policy_kwargs=dict(net_arch=net_arch), seed=0, device=device
    )
    variants: dict[str, Any] = {"sb3_dqn": SB3DQN("MlpPolicy", "CartPole-v1", **common)}
    variants["tedqn_k1_dqn"] = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, target_mix={"dqn": 1.0}, **common)
    for k in ks:
        variants[f"tedqn_k{k}"] = TEDQN("MlpPolicy", "CartPole-v1", n_targets=k, target_mix=MIX, **common)
        if k > 1:  # the ensemble alone (max estimator, as Averaged-DQN): separates its cost from the blend's
            variants[f"ensemble_k{k}_dqn"] = TEDQN("MlpPolicy", "CartPole-v1", n_targets=k, target_mix={"dqn": 1.0}, **common)
    for k in compiled_ks:  # the optional compiled train step (compile_train_step=True)
        variants[f"tedqn_k{k}_compiled"] = TEDQN(
            "MlpPolicy", "CartPole-v1", n_targets=k, target_mix=MIX, compile_train_step=True, **common
        )
    return variants


def fill_buffers(variants: dict[str, Any], n: int) -> None:
    """The same CartPole transitions in every buffer (random actions), and K distinct snapshots."""
    donor = TEDQN("MlpPolicy", "CartPole-v1", learning_starts=n, buffer_size=n + 1, target_mix=MIX, seed=0)
    donor.learn(n)
    source = donor.replay_buffer
    for model in variants.values():
        buffer = model.replay_buffer
        for field in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
            getattr(buffer, field)[:n] = getattr(source, field)[:n]
        if hasattr(buffer, "next_actions"):
            buffer.next_actions[:n] = source.next_actions[:n]
            buffer.next_action_valid[:n] = source.next_action_valid[:n]
        buffer.pos, buffer.full = n, False
        if isinstance(model, TEDQN) and model.n_targets > 1:  # K distinct snapshots (K = 1: the target network)
            for _ in range(model.n_targets):
                net = copy.deepcopy(model.q_net)
                with th.no_grad():
                    for p in net.parameters():
                        p.add_(0.01 * th.randn_like(p))
                model.policy.target_ensemble.push(net)
        model._current_progress_remaining = 0.5
        model.set_logger(configure(None, []))  # records, writes nothing
        model.exploration_rate = 0.05


def snapshot_bytes(model: Any) -> int:
    target = sum(t.numel() * t.element_size() for t in model.q_net_target.state_dict().values())
    if isinstance(model, TEDQN):  # the stacked copies the ensemble holds (none with K = 1)
        target += sum(t.numel() * t.element_size() for t in model.policy.target_ensemble.buffers())
    return target


def time_train_steps(variants: dict[str, Any], rounds: int, steps: int) -> dict[str, dict[str, float]]:
    """
    Per variant: the median time per step, the median over rounds of its ratio to SB3's DQN in the same round
    (paired: a slow round slows both), and the ratio of the medians.
    """
    samples: dict[str, list[float]] = {name: [] for name in variants}
    first_call: dict[str, float] = {}
    for name, model in variants.items():  # warm up (and compile, for the compiled variants)
        start = time.perf_counter()
        model.train(gradient_steps=20, batch_size=64)
        first_call[name] = time.perf_counter() - start
    for r in range(rounds):
        names = list(variants) if r % 2 == 0 else list(reversed(variants))
        for name in names:
            np.random.seed(r)  # the same batches for every variant in a round
            start = time.perf_counter()
            variants[name].train(gradient_steps=steps, batch_size=64)
            samples[name].append((time.perf_counter() - start) / steps)
    base = samples["sb3_dqn"]
    return {
        name: {
            "us_per_step": statistics.median(values) * 1e6,
            "ratio_to_sb3_dqn": statistics.median(v / b for v, b in zip(values, base, strict=True)),
            "ratio_of_medians": statistics.median(values) / statistics.median(base),
            "first_call_s": first_call[name],  # 20 steps, with the compilation for the compiled variants
        }
        for name, values in samples.items()
    }


def interleaved_walls(
    builders: dict[str, Callable[[], Any]], timesteps: int, rounds: int, verbose: bool = False
) -> dict[str, list[float]]:
    """Each variant's ``learn(timesteps)`` wall times over ``rounds``, the order of the variants alternating."""
    walls: dict[str, list[float]] = {name: [] for name in builders}
    for r in range(rounds):
        for name in list(builders) if r % 2 == 0 else list(reversed(builders)):
            model = builders[name]()
            start = time.perf_counter()
            model.learn(timesteps)
            walls[name].append(time.perf_counter() - start)
            if verbose:
                print(f"  round {r + 1} {name}: {walls[name][-1]:.2f} s", flush=True)
    return walls


def time_learn(
    ks: list[int], timesteps: int, rounds: int, device: str = "cpu", compiled_ks: list[int] = (), **overrides: Any
) -> dict[str, dict[str, float]]:
    hyper = {**zoo_cartpole(), "device": device, **overrides}
    builders = {"sb3_dqn": lambda: SB3DQN("MlpPolicy", "CartPole-v1", seed=0, **hyper)}
    builders["tedqn_k1_dqn"] = lambda: TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, target_mix={"dqn": 1.0}, seed=0, **hyper)
    for k in ks:
        builders[f"tedqn_k{k}"] = lambda k=k: TEDQN("MlpPolicy", "CartPole-v1", n_targets=k, target_mix=MIX, seed=0, **hyper)
    for k in compiled_ks:  # the wall time includes the compilation
        builders[f"tedqn_k{k}_compiled"] = lambda k=k: TEDQN(
            "MlpPolicy", "CartPole-v1", n_targets=k, target_mix=MIX, compile_train_step=True, seed=0, **hyper
        )
    walls = interleaved_walls(builders, timesteps, rounds)
    base = walls["sb3_dqn"]
    return {
        n: {
            "wall_s": statistics.median(w),
            "steps_per_s": timesteps / statistics.median(w),
            "ratio_to_sb3_dqn": statistics.median(v / b for v, b in zip(w, base, strict=True)),
        }
        for n, w in walls.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="few rounds, small budgets")
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 3, 6, 10])
    parser.add_argument("--learn-ks", type=int, nargs="+", default=[1, 6])
    parser.add_argument("--compiled-ks", type=int, nargs="*", default=[6], help="K of the compile_train_step variants")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per timed call")
    parser.add_argument("--learn-timesteps", type=int, default=20_000)
    parser.add_argument("--learn-rounds", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--learn-only", action="store_true", help="only the whole learn() comparison")
    parser.add_argument("--learn-target-update", type=int, default=None,
                        help="target_update_interval of the learn() runs (default: the package entry's 100)")  # fmt: skip
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "train_step.json"))
    args = parser.parse_args()
    if args.quick:
        args.rounds, args.steps, args.learn_timesteps, args.learn_rounds = 3, 30, 3_000, 1
    th.set_num_threads(1)
    result: dict[str, Any] = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                    "torch": th.__version__, "torch_threads": th.get_num_threads(), "device": args.device},
        "args": vars(args), "train_step": {}, "memory": {},
    }  # fmt: skip
    for net_arch in [] if args.learn_only else ([64, 64], [256, 256]):
        variants = make_variants(net_arch, args.ks, args.device, args.compiled_ks)
        fill_buffers(variants, 5_000)
        key = "x".join(map(str, net_arch))
        result["train_step"][key] = time_train_steps(variants, args.rounds, args.steps)
        base_bytes = snapshot_bytes(variants["sb3_dqn"])
        result["memory"][key] = {
            n: {"snapshot_bytes": snapshot_bytes(m), "ratio_to_sb3_dqn": snapshot_bytes(m) / base_bytes}
            for n, m in variants.items()
        }
        print(f"\ngradient step, net_arch {net_arch} (median of {args.rounds} rounds x {args.steps} steps)")
        for name, row in result["train_step"][key].items():
            mem = result["memory"][key][name]
            step = f"{row['us_per_step']:8.1f} us  x{row['ratio_to_sb3_dqn']:.3f} (of medians x{row['ratio_of_medians']:.3f})"
            step += f"  first call {row['first_call_s']:5.1f} s"
            print(f"  {name:16s} {step}   snapshots {mem['snapshot_bytes'] / 1024:8.1f} KiB  x{mem['ratio_to_sb3_dqn']:.1f}")
    overrides = {} if args.learn_target_update is None else {"target_update_interval": args.learn_target_update}
    learn = time_learn(args.learn_ks, args.learn_timesteps, args.learn_rounds, args.device, args.compiled_ks, **overrides)
    result["learn"] = learn
    print(f"\nlearn({args.learn_timesteps}) on CartPole-v1, zoo hyperparameters {overrides} (median of {args.learn_rounds})")
    for name, row in learn.items():
        print(f"  {name:16s} {row['wall_s']:7.2f} s  {row['steps_per_s']:7.0f} steps/s  x{row['ratio_to_sb3_dqn']:.3f}")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as file:
        json.dump(result, file, indent=2)
    print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
