"""With K = 1 and the max estimator, TEDQN must train exactly as stable_baselines3.DQN."""

import contextlib
from unittest import mock

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_tedqn import DQN, TEDQN

KWARGS = dict(
    learning_starts=200,
    target_update_interval=100,
    train_freq=4,
    gradient_steps=2,
    batch_size=32,
    buffer_size=1_500,  # smaller than the run: the circular buffer wraps
    exploration_fraction=0.5,
    policy_kwargs=dict(net_arch=[32, 32]),
    seed=3,
)


def assert_same_parameters(model_a, model_b):
    state_a, state_b = model_a.q_net.state_dict(), model_b.q_net.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:
        assert th.equal(state_a[key], state_b[key]), key
    assert th.equal(
        th.nn.utils.parameters_to_vector(model_a.q_net_target.parameters()),
        th.nn.utils.parameters_to_vector(model_b.q_net_target.parameters()),
    )


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("tau", [1.0, 0.5])
@pytest.mark.parametrize("algo", ["tedqn", "baseline"])
def test_k1_dqn_is_sb3_dqn(n_envs, tau, algo):
    steps = 3_000
    reference = SB3DQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs, seed=1), tau=tau, **KWARGS).learn(steps)
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=1)
    if algo == "tedqn":
        model = TEDQN("MlpPolicy", env, tau=tau, n_targets=1, target_mix={"dqn": 1.0}, **KWARGS)
    else:
        model = DQN("MlpPolicy", env, tau=tau, **KWARGS)
    model.learn(steps)
    assert model._n_updates == reference._n_updates > 0
    assert_same_parameters(model, reference)


def test_k1_dqn_is_sb3_dqn_with_memory_optimization():
    kwargs = dict(KWARGS, optimize_memory_usage=True, replay_buffer_kwargs=dict(handle_timeout_termination=False))
    reference = SB3DQN("MlpPolicy", "CartPole-v1", **kwargs).learn(2_000)
    model = DQN("MlpPolicy", "CartPole-v1", **kwargs).learn(2_000)
    assert_same_parameters(model, reference)


def test_k1_dqn_is_sb3_dqn_with_dict_observations():
    from tests.envs import DictObsEnv

    kwargs = dict(KWARGS, buffer_size=5_000)
    reference = SB3DQN("MultiInputPolicy", DictObsEnv(), **kwargs).learn(1_000)
    model = DQN("MultiInputPolicy", DictObsEnv(), **kwargs).learn(1_000)
    assert_same_parameters(model, reference)


def test_equality_check_can_fail():
    """The comparison above detects a one-step difference (here: another seed)."""
    reference = SB3DQN("MlpPolicy", "CartPole-v1", **KWARGS).learn(1_000)
    model = DQN("MlpPolicy", "CartPole-v1", **{**KWARGS, "seed": 4}).learn(1_000)
    with pytest.raises(AssertionError):
        assert_same_parameters(model, reference)


@pytest.mark.parametrize("case", ["box", "discrete", "image", "single", "dict"])
def test_predict_fast_path_is_sb3s_predict(case):
    """TEDQN.predict takes a shorter path for batches of Box / Discrete observations: the same actions and the
    same random draws as SB3's DQN.predict on the same model, exploring or greedy, in train or eval mode."""
    from gymnasium import spaces
    from stable_baselines3.common.envs import FakeImageEnv, IdentityEnv

    from sb3_tedqn import TEDQN
    from tests.envs import DictObsEnv

    if case == "image":
        env, policy = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=True), "CnnPolicy"
    elif case == "discrete":
        env, policy = IdentityEnv(dim=5), "MlpPolicy"
    elif case == "dict":
        env, policy = DictObsEnv(), "MultiInputPolicy"
    else:
        env, policy = "CartPole-v1", "MlpPolicy"
    kwargs = dict(policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=16))) if case == "image" else {}
    model = TEDQN(policy, env, n_targets=2, learning_starts=0, buffer_size=100, seed=0, **kwargs)
    space = model.observation_space
    for exploration_rate in (0.0, 0.5, 1.0):
        model.exploration_rate = exploration_rate
        for training in (False, True):
            if isinstance(space, spaces.Dict):
                obs = {key: np.stack([sub.sample() for _ in range(4)]) for key, sub in space.spaces.items()}
            else:
                batch = np.stack([space.sample() for _ in range(4)])
                obs = batch[0] if case == "single" else batch
            for deterministic in (False, True):
                np.random.seed(1), model.action_space.seed(2), model.policy.set_training_mode(training)
                # the check would pass trivially if the short path were not taken: SB3's predict must not run
                fallback = mock.patch.object(SB3DQN, "predict", side_effect=AssertionError("SB3's predict ran"))
                with fallback if case in ("box", "discrete", "image") else contextlib.nullcontext():
                    fast, _ = model.predict(obs, deterministic=deterministic)
                after_fast = (np.random.rand(), model.action_space.sample(), model.policy.training)
                np.random.seed(1), model.action_space.seed(2), model.policy.set_training_mode(training)
                reference, _ = SB3DQN.predict(model, obs, deterministic=deterministic)
                after_reference = (np.random.rand(), model.action_space.sample(), model.policy.training)
                assert fast.dtype == reference.dtype and fast.shape == reference.shape
                assert np.array_equal(fast, reference) and after_fast == after_reference
