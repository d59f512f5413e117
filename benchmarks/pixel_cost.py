"""
What one gradient step and one env step (with the action choice) cost on pixels, TEDQN K = 3 against SB3's DQN,
with this package's Atari (Pong, NatureCNN) and MinAtar (Breakout, MinAtarCNN) networks, batch 32, one thread.
From these, docs/guide/zoo.md estimates what a full run costs.

    python benchmarks/pixel_cost.py
"""

import time

import ale_py
import gymnasium as gym
import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.env_util import make_atari_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_tedqn import TEDQN
from sb3_tedqn.minatar import MinAtarCNN, register_minatar_envs

MINATAR_POLICY = dict(net_arch=[128], features_extractor_class=MinAtarCNN, normalize_images=False)


def measure(env, algo, kwargs, n_grad=60, n_env=300):
    """(seconds per gradient step, seconds per env step with the greedy action choice)."""
    model = algo("CnnPolicy", env, buffer_size=2000, learning_starts=0, seed=0, **kwargs)
    model.learn(1000)  # fills the buffer (and trains)
    start = time.perf_counter()
    model.train(gradient_steps=n_grad, batch_size=32)
    gradient = (time.perf_counter() - start) / n_grad
    obs = model.env.reset()
    start = time.perf_counter()
    for _ in range(n_env):
        action, _ = model.predict(obs)
        obs, *_ = model.env.step(action)
    return gradient, (time.perf_counter() - start) / n_env


def main() -> None:
    th.set_num_threads(1)
    register_minatar_envs()
    gym.register_envs(ale_py)
    cases = {
        "pong": (lambda: VecFrameStack(make_atari_env("PongNoFrameskip-v4", n_envs=1, seed=0), 4), {}),
        "minatar": (lambda: gym.make("MinAtar/Breakout-v1"), {"policy_kwargs": MINATAR_POLICY}),
    }
    for name, (make_env, kwargs) in cases.items():
        for label, algo in (("sb3_dqn", SB3DQN), ("tedqn_k3", TEDQN)):
            gradient, step = measure(make_env(), algo, kwargs)
            print(f"{name} {label}: gradient step {gradient * 1e3:.1f} ms, env step + action {step * 1e3:.2f} ms", flush=True)


if __name__ == "__main__":
    main()
