"""Bad input fails at construction with a message that names the argument and what it accepts."""

import gymnasium as gym
import pytest
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.her import HerReplayBuffer

from sb3_tedqn import DDQN, DQN, TEDQN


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


def test_replay_buffer_without_next_actions():
    with pytest.raises(ValueError, match="cannot give it"):
        TEDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=ReplayBuffer, target_mix={"sarsa": 1.0})
    with pytest.raises(ValueError, match="replay_buffer_class=HerReplayBuffer` cannot give it"):
        TEDQN("MultiInputPolicy", "CartPole-v1", replay_buffer_class=HerReplayBuffer)
    # without sarsa, any SB3 buffer is fine
    TEDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=ReplayBuffer, target_mix={"ddqn": 1.0})


def test_sarsa_with_n_step():
    with pytest.raises(ValueError, match="n_steps"):
        TEDQN("MlpPolicy", "CartPole-v1", n_steps=3, target_mix={"sarsa": 1.0})
    assert TEDQN("MlpPolicy", "CartPole-v1", n_steps=3, target_mix={"ddqn": 1.0}).replay_buffer.n_steps == 3


def test_baselines_refuse_their_fixed_arguments():
    with pytest.raises(TypeError, match="DDQN fixes n_targets"):
        DDQN("MlpPolicy", "CartPole-v1", n_targets=3)
    with pytest.raises(TypeError, match="target_mix"):
        DQN("MlpPolicy", "CartPole-v1", target_mix={"sarsa": 1.0})


def test_policy_must_be_tedqn_policy():
    from stable_baselines3.dqn.policies import DQNPolicy

    with pytest.raises(ValueError, match="needs a TEDQNPolicy"):
        TEDQN(DQNPolicy, gym.make("CartPole-v1"))
