"""The optional compiled train step (``compile_train_step=True``): equal to the eager step within tolerance."""

import copy

import numpy as np
import pytest
import torch as th
import torch._dynamo
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN

MIX = {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3}


def make(compile_train_step, **kwargs):
    model = TEDQN(
        "MlpPolicy",
        "CartPole-v1",
        n_targets=3,
        target_mix=MIX,
        learning_starts=1500,
        buffer_size=2000,
        batch_size=32,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
        compile_train_step=compile_train_step,
        **kwargs,
    )
    model.learn(1500)  # fills the buffer with random actions, no gradient step
    return model


def train_rounds(model, rounds, eps_values=None):
    """A few train() calls on seeded batches, with a DQN target update + snapshot push after each."""
    losses = []
    for r in range(rounds):
        np.random.seed(r)
        model._current_progress_remaining = 1.0 - r / rounds  # moves a learning-rate schedule
        model.exploration_rate = 0.05 if eps_values is None else eps_values[r]
        model.train(gradient_steps=10, batch_size=32)
        losses.append(model.logger.name_to_value["train/loss"])
        model.q_net_target.load_state_dict(model.q_net.state_dict())
        model.policy.target_ensemble.push(model.q_net_target)
    return losses


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_compiled_step_equals_eager_step():
    eager = make(False)
    compiled = make(True)
    compiled.replay_buffer = copy.deepcopy(eager.replay_buffer)
    # some rows whose next action is unknown, so the compiled branch-free sarsa fallback is exercised
    assert not compiled.replay_buffer.next_action_valid[:1500].all()
    start = copy.deepcopy(eager.policy.state_dict())
    eps = [0.3, 0.2, 0.1, 0.05, 0.05, 0.02]

    eager_losses = train_rounds(eager, 6, eps)
    compiled_losses = train_rounds(compiled, 6, eps)
    assert compiled._compiled_step is not None and eager._compiled_step is None

    np.testing.assert_allclose(compiled_losses, eager_losses, rtol=1e-4, atol=1e-6)
    floats = [k for k, v in start.items() if isinstance(v, th.Tensor) and v.is_floating_point()]
    moved = max((eager.policy.state_dict()[k] - start[k]).abs().max().item() for k in floats)
    assert moved > 1e-3, "training did not move the parameters: the comparison would be vacuous"
    for key, value in eager.policy.state_dict().items():
        other = compiled.policy.state_dict()[key]
        if key in floats:
            th.testing.assert_close(other, value, rtol=1e-4, atol=1e-5, msg=key)
        else:
            assert other == value if isinstance(value, dict) else th.equal(other, value), key


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_compiled_step_does_not_recompile_when_schedules_move():
    model = make(True, learning_rate=lambda progress: 1e-3 * progress)
    train_rounds(model, 2)  # the first calls compile (a second one for the learning rate, then symbolic)
    before = model.policy.optimizer.param_groups[0]["lr"]
    with torch._dynamo.config.patch(error_on_recompile=True):
        train_rounds(model, 3, eps_values=[0.5, 0.25, 0.1])
    after = model.policy.optimizer.param_groups[0]["lr"]
    assert after != before  # the schedule moved the learning rate under the compiled optimizer step


def test_compile_argument_is_checked():
    with pytest.raises(ValueError, match="compile_train_step"):
        TEDQN("MlpPolicy", "CartPole-v1", compile_train_step="yes")


def test_compiled_model_saves_and_loads(tmp_path):
    model = make(True)
    train_rounds(model, 1)
    model.save(tmp_path / "model.zip")  # the compiled functions are not saved
    loaded = TEDQN.load(tmp_path / "model.zip", env=model.get_env())
    assert loaded.compile_train_step is True
    loaded.set_logger(configure(None, []))
    loaded.replay_buffer = model.replay_buffer
    train_rounds(loaded, 1)
    assert loaded._compiled_step is not None
