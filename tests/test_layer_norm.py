"""
LayerNorm in the Q-network (``policy_kwargs=dict(layer_norm=True)``), against references written out here from
the weights: Linear -> LayerNorm -> ReLU per hidden layer, as PQN places it; every member of the batched target
ensemble against that member evaluated alone; save / load, checkpoints and the zoo keys. Controls: a reference
without the normalisation, and one with another member's LayerNorm parameters, do not match.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn
from torch.func import functional_call

from sb3_tedqn import ADQN, DDQN, DQN, DSN, EDQN, TEDQN, ResumableCheckpointCallback

ALGOS = [TEDQN, DQN, DDQN, DSN, EDQN, ADQN]


def _layer_norm_by_hand(x, weight, bias, eps=1e-5):
    """LayerNorm over the last dimension: (x - mean) / sqrt(biased variance + eps) * weight + bias."""
    mean = x.mean(dim=-1, keepdim=True)
    variance = ((x - mean) ** 2).mean(dim=-1, keepdim=True)
    return (x - mean) / th.sqrt(variance + eps) * weight + bias


def _mlp_by_hand(params, prefix, obs, n_hidden, normalise=True):
    """The Q-values of a [hidden] * n_hidden MLP head with LayerNorm, from its parameters (a name -> tensor map)."""
    hidden, index = obs, 0
    for _ in range(n_hidden):
        hidden = hidden @ params[f"{prefix}{index}.weight"].T + params[f"{prefix}{index}.bias"]
        if normalise:
            hidden = _layer_norm_by_hand(hidden, params[f"{prefix}{index + 1}.weight"], params[f"{prefix}{index + 1}.bias"])
        hidden = th.relu(hidden)
        index += 3
    return hidden @ params[f"{prefix}{index}.weight"].T + params[f"{prefix}{index}.bias"]


def _perturb(module, scale=0.3):
    """Move every parameter (the LayerNorm gains and biases included, which start at 1 and 0) off its start."""
    with th.no_grad():
        for parameter in module.parameters():
            parameter.add_(th.randn_like(parameter) * scale)


@pytest.mark.parametrize("algo", ALGOS)
def test_the_forward_pass_is_linear_layer_norm_relu(algo):
    model = algo("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm=True, net_arch=[32, 16]), seed=0)
    layers = list(model.q_net.q_net)
    assert [type(layer) for layer in layers] == [nn.Linear, nn.LayerNorm, nn.ReLU] * 2 + [nn.Linear]
    _perturb(model.q_net)
    params = dict(model.q_net.named_parameters())
    obs = th.randn(20, 4)
    reference = _mlp_by_hand(params, "q_net.", obs, n_hidden=2)
    assert th.allclose(model.q_net(obs), reference, atol=1e-5)
    # control: the same weights without the normalisation give other values
    assert not th.allclose(model.q_net(obs), _mlp_by_hand(params, "q_net.", obs, n_hidden=2, normalise=False), atol=1e-2)


def test_off_by_default_and_the_same_initial_linear_weights():
    """Without the option the network is SB3's; with it, the linear layers start from the same random draws."""
    plain = TEDQN("MlpPolicy", "CartPole-v1", seed=3)
    normed = TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm=True), seed=3)
    assert not any(isinstance(layer, nn.LayerNorm) for layer in plain.q_net.modules())
    plain_linear = [layer for layer in plain.q_net.q_net if isinstance(layer, nn.Linear)]
    normed_linear = [layer for layer in normed.q_net.q_net if isinstance(layer, nn.Linear)]
    for a, b in zip(plain_linear, normed_linear, strict=True):
        assert th.equal(a.weight, b.weight) and th.equal(a.bias, b.bias)


def test_dueling_with_layer_norm():
    model = TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(dueling=True, layer_norm=True, net_arch=[32]), seed=0)
    _perturb(model.q_net)
    params = dict(model.q_net.named_parameters())
    obs = th.randn(10, 4)
    hidden = obs @ params["q_net.0.weight"].T + params["q_net.0.bias"]
    hidden = th.relu(_layer_norm_by_hand(hidden, params["q_net.1.weight"], params["q_net.1.bias"]))
    out = hidden @ params["q_net.3.weight"].T + params["q_net.3.bias"]  # V then A
    value, advantages = out[:, :1], out[:, 1:]
    assert th.allclose(model.q_net(obs), value + advantages - advantages.mean(dim=1, keepdim=True), atol=1e-5)


def _pushed_ensemble(model, n_members):
    ensemble = model.policy.target_ensemble
    for _ in range(n_members):
        _perturb(model.q_net_target)
        ensemble.push(model.q_net_target)
    return ensemble


@pytest.mark.parametrize("dueling", [False, True])
def test_the_batched_ensemble_evaluates_each_member_with_its_own_layer_norm(dueling):
    model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=3, buffer_size=100, seed=0,
                  policy_kwargs=dict(layer_norm=True, dueling=dueling, net_arch=[32, 32]))  # fmt: skip
    ensemble = _pushed_ensemble(model, 3)
    assert ensemble._mlp is not None  # the hand-batched path, not vmap
    stacked = ensemble.stacked()
    assert stacked["q_net.1.weight"].shape == (3, 32)  # one LayerNorm gain per member
    obs = th.randn(7, 4)
    together = ensemble(obs)
    for slot in range(3):
        alone = functional_call(ensemble.template, ensemble.member_state(slot), (obs,))
        assert th.allclose(together[slot], alone, atol=1e-5)
        if not dueling:
            by_hand = _mlp_by_hand(ensemble.member_state(slot), "q_net.", obs, n_hidden=2)
            assert th.allclose(together[slot], by_hand, atol=1e-5)
    # control: member 0's values with member 1's LayerNorm parameters are not member 0's
    mixed = dict(ensemble.member_state(0))
    mixed["q_net.1.weight"] = ensemble.member_state(1)["q_net.1.weight"]
    assert not th.allclose(functional_call(ensemble.template, mixed, (obs,)), together[0], atol=1e-3)


def test_multi_input_and_cnn_policies_put_layer_norm_in_the_head():
    env = DummyVecEnv([lambda: BitFlippingEnv(n_bits=4, continuous=False, max_steps=4)])
    model = TEDQN("MultiInputPolicy", env, n_targets=2, buffer_size=100, seed=0,
                  policy_kwargs=dict(layer_norm=True, net_arch=[16]))  # fmt: skip
    assert [type(layer) for layer in model.q_net.q_net] == [nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear]
    model.learn(200)
    image_env = DummyVecEnv([lambda: gym.wrappers.TransformObservation(
        gym.make("CartPole-v1"), lambda o: np.zeros((36, 36, 1), np.uint8),
        gym.spaces.Box(0, 255, (36, 36, 1), np.uint8))])  # fmt: skip
    cnn = TEDQN("CnnPolicy", image_env, n_targets=3, buffer_size=100, seed=0,
                policy_kwargs=dict(layer_norm=True, net_arch=[32]))  # fmt: skip
    assert [type(layer) for layer in cnn.q_net.q_net] == [nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear]
    ensemble = _pushed_ensemble(cnn, 3)
    obs = th.randint(0, 255, (4, 1, 36, 36)).float()
    together = ensemble(obs)
    for slot in range(3):
        assert th.allclose(together[slot], functional_call(ensemble.template, ensemble.member_state(slot), (obs,)), atol=1e-5)


def test_a_head_without_hidden_layer_warns():
    with pytest.warns(UserWarning, match="no hidden layer"):
        TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm=True, net_arch=[]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm=True))


def test_a_non_bool_is_refused():
    with pytest.raises(ValueError, match="layer_norm"):
        TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm="yes"))


def test_save_load_and_checkpoint_resume(tmp_path):
    kwargs = dict(n_targets=3, learning_starts=100, buffer_size=2_000, batch_size=32, target_update_interval=50,
                  policy_kwargs=dict(net_arch=[16], layer_norm=True), seed=0)  # fmt: skip
    full = TEDQN("MlpPolicy", "CartPole-v1", **kwargs)
    full.learn(1_000)
    full.save(tmp_path / "model.zip")
    loaded = TEDQN.load(tmp_path / "model.zip")
    assert loaded.policy.layer_norm
    obs = th.randn(5, 4)
    assert th.equal(loaded.q_net(obs), full.q_net(obs))
    assert th.equal(loaded.policy.target_ensemble(obs), full.policy.target_ensemble(obs))
    run = TEDQN("MlpPolicy", "CartPole-v1", **kwargs)
    run.learn(1_000, callback=ResumableCheckpointCallback(400, str(tmp_path / "checkpoints")))
    resumed = TEDQN.load_checkpoint(str(tmp_path / "checkpoints"), env=run.get_env())
    assert resumed.policy.layer_norm and 400 <= resumed.num_timesteps < 1_000
    resumed.resume(callback=ResumableCheckpointCallback(400, str(tmp_path / "checkpoints")))
    for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values(), strict=True):
        assert th.equal(a, b)


def test_layer_norm_key_from_yaml_params_and_grid_variants(tmp_path):
    from rl_zoo3 import exp_manager

    from sb3_tedqn.cli import prepare_train_argv
    from sb3_tedqn.compare.grid import GridSpec, run_entry, validate_grid
    from sb3_tedqn.zoo import register
    from sb3_tedqn.zoo.hyperparams import hyperparams_file, resolve_entry, validate_hyperparams
    from sb3_tedqn.zoo.registry import ZOO_ALGOS

    register()
    argv = prepare_train_argv(["--algo", "dqn", "--env", "CartPole-v1", "-params", "layer_norm:True"])
    assert "layer_norm:True" not in argv
    from_params = yaml.safe_load(open(argv[argv.index("-conf") + 1]))["CartPole-v1"]
    grid = GridSpec(env="CartPole-v1", algos=("tedqn@layer_norm=true",), seeds=(0,), n_timesteps=1_000)
    validate_grid(grid)
    from_variant = run_entry(grid, "tedqn@layer_norm=true", str(tmp_path))
    entry = yaml.safe_load(hyperparams_file("tedqn").read_text())["CartPole-v1"]
    path = tmp_path / "tedqn.yml"
    path.write_text(yaml.safe_dump({"CartPole-v1": {**entry, "layer_norm": True}}))
    from_file = resolve_entry(validate_hyperparams(path, ZOO_ALGOS["tedqn"], "CartPole-v1"))
    for resolved in (from_params, from_variant, from_file):
        assert "layer_norm" not in resolved
        policy_kwargs = eval(resolved["policy_kwargs"], vars(exp_manager)) if isinstance(
            resolved["policy_kwargs"], str) else resolved["policy_kwargs"]  # fmt: skip
        assert policy_kwargs["layer_norm"] is True and policy_kwargs["net_arch"] == [64, 64]
    path.write_text(yaml.safe_dump({"CartPole-v1": {**entry, "layer_norm": 1}}))
    with pytest.raises(ValueError, match="layer_norm"):
        validate_hyperparams(path, ZOO_ALGOS["tedqn"], "CartPole-v1")
