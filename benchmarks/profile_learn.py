"""
Where a whole ``learn()`` spends its time: cProfile of SB3's DQN, ``sb3_tedqn.DQN`` and TEDQN (K = 3) on the
package's CartPole-v1 entry, the cumulative time of the parts of a run side by side.

    python -m benchmarks.profile_learn                  # writes benchmarks/results/profile_learn.txt
    python -m benchmarks.profile_learn --timesteps 2000 --out /tmp/profile.txt   # a smoke run

Single-threaded torch. cProfile adds a cost to every Python call, so the absolute times are inflated (more for
the variant with more Python calls); read the shares and the differences between the columns, and take the
speed itself from ``python -m benchmarks.learn_ratio``.
"""

import argparse
import cProfile
import os
import pstats
from typing import Any

import torch as th

from benchmarks.learn_ratio import builders
from sb3_tedqn.compare.provenance import code_version, machine

#: (label, where the function is defined, its name): a part's time is the largest cumulative time among its
#: definitions (a wrapper's includes the function it wraps)
PARTS = (
    ("collect_rollouts", "off_policy_algorithm.py", "collect_rollouts"),
    ("collect_rollouts", "rollout.py", "collect_rollouts"),
    ("  action selection (_sample_action)", "off_policy_algorithm.py", "_sample_action"),
    ("  action selection (_sample_action)", "rollout.py", "_sample_action"),
    ("  env step (VecEnv.step)", "base_vec_env.py", "step"),
    ("  _store_transition", "off_policy_algorithm.py", "_store_transition"),
    ("  _store_transition", "rollout.py", "_store_transition"),
    ("  replay buffer add()", "buffers.py", "add"),
    ("  _on_step", "dqn.py", "_on_step"),
    ("train", "dqn.py", "train"),
    ("train", "tedqn.py", "train"),
    ("  replay buffer sample()", "buffers.py", "sample"),
    ("  backward", "_tensor.py", "backward"),
    ("  clip_grad_norm_", "clip_grad.py", "clip_grad_norm_"),
    ("  clip_grad_norm_", "lean.py", "clip_grad_norm"),
    ("  Adam step", "adam.py", "step"),
    ("  optimizer step", "lean.py", "foreach_step"),
    ("  logger.record", "logger.py", "record"),
)


def profile(make: Any, timesteps: int) -> tuple[float, dict[str, float]]:
    model = make()
    profiler = cProfile.Profile()
    profiler.enable()
    model.learn(timesteps)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    parts: dict[str, float] = {}
    total = 0.0
    for (filename, _, name), (_, _, _, cumulative, _) in stats.items():
        if name == "learn" and filename.endswith(("off_policy_algorithm.py", "dqn.py", "tedqn.py")):
            total = max(total, cumulative)
        for label, where, function in PARTS:
            if name == function and filename.endswith(os.sep + where):
                parts[label] = max(parts.get(label, 0.0), cumulative)
    return total, parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "profile_learn.txt"))
    args = parser.parse_args()
    th.set_num_threads(1)
    made = builders("CartPole-v1", prioritized=False)
    columns = {name: profile(make, args.timesteps) for name, make in made.items()}
    labels = list(dict.fromkeys(label for label, _, _ in PARTS))
    lines = [
        f"cProfile of learn({args.timesteps:,}), CartPole-v1, the package's entry; cumulative seconds",
        f"machine: {machine()}; code: {code_version()}",
        "",
        "| part | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
        "| whole learn() | " + " | ".join(f"{total:.2f}" for total, _ in columns.values()) + " |",
    ]
    for label in labels:
        cells = [f"{parts[label]:.2f}" if label in parts else "-" for _, parts in columns.values()]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    with open(args.out, "w") as f:
        f.write(text)
    print(text + f"wrote {args.out}")


if __name__ == "__main__":
    main()
