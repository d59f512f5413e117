"""
The lean path (sb3_tedqn.lean) computes what SB3 and torch compute, bit for bit, and each case takes the path
its preconditions allow: the lean pieces where they hold, SB3's and torch's own calls where they do not.
"""

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from torch import nn

from sb3_tedqn import DQN, TEDQN, lean
from sb3_tedqn.lean import lean_paths

KWARGS = dict(
    learning_starts=200,
    target_update_interval=100,
    train_freq=4,
    gradient_steps=2,
    batch_size=32,
    buffer_size=1_500,
    exploration_fraction=0.5,
    max_grad_norm=0.5,  # small enough that clipping scales the gradients
    policy_kwargs=dict(net_arch=[32, 32]),
    seed=3,
)


class LocalsReader(BaseCallback):
    """Reads ``self.locals`` on every step, as a user's callback may, and keeps what it saw."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple] = []

    def _on_step(self) -> bool:
        loc = self.locals
        self.seen.append((self.num_timesteps, loc["new_obs"].tobytes(), loc["rewards"].tobytes(),
                          loc["dones"].tobytes(), np.asarray(loc["actions"]).tobytes()))  # fmt: skip
        return True


def train_pair(n_envs: int, steps: int, sb3_kwargs: dict | None = None, ours_kwargs: dict | None = None):
    sb3_kwargs, ours_kwargs = sb3_kwargs or {}, ours_kwargs or {}
    reference, seen_reference = (
        SB3DQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs, seed=1), **{**KWARGS, **sb3_kwargs}),
        LocalsReader(),
    )
    reference.learn(steps, callback=seen_reference)  # trained before the other is made: both seed the global RNGs
    model, seen = (
        DQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs, seed=1), **{**KWARGS, **ours_kwargs}),
        LocalsReader(),
    )
    model.learn(steps, callback=seen)
    return reference, seen_reference, model, seen


def assert_same_runs(reference, seen_reference, model, seen) -> None:
    assert model._n_updates == reference._n_updates > 0
    for name in ("q_net", "q_net_target"):
        state_a, state_b = getattr(reference, name).state_dict(), getattr(model, name).state_dict()
        assert state_a.keys() == state_b.keys()
        for key in state_a:
            assert th.equal(state_a[key], state_b[key]), (name, key)
    opt_a, opt_b = reference.policy.optimizer.state_dict(), model.policy.optimizer.state_dict()
    assert opt_a["param_groups"] == opt_b["param_groups"]
    for state_a, state_b in zip(opt_a["state"].values(), opt_b["state"].values(), strict=True):
        assert all(th.equal(state_a[k], state_b[k]) for k in state_a)
    for field in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        assert np.array_equal(getattr(reference.replay_buffer, field), getattr(model.replay_buffer, field)), field
    assert seen.seen == seen_reference.seen
    evaluations = [
        evaluate_policy(m, make_vec_env("CartPole-v1", n_envs=1, seed=7), n_eval_episodes=3, deterministic=True)
        for m in (reference, model)
    ]
    assert evaluations[0] == evaluations[1]


@pytest.mark.parametrize("n_envs", [1, 4])
def test_lean_dqn_is_sb3_dqn_bit_for_bit(n_envs):
    """Parameters, optimizer state, replay buffer, what a callback reads at each step and the evaluations."""
    reference, seen_reference, model, seen = train_pair(n_envs, 2_400)
    # the case takes every lean piece
    assert lean_paths(model) == {"modes": True, "clip": True, "optimizer": True, "forward": True}
    assert_same_runs(reference, seen_reference, model, seen)


def test_a_case_outside_the_lean_optimizer_takes_torchs_step_and_still_equals_sb3():
    """AdamW (a subclass of Adam with a step of its own) is not on the lean path: its step is torch's own, and the run
    still equals SB3's with AdamW."""
    options = dict(policy_kwargs=dict(KWARGS["policy_kwargs"], optimizer_class=th.optim.AdamW))
    run = train_pair(1, 1_200, sb3_kwargs=options, ours_kwargs=options)
    assert lean_paths(run[2]) == {"modes": True, "clip": True, "optimizer": False, "forward": True}
    assert_same_runs(*run)


def test_the_comparison_catches_a_wrong_clipping(monkeypatch):
    """Control: a clipping that differs from torch's only in its epsilon (1e-5 for 1e-6) fails the comparison."""

    def off_by_epsilon(parameters, max_norm):
        grads = [p.grad for p in parameters if p.grad is not None]
        total = th.linalg.vector_norm(th.stack(th._foreach_norm(grads, 2.0)), 2.0)
        th._foreach_mul_(grads, th.clamp(max_norm / (total + 1e-5), max=1.0))
        return total

    monkeypatch.setattr(lean, "clip_grad_norm", off_by_epsilon)
    with pytest.raises(AssertionError):
        assert_same_runs(*train_pair(1, 1_200))


def test_clip_grad_norm_is_torchs():
    th.manual_seed(0)
    for max_norm in (0.1, 1.0, 1e6):  # scaled down, and not scaled (coefficient clamped to 1)
        params = [nn.Parameter(th.randn(shape)) for shape in [(64, 4), (64,), (64, 64), (2, 64), (2,)]]
        twins = [nn.Parameter(p.detach().clone()) for p in params]
        for p, twin in zip(params, twins, strict=True):
            p.grad = th.randn_like(p) * 3
            twin.grad = p.grad.clone()
        expected = th.nn.utils.clip_grad_norm_(params, max_norm)
        got = lean.clip_grad_norm(twins, max_norm)
        assert th.equal(expected, got)
        assert all(th.equal(a.grad, b.grad) for a, b in zip(params, twins, strict=True))


@pytest.mark.parametrize(
    "make_optimizer",
    [
        lambda params: th.optim.Adam(params, lr=1e-3),
        lambda params: th.optim.RMSprop(params, lr=1e-3, alpha=0.95, momentum=0.95, eps=0.01, centered=True),
        lambda params: th.optim.RMSprop(params, lr=1e-3),
    ],
    ids=["adam", "rmsprop_centered_momentum", "rmsprop"],
)
def test_foreach_step_is_torchs_default_step(make_optimizer):
    """Torch's foreach Adam and RMSprop give the numbers of their default CPU step, and leave the optimizer's options
    as SB3's."""
    th.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, 2))
    twin = copy.deepcopy(net)
    opt, opt_twin = make_optimizer(net.parameters()), make_optimizer(twin.parameters())
    assert lean.lean_optimizer(opt_twin)
    for _ in range(300):
        x, y = th.randn(32, 4) * 5, th.randn(32, 2)
        for network, optimizer, step in ((net, opt, lambda o: o.step()), (twin, opt_twin, lean.foreach_step)):
            optimizer.zero_grad()
            ((network(x) - y) ** 2).mean().backward()
            step(optimizer)
    assert all(th.equal(a, b) for a, b in zip(net.parameters(), twin.parameters(), strict=True))
    assert opt.state_dict()["param_groups"] == opt_twin.state_dict()["param_groups"]
    assert opt_twin.param_groups[0]["foreach"] is None


def test_the_step_comparison_catches_a_different_step():
    """Control: RMSprop's step against its own foreach step with another eps differs after one step."""
    th.manual_seed(0)
    net = nn.Linear(4, 2)
    twin = copy.deepcopy(net)
    opt, opt_twin = th.optim.RMSprop(net.parameters(), eps=0.01), th.optim.RMSprop(twin.parameters(), eps=0.0100001)
    for network, optimizer, step in ((net, opt, lambda o: o.step()), (twin, opt_twin, lean.foreach_step)):
        (network(th.ones(8, 4)) ** 2).mean().backward()
        step(optimizer)
    assert not all(th.equal(a, b) for a, b in zip(net.parameters(), twin.parameters(), strict=True))


@pytest.mark.parametrize(
    "options",
    [dict(foreach=False), dict(foreach=True), dict(fused=True), dict(capturable=True), dict(amsgrad=False, foreach=None)],
)
def test_lean_optimizer_only_for_adam_and_rmsprop_with_default_options(options):
    params = [nn.Parameter(th.randn(3))]
    default_options = options == dict(amsgrad=False, foreach=None)
    assert lean.lean_optimizer(th.optim.Adam(params, **options)) is default_options
    rmsprop_options = {k: v for k, v in options.items() if k not in ("amsgrad", "fused")}
    if "fused" not in options:  # RMSprop has no fused option
        assert lean.lean_optimizer(th.optim.RMSprop(params, **rmsprop_options)) is default_options
    assert not lean.lean_optimizer(th.optim.AdamW(params))  # a subclass of Adam: its own step
    assert not lean.lean_optimizer(th.optim.SGD(params, lr=0.1))


def test_zero_grad_sets_every_gradient_to_none():
    params = [nn.Parameter(th.randn(3)), nn.Parameter(th.randn(2))]
    optimizer = th.optim.Adam(params)
    for p in params:
        p.grad = th.ones_like(p)
    lean.zero_grad(optimizer)
    assert all(p.grad is None for p in params)


class KeepsTraining(nn.Module):
    """A module whose ``train()`` is its own (it refuses eval mode): the lean mode switch must not bypass it."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(4, 4)

    def forward(self, x):
        return self.linear(x)

    def train(self, mode: bool = True):
        return super().train(True)


def flags(module: nn.Module) -> list[bool]:
    return [m.training for m in module.modules()]


@pytest.mark.parametrize("policy_kwargs", [dict(), dict(dueling=True, layer_norm=True)])
def test_mode_switch_sets_sb3s_flags(policy_kwargs):
    from stable_baselines3.dqn.policies import DQNPolicy

    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=2, policy_kwargs=policy_kwargs, seed=0)
    assert lean_paths(model)["modes"]
    twin = copy.deepcopy(model.policy)
    for mode in (False, True, False):
        model.policy.set_training_mode(mode)
        DQNPolicy.set_training_mode(twin, mode)  # SB3's walk of the module tree
        assert flags(model.policy) == flags(twin) and model.policy.training is mode


def test_a_module_with_its_own_train_takes_sb3s_mode_switch():
    from sb3_tedqn.policies import TEDQNPolicy

    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, seed=0)
    model.policy.q_net.features_extractor.add_module("custom", KeepsTraining())
    policy = model.policy
    policy._flat_modes = lean.flat_training_modules(policy.q_net)  # as _build decides it
    assert policy._flat_modes is None
    TEDQNPolicy.set_training_mode(policy, False)
    assert policy.q_net.features_extractor.custom.training  # its own train() ran
    assert not policy.q_net.training


def test_a_replaced_q_net_takes_sb3s_mode_switch():
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, seed=0)
    old = model.policy.q_net
    model.policy.q_net = copy.deepcopy(old)
    model.policy.set_training_mode(False)
    assert not any(flags(model.policy.q_net)) and all(flags(old))  # the new network was switched, not the old list


def test_clipping_falls_back_for_mixed_dtypes():
    assert lean.one_device_and_dtype([th.zeros(2), th.zeros(3)])
    assert not lean.one_device_and_dtype([th.zeros(2), th.zeros(3, dtype=th.float64)])
    assert not lean.one_device_and_dtype([])


def assert_forward_is_the_modules(net: nn.Module, obs: th.Tensor) -> None:
    """``lean.forward(net, obs)`` gives the outputs and the gradients of ``net(obs)``, bit for bit."""
    expected = net(obs)
    (expected**2).sum().backward()
    expected_grads = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    got = lean.forward(net, obs)
    (got**2).sum().backward()
    assert th.equal(expected, got)
    assert all(th.equal(a, p.grad) for a, p in zip(expected_grads, net.parameters(), strict=True))


@pytest.mark.parametrize(
    "policy_kwargs",
    [dict(net_arch=[64, 64]), dict(net_arch=[32], activation_fn=nn.Tanh), dict(net_arch=[16, 16], layer_norm=True)],
)
def test_forward_is_the_modules_forward(policy_kwargs):
    """The same outputs and the same gradients as calling the network, on SB3's plain MLP Q-network."""
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, policy_kwargs=policy_kwargs, seed=0)
    net = model.q_net
    assert lean_paths(model)["forward"]
    obs = th.randn(64, 4) * 3
    assert_forward_is_the_modules(net, obs)


def test_forward_takes_the_module_call_where_a_hook_is_registered():
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, seed=0)
    calls = []
    handle = model.q_net.q_net[0].register_forward_hook(lambda module, args, out: calls.append(out.shape))
    lean.forward(model.q_net, th.zeros(3, 4))
    handle.remove()
    lean.forward(model.q_net, th.zeros(3, 4))
    assert calls == [th.Size([3, 64])]  # the hook ran once: while it was registered


def test_forward_takes_the_module_call_where_a_layer_was_replaced():
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, seed=0)
    lean.forward(model.q_net, th.zeros(3, 4))  # the plan is made
    model.q_net.q_net[1] = nn.Sigmoid()
    assert th.equal(lean.forward(model.q_net, th.ones(3, 4)), model.q_net(th.ones(3, 4)))


@pytest.mark.parametrize("case", ["dueling", "image", "dict"])
def test_networks_outside_the_plan_take_their_own_forward(case):
    from stable_baselines3.common.envs import FakeImageEnv

    from tests.envs import DictObsEnv

    if case == "dueling":
        model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=1, policy_kwargs=dict(dueling=True), seed=0)
    elif case == "image":
        env = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=True)
        model = TEDQN(
            "CnnPolicy", env, n_targets=1, buffer_size=100, policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=16))
        )
    else:
        model = TEDQN("MultiInputPolicy", DictObsEnv(), n_targets=1, buffer_size=100)
    assert not lean_paths(model)["forward"]


MINATAR_KWARGS = dict(
    learning_starts=300,
    target_update_interval=200,
    train_freq=4,
    gradient_steps=1,
    batch_size=32,
    buffer_size=2_000,
    exploration_fraction=0.3,
    max_grad_norm=1e10,  # the MinAtar entry's: no clipping
    seed=5,
)


def minatar_policy_kwargs(layer_norm: bool = False) -> dict:
    from sb3_tedqn.minatar import MinAtarCNN

    rmsprop = dict(alpha=0.95, momentum=0.95, eps=0.01, centered=True)
    kwargs = dict(net_arch=[128], features_extractor_class=MinAtarCNN, normalize_images=False,
                  optimizer_class=th.optim.RMSprop, optimizer_kwargs=rmsprop)  # fmt: skip
    return dict(kwargs, layer_norm=True) if layer_norm else kwargs


def minatar_env():
    import gymnasium as gym

    from sb3_tedqn.minatar import register_minatar_envs

    assert register_minatar_envs()
    return make_vec_env(lambda: gym.make("MinAtar/Breakout-v1"), n_envs=1, seed=2)


@pytest.mark.parametrize("ours", ["dqn", "tedqn_k1"])
def test_k1_on_minatar_cnn_is_sb3_dqn_bit_for_bit(ours):
    """CnnPolicy with MinAtarCNN and the MinAtar baseline's centered RMSprop: parameters, optimizer state, replay
    buffer, what a callback reads at each step and a greedy evaluation, the same as SB3's DQN, on the lean path."""
    reference = SB3DQN("CnnPolicy", minatar_env(), policy_kwargs=minatar_policy_kwargs(), **MINATAR_KWARGS)
    seen_reference = LocalsReader()
    reference.learn(1_500, callback=seen_reference)
    cls_kwargs = dict(n_targets=1, target_mix={"dqn": 1.0}) if ours == "tedqn_k1" else {}
    cls = TEDQN if ours == "tedqn_k1" else DQN
    model = cls("CnnPolicy", minatar_env(), policy_kwargs=minatar_policy_kwargs(), **cls_kwargs, **MINATAR_KWARGS)
    seen = LocalsReader()
    model.learn(1_500, callback=seen)
    assert lean_paths(model) == {"modes": True, "clip": True, "optimizer": True, "forward": True}
    assert model._n_updates == reference._n_updates > 0
    for name in ("q_net", "q_net_target"):
        state_a, state_b = getattr(reference, name).state_dict(), getattr(model, name).state_dict()
        assert state_a.keys() == state_b.keys() and all(th.equal(state_a[k], state_b[k]) for k in state_a), name
    for state_a, state_b in zip(reference.policy.optimizer.state_dict()["state"].values(),
                                model.policy.optimizer.state_dict()["state"].values(), strict=True):  # fmt: skip
        assert all(th.equal(state_a[k], state_b[k]) for k in state_a)
    for field in ("observations", "actions", "rewards", "dones"):
        assert np.array_equal(getattr(reference.replay_buffer, field), getattr(model.replay_buffer, field)), field
    assert seen.seen == seen_reference.seen
    evaluations = [evaluate_policy(m, minatar_env(), n_eval_episodes=2, deterministic=True) for m in (reference, model)]
    assert evaluations[0] == evaluations[1]


@pytest.mark.parametrize("layer_norm", [False, True])
def test_forward_is_the_modules_forward_on_minatar_cnn(layer_norm):
    """MinAtarCNN's lean pass: the same outputs and gradients as calling the network, on MinAtar's 0/1 frames."""
    policy_kwargs = minatar_policy_kwargs(layer_norm)
    model = TEDQN("CnnPolicy", minatar_env(), n_targets=1, buffer_size=100, policy_kwargs=policy_kwargs, seed=0)
    net = model.q_net
    assert lean_paths(model)["forward"]
    obs = th.rand(32, 10, 10, 4) > 0.7  # MinAtar's observations are booleans, channels last
    assert_forward_is_the_modules(net, obs)


def test_a_changed_minatar_cnn_takes_its_own_forward():
    """Control: a MinAtarCNN whose convolution pads by reflection, or whose activation was replaced after the plan
    was made, takes the module call (the lean pass would compute another function)."""
    model = TEDQN("CnnPolicy", minatar_env(), n_targets=1, buffer_size=100, policy_kwargs=minatar_policy_kwargs(), seed=0)
    obs = th.rand(4, 10, 10, 4) > 0.5
    lean.forward(model.q_net, obs)  # the plan is made
    model.q_net.features_extractor.conv[1] = nn.Tanh()
    assert th.equal(lean.forward(model.q_net, obs), model.q_net(obs))
    other = TEDQN("CnnPolicy", minatar_env(), n_targets=1, buffer_size=100, policy_kwargs=minatar_policy_kwargs(), seed=0)
    other.q_net.features_extractor.conv[0].padding_mode = "reflect"
    assert not lean_paths(other)["forward"]


def test_a_hook_on_minatar_cnns_conv_sequential_or_a_new_one_takes_the_module_call():
    """The Sequential that holds MinAtarCNN's convolution is part of the plan: a forward hook on it (here one that
    zeroes its output), or the Sequential replaced by another of the same modules carrying one, makes the lean pass
    give way to the module call; lean_paths says which runs. Control: the hook changes the network's output."""
    model = TEDQN("CnnPolicy", minatar_env(), n_targets=1, buffer_size=100, policy_kwargs=minatar_policy_kwargs(), seed=0)
    obs = th.rand(4, 10, 10, 4) > 0.5
    plain = lean.forward(model.q_net, obs)  # the plan is made
    assert lean_paths(model)["forward"]
    extractor = model.q_net.features_extractor
    handle = extractor.conv.register_forward_hook(lambda module, args, out: th.zeros_like(out))
    assert not th.equal(model.q_net(obs), plain)  # control: the hook matters
    assert th.equal(lean.forward(model.q_net, obs), model.q_net(obs)) and not lean_paths(model)["forward"]
    handle.remove()
    assert th.equal(lean.forward(model.q_net, obs), plain) and lean_paths(model)["forward"]
    extractor.conv = nn.Sequential(*extractor.conv)  # the same three modules in a new container
    assert not lean_paths(model)["forward"]
    extractor.conv.register_forward_hook(lambda module, args, out: th.zeros_like(out))
    assert th.equal(lean.forward(model.q_net, obs), model.q_net(obs))
