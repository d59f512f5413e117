"""Every algorithm runs with SB3's policies, several envs, callbacks, progress bar and tensorboard, and logs its metrics."""

import math

import pytest
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback, StopTrainingOnMaxEpisodes
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_tedqn import ALGOS, TEDQN
from sb3_tedqn.buffers import NextActionReplayBuffer
from tests.envs import DictObsEnv, ImageEnv

TINY = dict(learning_starts=50, target_update_interval=20, buffer_size=500, batch_size=16, seed=0)


@pytest.mark.parametrize("name", list(ALGOS))
@pytest.mark.parametrize("n_envs", [1, 2])
def test_run_every_algorithm(name, n_envs):
    ALGOS[name]("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs), **TINY).learn(300)


@pytest.mark.parametrize(("policy", "env"), [("CnnPolicy", ImageEnv()), ("MultiInputPolicy", DictObsEnv())])
@pytest.mark.parametrize("n_targets", [1, 3])
def test_cnn_and_dict_policies(policy, env, n_targets):
    kwargs = dict(features_extractor_kwargs=dict(features_dim=16)) if policy == "CnnPolicy" else {}
    model = TEDQN(policy, env, n_targets=n_targets, policy_kwargs=kwargs, **TINY).learn(200)
    assert model.policy.target_ensemble.n_present == min(n_targets, 1 + 200 // 20)


def test_logged_metrics(tmp_path):
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=3, target_mix={"dqn": 0.5, "sarsa": 0.25, "expected_sarsa": 0.25},
                  train_freq=1, **TINY)  # fmt: skip
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(400)
    text = (tmp_path / "progress.csv").read_text().splitlines()
    header, last = text[0].split(","), text[-1].split(",")
    row = dict(zip(header, last, strict=True))
    for key in ["train/loss", "train/q_online", "train/target", "train/target_dqn", "train/target_sarsa",
                "train/target_expected_sarsa", "train/member_spread", "train/n_targets_held"]:  # fmt: skip
        assert key in header, key
    assert float(row["train/n_targets_held"]) == 3
    assert float(row["train/member_spread"]) > 0  # three different snapshots
    assert "train/target_ddqn" not in header
    assert not math.isnan(float(row["train/target"]))


def test_callbacks_progress_bar_tensorboard(tmp_path):
    env = make_vec_env("CartPole-v1", n_envs=2)
    eval_cb = EvalCallback(make_vec_env("CartPole-v1"), eval_freq=100, n_eval_episodes=2, log_path=str(tmp_path))
    ckpt = CheckpointCallback(save_freq=150, save_path=str(tmp_path / "ckpt"))
    model = TEDQN("MlpPolicy", env, tensorboard_log=str(tmp_path / "tb"), **TINY)
    model.learn(400, callback=[eval_cb, ckpt], progress_bar=True)
    assert (tmp_path / "evaluations.npz").exists()
    assert list((tmp_path / "ckpt").glob("*.zip"))
    assert list((tmp_path / "tb" / "TEDQN_1").glob("events.out.tfevents*"))


def test_callback_stop_breaks_the_next_action_chain():
    model = TEDQN("MlpPolicy", "CartPole-v1", target_mix={"sarsa": 1.0}, **TINY)
    model.learn(10_000, callback=StopTrainingOnMaxEpisodes(max_episodes=3))
    buffer = model.replay_buffer
    assert isinstance(buffer, NextActionReplayBuffer)
    assert not buffer._awaiting.any()  # the lost step's successor will not be linked to the stored row


class BatchNormExtractor(BaseFeaturesExtractor):
    def __init__(self, observation_space, features_dim: int = 16):
        super().__init__(observation_space, features_dim)
        self.net = nn.Sequential(nn.Linear(observation_space.shape[0], features_dim), nn.BatchNorm1d(features_dim), nn.ReLU())

    def forward(self, observations):
        return self.net(observations)


@pytest.mark.parametrize(("name", "n_targets", "online_next_passes"), [("dqn", 1, 0), ("ddqn", 1, 1), ("tedqn", 3, 1)])
def test_online_pass_at_next_state_runs_in_eval_mode(name, n_targets, online_next_passes):
    """BatchNorm in the online network: one train-mode pass (at s) per gradient step, the pass at s' in eval mode."""
    kwargs = {} if name != "tedqn" else {"n_targets": n_targets}
    model = ALGOS[name]("MlpPolicy", "CartPole-v1", policy_kwargs=dict(features_extractor_class=BatchNormExtractor),
                        **TINY, **kwargs)  # fmt: skip
    model.learn(100)
    modes = []
    batch_norm = model.q_net.features_extractor.net[1]
    batch_norm.register_forward_hook(lambda module, inputs, output: modes.append(module.training))
    model.train(gradient_steps=3, batch_size=16)
    assert modes.count(True) == 3 and modes.count(False) == 3 * online_next_passes


def test_train_with_zero_gradient_steps():
    model = TEDQN("MlpPolicy", "CartPole-v1", **TINY).learn(100)
    updates = model._n_updates
    model.train(gradient_steps=0, batch_size=16)
    assert model._n_updates == updates
