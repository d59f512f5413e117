"""
TEDQN warns at setup when its K snapshots can only be copies of one network, and stays silent otherwise.

The warning's claim is checked by training: under RL Zoo's tuned CartPole-v1 values the members are equal,
parameter for parameter, after a few gradient phases; under the package's own entry they differ.
"""

import warnings
from pathlib import Path

import gymnasium as gym
import pytest
import rl_zoo3
import torch as th

from sb3_tedqn import DQN, TEDQN
from sb3_tedqn.member_copies import EnsembleCopiesWarning
from sb3_tedqn.zoo.hyperparams import hyperparams_file, load_entry

ZOO_DQN = Path(rl_zoo3.__file__).parent / "hyperparams" / "dqn.yml"
PACKAGE_ENTRIES = ["CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3"]
#: what decides the warning; the rest of an entry (network, learning rate, exploration) does not enter it
TIMING = ("target_update_interval", "train_freq", "gradient_steps", "n_targets")


def timing_of(entry: dict) -> dict:
    return {key: entry[key] for key in TIMING if key in entry}


def make(env_id: str, n_envs: int = 1, **kwargs) -> TEDQN:
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(env_id, n_envs=n_envs) if n_envs > 1 else gym.make(env_id)
    return TEDQN("MlpPolicy", env, buffer_size=1_000, policy_kwargs=dict(net_arch=[8]), **kwargs)


def copies_warnings(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, EnsembleCopiesWarning)]


def test_rl_zoo_cartpole_values_warn_and_name_what_to_set():
    zoo = timing_of(load_entry(ZOO_DQN, "CartPole-v1"))
    assert (zoo["train_freq"], zoo["target_update_interval"]) == (256, 10)  # the entry this test is about
    with pytest.warns(EnsembleCopiesWarning) as record:
        make("CartPole-v1", **zoo)
    [message] = copies_warnings(record)
    # 256 env steps between gradient phases, a target update every 10: 25 updates per phase
    assert "25 target updates" in message
    assert "target_update_interval=10" in message and "train_freq=256" in message
    assert "all of the n_targets=3 snapshots" in message
    assert "target_update_interval >= train_freq * n_envs (>= 256 here)" in message


@pytest.mark.parametrize("env_id", PACKAGE_ENTRIES)
def test_the_package_entries_are_silent(env_id):
    entry = timing_of(load_entry(hyperparams_file("tedqn"), env_id))
    assert entry["n_targets"] > 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnsembleCopiesWarning)
        make(env_id, **entry)


def test_the_count_follows_n_envs_and_k():
    # 4 envs: a target update every 40 // 4 = 10 calls, a gradient phase every 25 calls: 2 updates, K = 3
    with pytest.warns(EnsembleCopiesWarning) as record:
        make("CartPole-v1", n_envs=4, target_update_interval=40, train_freq=25, n_targets=3)
    [message] = copies_warnings(record)
    assert "2 target updates" in message and "2 consecutive of the n_targets=3" in message
    assert ">= 100 here" in message  # 25 calls x 4 envs
    # controls: one update per phase; K = 1 (DQN); train_freq in episodes (not fixed in advance); no gradient step
    quiet = [
        dict(target_update_interval=10, train_freq=10),
        dict(target_update_interval=10, train_freq=256, n_targets=1),
        dict(target_update_interval=10, train_freq=(2, "episode")),
        dict(target_update_interval=10, train_freq=256, gradient_steps=0),
    ]
    for kwargs in quiet:
        with warnings.catch_warnings():
            warnings.simplefilter("error", EnsembleCopiesWarning)
            make("CartPole-v1", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnsembleCopiesWarning)
        DQN("MlpPolicy", "CartPole-v1", target_update_interval=10, train_freq=256, buffer_size=1_000)


def members_equal(model: TEDQN) -> bool:
    ensemble = model.policy.target_ensemble
    obs = th.rand(64, *model.observation_space.shape)
    with th.no_grad():
        q = ensemble(obs)
    assert q.shape[0] == 3
    return bool(th.equal(q[0], q[1]) and th.equal(q[1], q[2]))


def test_the_warning_is_true_the_members_are_copies():
    """Trained under RL Zoo's timing the three members give the same Q-values; under the package's they do not."""
    zoo = timing_of(load_entry(ZOO_DQN, "CartPole-v1"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnsembleCopiesWarning)
        model = make("CartPole-v1", learning_starts=0, seed=0, **{**zoo, "gradient_steps": 8})
    model.learn(3 * 256 + 30)  # three gradient phases, and the snapshots pushed after the last
    assert members_equal(model)
    own = timing_of(load_entry(hyperparams_file("tedqn"), "CartPole-v1"))
    model = make("CartPole-v1", learning_starts=0, seed=0, **own)
    model.learn(3 * own["target_update_interval"] + 10)
    assert not members_equal(model)  # the control
