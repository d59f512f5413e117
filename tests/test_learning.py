"""A small deterministic learning check: TEDQN (K = 3, default blend) solves CartPole-v1 with a fixed seed."""

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_tedqn import TEDQN


def test_tedqn_learns_cartpole():
    th.manual_seed(0)
    model = TEDQN(
        "MlpPolicy",
        make_vec_env("CartPole-v1", seed=0),
        n_targets=3,
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=50_000,
        learning_starts=1_000,
        target_update_interval=100,
        train_freq=4,
        gradient_steps=1,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
    ).learn(40_000)
    mean_reward, _ = evaluate_policy(model, make_vec_env("CartPole-v1", seed=100), n_eval_episodes=10, deterministic=True)
    # seen on the project's 2-core CPU machine: 500.0 (the cap); a random policy scores about 20
    assert mean_reward >= 400, mean_reward
