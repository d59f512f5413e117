"""Save / load of the ensemble, exact resume from a checkpoint in a fresh process, and wrong-class errors."""

import os
import subprocess
import sys
import textwrap

import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_tedqn import ADQN, ALGOS, DDQN, DQN, TEDQN

FAST = dict(learning_starts=100, target_update_interval=60, train_freq=4, buffer_size=2_000, seed=0,
            policy_kwargs=dict(net_arch=[32]))  # fmt: skip


def algo_kwargs(name):
    return dict(n_targets=4, target_decay=0.7) if name == "tedqn" else (dict(n_targets=3) if name == "adqn" else {})


@pytest.mark.parametrize("name", list(ALGOS))
def test_save_load_keeps_ensemble(tmp_path, name):
    algo = ALGOS[name]
    model = algo("MlpPolicy", "CartPole-v1", **FAST, **algo_kwargs(name)).learn(700)
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    ours, theirs = model.policy.target_ensemble, loaded.policy.target_ensemble
    assert (theirs.newest, theirs.n_present, theirs.n_members) == (ours.newest, ours.n_present, ours.n_members)
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key
    assert loaded.target_mix == model.target_mix and loaded.n_targets == model.n_targets
    obs = th.rand(7, 4)
    assert th.equal(ours(obs), theirs(obs))


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device")
def test_load_on_another_device(tmp_path):
    model = TEDQN("MlpPolicy", "CartPole-v1", device="cpu", **FAST).learn(300)
    model.save(tmp_path / "model.zip")
    loaded = TEDQN.load(tmp_path / "model.zip", device="cuda")
    assert next(iter(loaded.policy.target_ensemble.stacked().values())).device.type == "cuda"
    loaded.set_env(make_vec_env("CartPole-v1"))
    loaded.learn(300)


def test_tedqn_file_into_sb3_dqn_fails(tmp_path):
    TEDQN("MlpPolicy", "CartPole-v1").save(tmp_path / "tedqn.zip")
    with pytest.raises(ValueError, match=r"not stable_baselines3\.DQN"):
        SB3DQN.load(tmp_path / "tedqn.zip")


def test_tedqn_file_into_baseline_fails(tmp_path):
    TEDQN("MlpPolicy", "CartPole-v1", n_targets=3).save(tmp_path / "tedqn.zip")
    with pytest.raises(ValueError, match="DDQN fixes"):
        DDQN.load(tmp_path / "tedqn.zip")
    # a baseline's file is a TEDQN with those arguments: it loads into TEDQN
    DQN("MlpPolicy", "CartPole-v1").save(tmp_path / "dqn.zip")
    assert TEDQN.load(tmp_path / "dqn.zip").target_mix == {"dqn": 1.0}
    assert ADQN("MlpPolicy", "CartPole-v1", n_targets=5).n_targets == 5


RESUME = dict(
    learning_starts=200, target_update_interval=50, train_freq=4, gradient_steps=1, buffer_size=5_000,
    exploration_initial_eps=0.3, exploration_final_eps=0.3,  # constant: a schedule depends on each learn() total
    n_targets=3, target_decay=0.8, target_mix={"dqn": 0.4, "sarsa": 0.3, "expected_sarsa": 0.3},
    policy_kwargs=dict(net_arch=[32, 32]), seed=7,
)  # fmt: skip


def _params(model):
    return [p.detach().clone() for p in model.policy.state_dict().values() if isinstance(p, th.Tensor)]


def test_checkpoint_resumes_exactly_in_a_fresh_process(tmp_path):
    half = 1_000  # a multiple of train_freq * n_envs
    straight = TEDQN("MlpPolicy", make_vec_env("CartPole-v1", seed=3), **RESUME).learn(2 * half)

    first = TEDQN("MlpPolicy", make_vec_env("CartPole-v1", seed=3), **RESUME).learn(half)
    first.save_checkpoint(str(tmp_path / "ckpt"))
    script = textwrap.dedent(f"""
        import torch as th
        th.set_num_threads(1)
        from sb3_tedqn import TEDQN
        model = TEDQN.load_checkpoint({str(tmp_path / "ckpt")!r})
        model.learn({half}, reset_num_timesteps=False)
        th.save(model.policy.state_dict(), {str(tmp_path / "resumed.pt")!r})
    """)
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    subprocess.run([sys.executable, "-c", script], check=True, env=env)
    resumed = th.load(tmp_path / "resumed.pt", weights_only=False)
    reference = straight.policy.state_dict()
    assert resumed.keys() == reference.keys()
    for key, value in reference.items():
        if isinstance(value, th.Tensor):
            assert th.equal(value, resumed[key]), key

    # without the RNG states, the same resume drifts: the test above can fail
    plain = TEDQN.load(str(tmp_path / "ckpt" / "model.zip"), env=make_vec_env("CartPole-v1", seed=3))
    plain.load_replay_buffer(str(tmp_path / "ckpt" / "replay_buffer.pkl"))
    plain.learn(half, reset_num_timesteps=False)
    assert any(not th.equal(a, b) for a, b in zip(_params(plain), _params(straight), strict=True))
