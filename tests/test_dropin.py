"""
sb3_tedqn classes in place of SB3's DQN: tensor-only state, files of SB3's DQN and of earlier versions load.
(SB3's own test suite with every class in DQN's place: tests/test_sb3_suite.py.)
"""

import copy
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN

from sb3_tedqn import ALGOS, DQN, TEDQN

DATA = Path(__file__).parent / "data"
SMALL = dict(learning_starts=50, target_update_interval=40, buffer_size=2_000, policy_kwargs=dict(net_arch=[16]))


def kwargs_of(name):
    return {"tedqn": dict(n_targets=3), "adqn": dict(n_targets=4)}.get(name, {})


@pytest.mark.parametrize("name", list(ALGOS))
def test_state_dict_and_parameters_are_tensors_only(name):
    model = ALGOS[name]("MlpPolicy", "CartPole-v1", seed=0, **SMALL, **kwargs_of(name)).learn(200)
    state = model.policy.state_dict()
    assert all(isinstance(value, th.Tensor) for value in state.values()), [k for k, v in state.items() if not th.is_tensor(v)]
    for part in model.get_parameters().values():
        assert all(isinstance(value, th.Tensor) for value in part.values() if not isinstance(value, (list, dict)))
    # the optimizer's state dict is SB3's; the policy's is plain tensors, as SB3's DQN's
    if model.n_targets == 1:
        assert list(state) == list(SB3DQN("MlpPolicy", "CartPole-v1", **SMALL).policy.state_dict())


def test_set_parameters_carries_the_whole_ensemble():
    source = TEDQN("MlpPolicy", "CartPole-v1", n_targets=3, target_decay=0.5, seed=1, **SMALL).learn(170)  # 4 pushes
    target = TEDQN("MlpPolicy", "CartPole-v1", n_targets=3, target_decay=0.5, seed=2, **SMALL)
    obs = th.rand(9, 4)
    src, dst = source.policy.target_ensemble, target.policy.target_ensemble
    assert (src.newest, src.n_present) == (1, 3) and (dst.newest, dst.n_present) == (0, 1)
    assert not th.equal(src(obs), dst(obs))  # the control: they differ before
    target.set_parameters(source.get_parameters())
    assert th.equal(src(obs), dst(obs))  # every member
    assert (dst.newest, dst.n_present) == (1, 3)
    assert th.equal(src.weights(0.5), dst.weights(0.5))


@pytest.mark.parametrize("name", ["tedqn_k3", "dqn"])
def test_files_of_version_0_1_load(name):
    """Files written by sb3-tedqn 0.1.0, whose ring state was a dict (tests/data, with the Q-values it gave)."""
    expected = np.load(DATA / "legacy_0.1.0.npz")
    model = (TEDQN if name == "tedqn_k3" else DQN).load(DATA / f"{name}_0.1.0.zip", device="cpu")
    ensemble = model.policy.target_ensemble
    obs = th.as_tensor(expected["obs"])
    assert [ensemble.newest, ensemble.n_present] == expected[f"{name}_ring"].tolist()
    # to float32 rounding: the stored values were computed on another kind of processor, whose floating-point
    # results differ (by up to 3e-8 here); a member in the wrong place or a wrong weight is off by 1e-2 or more
    members = ensemble(obs).numpy()
    np.testing.assert_allclose(members, expected[f"{name}_members"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.q_net(obs).detach().numpy(), expected[f"{name}_online"], rtol=1e-5, atol=1e-6)
    if members.shape[0] > 1:  # control: the members in another order do not pass
        assert not np.allclose(members[::-1], expected[f"{name}_members"], rtol=1e-5, atol=1e-6)
    assert all(isinstance(v, th.Tensor) for v in model.policy.state_dict().values())


@pytest.mark.parametrize("policy", ["MlpPolicy", "CnnPolicy"])
def test_sb3_dqn_file_continues_bit_identically_as_dqn(tmp_path, policy):
    if policy == "CnnPolicy":
        from stable_baselines3.common.envs import FakeImageEnv

        env, kwargs = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=True), dict(buffer_size=500)
    else:
        env, kwargs = gym.make("CartPole-v1"), dict(policy_kwargs=dict(net_arch=[16]), buffer_size=2_000)
    SB3DQN(policy, env, learning_starts=50, target_update_interval=40, seed=3, **kwargs).learn(300).save(tmp_path / "sb3.zip")

    def continued(algo, seed=4):
        model = algo.load(tmp_path / "sb3.zip", env=copy.deepcopy(env), device="cpu")
        model.set_random_seed(seed)
        return model.learn(400)

    theirs, ours = continued(SB3DQN), continued(DQN)
    assert type(ours.policy).__module__ == "sb3_tedqn.policies"
    reference = theirs.policy.state_dict()
    assert list(ours.policy.state_dict()) == list(reference)
    for key, value in ours.policy.state_dict().items():
        assert th.equal(value, reference[key]), key
    # the control: another seed for the continuation gives other parameters, so equality above is not a given
    other = continued(DQN, seed=5)
    assert any(not th.equal(v, reference[k]) for k, v in other.policy.state_dict().items())


def test_sb3_dqn_file_into_tedqn_starts_the_ensemble_from_its_target(tmp_path):
    sb3 = SB3DQN("MlpPolicy", "CartPole-v1", seed=3, **SMALL).learn(300)
    sb3.save(tmp_path / "sb3.zip")
    model = TEDQN.load(tmp_path / "sb3.zip", env=gym.make("CartPole-v1"), device="cpu")
    assert model.n_targets == 3 and model.target_mix == {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3}
    ensemble, obs = model.policy.target_ensemble, th.rand(6, 4)
    assert (ensemble.newest, ensemble.n_present) == (0, 1)
    target = sb3.q_net_target(obs)
    assert not th.equal(target, sb3.q_net(obs))  # online and target differ, so the check below tells them apart
    target_state = sb3.q_net_target.state_dict()
    for slot in range(3):
        for key, value in ensemble.member_state(slot).items():
            assert th.equal(value, target_state[key]), (slot, key)
    for member in ensemble(obs):  # (the batched call rounds differently from nn.Linear)
        assert th.allclose(member, target, rtol=0, atol=1e-6)
    model.learn(300)  # and it trains: the ensemble grows
    assert ensemble.n_present > 1
    model.save(tmp_path / "tedqn.zip")
    assert TEDQN.load(tmp_path / "tedqn.zip").policy.target_ensemble.n_present == ensemble.n_present
