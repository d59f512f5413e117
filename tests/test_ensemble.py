"""The batched ensemble forward against the plain per-member forward, and the ring."""

import copy

import numpy as np

import pytest
import torch as th
from torch import nn

from sb3_tedqn import TEDQN
from tests.envs import DictObsEnv, ImageEnv


def make_model(policy, env, **kwargs):
    return TEDQN(policy, env, n_targets=4, learning_starts=0, buffer_size=1000, seed=0, **kwargs)


def perturbed_members(model, n_pushes):
    """Push ``n_pushes`` distinct networks and return them, newest last."""
    pushed = []
    for i in range(n_pushes):
        net = copy.deepcopy(model.q_net_target)
        with th.no_grad():
            for param in net.parameters():
                param.add_(0.1 * (i + 1) * th.randn_like(param))
        model.policy.target_ensemble.push(net)
        pushed.append(net)
    return pushed


CASES = [
    ("MlpPolicy", "CartPole-v1", {}),
    ("MlpPolicy", "CartPole-v1", {"policy_kwargs": {"net_arch": [16], "activation_fn": nn.Tanh}}),
    ("CnnPolicy", ImageEnv(), {"policy_kwargs": {"features_extractor_kwargs": {"features_dim": 32}}}),
    ("MultiInputPolicy", DictObsEnv(), {}),
]


@pytest.mark.parametrize(("policy", "env", "kwargs"), CASES, ids=["mlp", "mlp-tanh", "cnn", "dict"])
@pytest.mark.parametrize("use_vmap", [True, False])
def test_batched_forward_matches_members(policy, env, kwargs, use_vmap):
    model = make_model(policy, env, **kwargs)
    ensemble = model.policy.target_ensemble
    # the MLP fast path applies wherever the features extractor has no parameters (not the CNN)
    assert (ensemble._mlp is not None) == (policy != "CnnPolicy")
    ensemble._use_vmap = use_vmap
    pushed = perturbed_members(model, 6)  # more pushes than slots: the ring wraps
    space = model.observation_space
    space.seed(0)
    samples = [space.sample() for _ in range(5)]
    if isinstance(samples[0], dict):
        batch = {key: th.as_tensor(np.array([s[key] for s in samples])) for key in samples[0]}
    else:
        batch = th.as_tensor(np.array(samples))
    batched = ensemble(batch)
    assert batched.shape[0] == 4
    # slots newest first hold the four most recent pushes
    ages = ensemble.ages()
    for age, slot in enumerate(ages):
        with th.no_grad():
            expected = pushed[-1 - age](batch)
            neighbour = pushed[-1 - (age + 1) % len(ages)](batch)
        assert_close_normwise(batched[slot], expected)
        # control: the next member's values fail the same check, so the check tells members apart
        with pytest.raises(AssertionError):
            assert_close_normwise(batched[slot], neighbour)


def assert_close_normwise(actual, expected, rel=1e-3):
    """Equal up to rounding, measured against the largest value: batched conv kernels round differently
    from one processor kind to another, and an element near a cancellation can differ by more than an
    elementwise tolerance allows while the whole output agrees to about 1e-6 of its scale."""
    scale = expected.abs().max().item()
    error = (actual - expected).abs().max().item()
    assert error <= rel * scale, f"max |difference| {error:.3g} > {rel} x max |expected| {scale:.3g}"


def test_ring_growth_and_weights():
    model = make_model("MlpPolicy", "CartPole-v1")
    ensemble = model.policy.target_ensemble
    assert ensemble.n_present == 1
    th.testing.assert_close(ensemble.weights(0.5), th.tensor([1.0, 0, 0, 0]))
    perturbed_members(model, 2)
    assert ensemble.n_present == 3 and ensemble.newest == 2
    th.testing.assert_close(ensemble.weights(0.5), th.tensor([1 / 7, 2 / 7, 4 / 7, 0.0]))
    perturbed_members(model, 3)
    assert ensemble.n_present == 4 and ensemble.newest == 1
    th.testing.assert_close(ensemble.weights(1.0), th.full((4,), 0.25))
    th.testing.assert_close(ensemble.weights(0.5), th.tensor([4, 8, 1, 2]) / 15.0)  # slot 1 newest, then 0, 3, 2


def test_push_happens_at_each_target_update():
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=3, target_update_interval=50, learning_starts=0, seed=0)
    model.learn(120)
    ensemble = model.policy.target_ensemble
    assert ensemble.n_present == 3  # 2 updates (steps 50 and 100) on top of the initial member
    newest = ensemble.member_state(ensemble.newest)
    for name, param in model.q_net_target.named_parameters():
        assert th.equal(newest[name], param)
