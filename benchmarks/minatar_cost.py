"""
What a MinAtar run costs at the study's budget (the ``minatar-1m/minatar`` entries: 1M frames, a gradient step every
4 frames), for the study's three arms against ``stable_baselines3.DQN`` measured in the same process.

    python -m benchmarks.minatar_cost                       # writes benchmarks/results/minatar_cost.json
    python -m benchmarks.minatar_cost --rounds 1 --grad-steps 50 --env-steps 200 --out /tmp/smoke.json   # a smoke run

Arms: ``sb3_dqn`` (``stable_baselines3.DQN``, the reference), ``dqn`` (this package's DQN, the same computation bit
for bit), ``dqn_ln`` (DQN + LayerNorm) and ``recommended`` (TEDQN + LayerNorm, λ = 0.2), all with the entry's
network (``MinAtarCNN``, ``net_arch=[128]``) and centered RMSprop, on ``MinAtar/Breakout-v1``, torch on one thread.
For each arm:

- **env step + action**: ``learn()`` with no gradient step (``gradient_steps=0``) and ε = 0, so every step takes
  the greedy action of the Q-network, then steps the env and stores the transition: the acting side of the loop;
- **gradient step**: ``model.train()`` on a replay buffer filled by the acting side, batch 32;
- **a whole run**, estimated: 1M × (env step + action) + 250,000 × (gradient step), evaluation aside.

Rounds alternate the order of the arms, so machine noise hits all of them; a time is the best over ``--rounds``,
and each ratio is to SB3's DQN's best. Take it on a quiet machine: pause training processes first.
"""

import argparse
import json
import os
import platform
import time
from typing import Any

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3 import DQN as SB3DQN

from sb3_tedqn import DQN, TEDQN
from sb3_tedqn.compare.provenance import code_version, machine
from sb3_tedqn.minatar import MinAtarCNN, register_minatar_envs
from sb3_tedqn.zoo import hyperparams_file

ENV_ID = "MinAtar/Breakout-v1"
ENTRY = "minatar-1m/minatar"
ENSEMBLE_KEYS = ("n_targets", "target_decay", "target_mix")
ARMS = ("sb3_dqn", "dqn", "dqn_ln", "recommended")


def entry(algo: str) -> tuple[int, int, dict[str, Any]]:
    """(frames, frames per gradient step, the SB3 arguments) of the study's entry in the package's ``algo``.yml."""
    values = dict(yaml.safe_load(hyperparams_file(algo).read_text())[ENTRY])
    frames, policy = int(values.pop("n_timesteps")), values.pop("policy")
    assert policy == "CnnPolicy"
    policy_kwargs = eval(values.pop("policy_kwargs"), {"MinAtarCNN": MinAtarCNN, "th": th})  # the package's own file
    if values.pop("layer_norm", False):
        policy_kwargs["layer_norm"] = True
    steps = values.pop("exploration_steps")
    values["exploration_fraction"] = steps / frames  # what the zoo path makes of exploration_steps
    return frames, int(values["train_freq"]), {**values, "policy_kwargs": policy_kwargs}


def make(arm: str, **overrides: Any) -> Any:
    algo = {"sb3_dqn": "sb3_dqn", "dqn": "dqn", "dqn_ln": "dqn", "recommended": "tedqn"}[arm]
    _, _, kwargs = entry(algo)
    if arm == "dqn_ln":
        kwargs["policy_kwargs"]["layer_norm"] = True
    if arm == "recommended":
        kwargs["policy_kwargs"]["layer_norm"] = True
        kwargs["target_decay"] = 0.2
    cls = {"sb3_dqn": SB3DQN, "dqn": DQN, "dqn_ln": DQN, "recommended": TEDQN}[arm]
    return cls("CnnPolicy", gym.make(ENV_ID), seed=0, **{**kwargs, **overrides})


def time_arm(arm: str, env_steps: int, grad_steps: int) -> tuple[float, float]:
    """(seconds per env step with the greedy action and the store, seconds per gradient step) of one arm."""
    model = make(arm, learning_starts=0, gradient_steps=0, exploration_initial_eps=0.0, exploration_final_eps=0.0)
    model.learn(500)  # warm-up: the first calls allocate
    start = time.perf_counter()
    model.learn(env_steps, reset_num_timesteps=False)
    acting = (time.perf_counter() - start) / env_steps
    model.train(gradient_steps=20, batch_size=model.batch_size)  # warm-up
    start = time.perf_counter()
    model.train(gradient_steps=grad_steps, batch_size=model.batch_size)
    return acting, (time.perf_counter() - start) / grad_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--env-steps", type=int, default=4_000)
    parser.add_argument("--grad-steps", type=int, default=1_000)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "minatar_cost.json"))
    args = parser.parse_args()
    th.set_num_threads(1)
    register_minatar_envs()
    frames, train_freq, _ = entry("tedqn")
    best = {arm: [float("inf"), float("inf")] for arm in ARMS}
    for r in range(args.rounds):
        for arm in ARMS if r % 2 == 0 else tuple(reversed(ARMS)):
            acting, gradient = time_arm(arm, args.env_steps, args.grad_steps)
            best[arm] = [min(best[arm][0], acting), min(best[arm][1], gradient)]
            print(f"round {r + 1} {arm}: env step + action {acting * 1e3:.3f} ms, gradient step {gradient * 1e3:.3f} ms")
    base = best["sb3_dqn"]
    arms = {}
    for arm, (acting, gradient) in best.items():
        run_s = frames * acting + frames // train_freq * gradient
        arms[arm] = {
            "env_step_ms": acting * 1e3,
            "gradient_step_ms": gradient * 1e3,
            "run_estimate_min": run_s / 60,
            "env_step_ratio_to_sb3_dqn": acting / base[0],
            "gradient_step_ratio_to_sb3_dqn": gradient / base[1],
            "run_ratio_to_sb3_dqn": run_s / (frames * base[0] + frames // train_freq * base[1]),
        }
    results = {
        "machine": {**machine(), "platform": platform.platform(), "cpus": os.cpu_count(), "torch_threads": 1},
        "code": code_version(),
        "args": {**vars(args), "env": ENV_ID, "entry": ENTRY, "frames": frames, "train_freq": train_freq},
        "arms": arms,
    }
    print(f"\n{ENV_ID}, the {ENTRY} entries ({frames:,} frames, a gradient step every {train_freq}), best of {args.rounds}:")
    print("| arm | env step + action | gradient step | a run (estimate) | ratio to SB3's DQN: step, gradient, run |")
    print("|---|---|---|---|---|")
    for arm, a in arms.items():
        ratios = ", ".join(f"{a[key + '_ratio_to_sb3_dqn']:.2f}" for key in ("env_step", "gradient_step", "run"))
        times = f"{a['env_step_ms']:.3f} ms | {a['gradient_step_ms']:.2f} ms | {a['run_estimate_min']:.1f} min"
        print(f"| {arm} | {times} | {ratios} |")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as file:
        json.dump(results, file, indent=2)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
