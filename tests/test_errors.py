"""Bad input fails at construction with a message that names the argument and what it accepts."""

import warnings

import gymnasium as gym
import pytest
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.her import HerReplayBuffer

from sb3_tedqn import DDQN, DQN, DSN, TEDQN, MlpPolicy, NextActionReplayBuffer
from sb3_tedqn.buffers import NextActionHerReplayBuffer, NStepNextActionReplayBuffer


@pytest.mark.parametrize("value", [0, -1, 2.0, "3", True, None])
def test_bad_n_targets(value):
    with pytest.raises(ValueError, match="n_targets"):
        TEDQN("MlpPolicy", "CartPole-v1", n_targets=value)


@pytest.mark.parametrize("value", [0.0, -0.5, 1.01, float("nan"), "0.5", lambda _: 1.5])
def test_bad_target_decay(value):
    with pytest.raises(ValueError, match=r"target_decay"):
        TEDQN("MlpPolicy", "CartPole-v1", target_decay=value)


def test_target_decay_schedule_accepted():
    model = TEDQN("MlpPolicy", "CartPole-v1", target_decay=lambda progress: 0.5 + 0.5 * progress)
    assert model.target_decay_schedule(0.0) == 0.5


@pytest.mark.parametrize(
    ("mix", "match"),
    [
        ({}, "non-empty"),
        ({"dqn": 0.5}, "sum to 1"),
        ({"dqn": 1.5, "sarsa": -0.5}, r"target_mix\['sarsa'\]"),
        ({"qlearning": 1.0}, "unknown estimator 'qlearning'; accepted: dqn, sarsa, ddqn, expected_sarsa"),
        ({"dqn": "1"}, "number"),
        ([("dqn", 1.0)], "mapping"),
    ],
)
def test_bad_target_mix(mix, match):
    with pytest.raises(ValueError, match=match):
        TEDQN("MlpPolicy", "CartPole-v1", target_mix=mix)


def test_zero_weight_estimators_are_dropped():
    model = TEDQN("MlpPolicy", "CartPole-v1", target_mix={"dqn": 1.0, "sarsa": 0.0})
    assert model.target_mix == {"dqn": 1.0}
    assert type(model.replay_buffer) is ReplayBuffer  # no next-action buffer when sarsa is unused


def test_non_discrete_action_space():
    with pytest.raises(ValueError, match="`env`: TEDQN needs a Discrete action space"):
        TEDQN("MlpPolicy", "Pendulum-v1")
    # code written for SB3's DQN catches what SB3 raises there: an AssertionError
    with pytest.raises(AssertionError, match="needs a Discrete action space"):
        TEDQN("MlpPolicy", "Pendulum-v1")
    with pytest.raises(AssertionError) as sb3_error:
        SB3DQN("MlpPolicy", "Pendulum-v1")
    assert type(sb3_error.value) is AssertionError  # the control: SB3 itself raises a plain AssertionError


class OwnBuffer(ReplayBuffer):
    """A user's buffer class: it cannot know the next actions."""


def test_replay_buffer_without_next_actions():
    with pytest.raises(ValueError, match="replay_buffer_class=OwnBuffer` cannot give it"):
        TEDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=OwnBuffer, target_mix={"sarsa": 1.0})
    # without sarsa, any buffer is fine
    TEDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=OwnBuffer, target_mix={"ddqn": 1.0})


@pytest.mark.parametrize(
    ("policy", "env", "given", "expected", "kwargs"),
    [
        ("MlpPolicy", "CartPole-v1", None, NextActionReplayBuffer, {}),
        ("MlpPolicy", "CartPole-v1", ReplayBuffer, NextActionReplayBuffer, {}),
        ("MlpPolicy", "CartPole-v1", None, NStepNextActionReplayBuffer, {"n_steps": 3}),
        ("MultiInputPolicy", "bitflip", HerReplayBuffer, NextActionHerReplayBuffer, {}),
    ],
)
def test_sb3_buffers_are_replaced_by_their_next_action_version(policy, env, given, expected, kwargs):
    if env == "bitflip":
        env = BitFlippingEnv(n_bits=4, continuous=False)
    model = DSN(policy, env, replay_buffer_class=given, **kwargs)
    assert type(model.replay_buffer) is expected


def test_sarsa_with_n_step():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "n_steps is ignored" warning: the n-step buffer is set up
        model = TEDQN("MlpPolicy", "CartPole-v1", n_steps=3)
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == model.gamma
    assert TEDQN("MlpPolicy", "CartPole-v1", n_steps=3, target_mix={"ddqn": 1.0}).replay_buffer.n_steps == 3
    with pytest.raises(AssertionError, match="not supported for Dict observation"):
        TEDQN("MultiInputPolicy", BitFlippingEnv(n_bits=4, continuous=False), n_steps=3)


def test_baselines_refuse_their_fixed_arguments():
    with pytest.raises(TypeError, match="DDQN fixes n_targets"):
        DDQN("MlpPolicy", "CartPole-v1", n_targets=3)
    with pytest.raises(TypeError, match="target_mix"):
        DQN("MlpPolicy", "CartPole-v1", target_mix={"sarsa": 1.0})


def test_policy_must_be_tedqn_policy():
    from stable_baselines3.dqn.policies import DQNPolicy

    class OwnPolicy(DQNPolicy):
        pass

    with pytest.raises(ValueError, match="needs a TEDQNPolicy"):
        TEDQN(OwnPolicy, gym.make("CartPole-v1"))
    # SB3's own DQN policy classes are mapped to this package's
    assert type(TEDQN(DQNPolicy, gym.make("CartPole-v1")).policy) is MlpPolicy
