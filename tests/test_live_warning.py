"""
``QDiagnosticCallback`` against the bound on true values: ``eval/over_bound`` beside ``eval/heldout_q``, and one
warning, naming the step and what to try, when the held-out max Q passes the bound.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN
from sb3_tedqn.callbacks import QDiagnosticCallback, ValuesOverBoundWarning
from sb3_tedqn.cli import main


def run(tmp_path, algo=SB3DQN, env="CartPole-v1", steps=900, **callback_kwargs):
    """A short run with the callback; what it recorded under eval/, and the warnings it gave."""
    callback = QDiagnosticCallback(eval_freq=300, n_heldout_states=64, n_eval_episodes=1, **callback_kwargs)
    model = algo("MlpPolicy", env, learning_starts=100, target_update_interval=50, seed=0, buffer_size=2_000)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    records: dict[str, list[float]] = {}
    record = model.logger.record

    def recorded(key, value, exclude=None):
        if key.startswith("eval/"):
            records.setdefault(key, []).append(value)
        record(key, value, exclude)

    model.logger.record = recorded
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(steps, callback=callback)
    return callback, records, [w for w in caught if issubclass(w.category, ValuesOverBoundWarning)]


def test_the_bound_comes_from_the_replay_buffer_rewards(tmp_path):
    """CartPole-v1 pays 1 a step: bound 1 / (1 - gamma), computed here by hand for two discounts."""
    for gamma in (0.99, 0.9):
        callback = QDiagnosticCallback(eval_freq=300, n_heldout_states=8, n_eval_episodes=1)
        model = SB3DQN("MlpPolicy", "CartPole-v1", learning_starts=100, gamma=gamma, buffer_size=2_000)
        model.learn(350, callback=callback)
        bound = callback.bound()
        assert bound is not None and abs(bound.value - 1 / (1 - gamma)) < 1e-9 and bound.r_max == 1.0


def test_a_shaped_reward_gives_no_bound():
    class Shaped(gym.RewardWrapper):
        def reward(self, reward):
            return float(reward) + float(self.unwrapped.state[0])  # many distinct values

    callback = QDiagnosticCallback(eval_freq=300, n_heldout_states=8, n_eval_episodes=1, env_id="CartPole-v1")
    model = SB3DQN("MlpPolicy", Shaped(gym.make("CartPole-v1")), learning_starts=100, buffer_size=2_000)
    model.learn(350, callback=callback)
    assert callback.bound() is None


def test_over_bound_is_logged_and_warned_once(tmp_path):
    # the same run twice (same seed: the callback does not change the training), first with a bound no value
    # reaches, then with one between its first and last held-out values
    _, quiet, none = run(tmp_path / "quiet", value_bound=1e9)
    assert none == [] and quiet["eval/over_bound"] == [0, 0, 0]  # the control: never over, never warned
    first, last = quiet["eval/heldout_q"][0], quiet["eval/heldout_q"][-1]
    assert first != last
    bound = (first + last) / 2
    callback, records, warned = run(tmp_path, value_bound=bound)
    assert records["eval/heldout_q"] == quiet["eval/heldout_q"]
    over = records["eval/over_bound"]
    assert over == [int(q > bound) for q in records["eval/heldout_q"]]  # the rule, recomputed from the logged values
    assert 0 in over and 1 in over
    [warning] = warned  # once, however many evaluations are over
    step = 300 * (over.index(1) + 1)
    assert callback.warned_at == step
    assert f"At step {step} " in str(warning.message) and f"bound on true values {bound:.1f}" in str(warning.message)
    assert "sb3-tedqn train --algo tedqn --env CartPole-v1" in str(warning.message)  # a DQN run: TEDQN next
    assert records["eval/value_bound"] == [bound] * 3


def test_without_a_bound_nothing_is_logged_against_it(tmp_path):
    class Shaped(gym.RewardWrapper):
        def reward(self, reward):
            return float(reward) + float(self.unwrapped.state[0])

    _, records, warned = run(tmp_path, env=Shaped(gym.make("CartPole-v1")), env_id="CartPole-v1")
    assert "eval/over_bound" not in records and len(records["eval/heldout_q"]) == 3 and warned == []


@pytest.mark.parametrize("recommended", [True, False], ids=["recommended", "tedqn-defaults"])
def test_an_ensemble_over_the_bound_is_told_what_diagnose_tells_the_same_run(tmp_path, capsys, recommended):
    """One rule for both: the live warning's advice and `sb3-tedqn diagnose`'s on the saved run, over the bound in
    each (a bound below every value: --r-max 0 gives 0)."""
    import json

    class Recommended(TEDQN):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, target_decay=0.2, policy_kwargs=dict(layer_norm=True), **kwargs)

    callback, _, [warning] = run(tmp_path, algo=Recommended if recommended else TEDQN, value_bound=-1e9)
    callback.model.save(tmp_path / "model.zip")
    main(["diagnose", str(tmp_path / "model.zip"), "--env", "CartPole-v1", "--r-max", "0", "--json"])
    diagnosis = json.loads(capsys.readouterr().out)
    assert diagnosis["verdict"] == "over_bound"
    assert str(warning.message).split("diverging. ")[1] == f"{diagnosis['advice']} Next: {diagnosis['next']}"
    assert ("the recommended setting" in diagnosis["run"]) == recommended  # control: two kinds of run, two advices


def test_a_single_target_run_of_another_class_gets_the_advice_that_fits_it(tmp_path):
    """DQN + LayerNorm and DDQN over the bound are not told DQN's fix: DQN + LayerNorm is told TEDQN's defaults, DDQN
    the recommended setting; control: this package's DQN (SB3's maths) gets DQN's, as SB3's DQN does."""
    from sb3_tedqn import DDQN, DQN

    class DQNLayerNorm(DQN):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, policy_kwargs=dict(layer_norm=True), **kwargs)

    _, _, [plain] = run(tmp_path / "dqn", algo=DQN, value_bound=-1e9)
    _, _, [sb3] = run(tmp_path / "sb3", value_bound=-1e9)
    assert str(plain.message).split("diverging. ")[1] == str(sb3.message).split("diverging. ")[1]
    _, _, [ln] = run(tmp_path / "ln", algo=DQNLayerNorm, value_bound=-1e9)
    assert "This DQN + LayerNorm run" in str(ln.message) and "TEDQN with its defaults" in str(ln.message)
    assert "Next: sb3-tedqn train --algo tedqn --env CartPole-v1" in str(ln.message)
    _, _, [ddqn] = run(tmp_path / "ddqn", algo=DDQN, value_bound=-1e9)
    assert "This DDQN run" in str(ddqn.message) and "layer_norm:True target_decay:0.2" in str(ddqn.message)


def test_from_a_zoo_yaml_entry(tmp_path, capsys):
    """The callback, with a bound (one every value passes), from an RL Zoo YAML entry: the run warns and logs
    over_bound to tensorboard."""
    entry = {
        "n_timesteps": 600,
        "policy": "MlpPolicy",
        "learning_starts": 100,
        "buffer_size": 2000,
        "policy_kwargs": "dict(net_arch=[16])",
        "callback": [{"sb3_tedqn.callbacks.QDiagnosticCallback": {"eval_freq": 300, "n_heldout_states": 16,
                                                                   "n_eval_episodes": 1, "value_bound": -1000.0}}],
    }  # fmt: skip
    conf = tmp_path / "dqn.yml"
    conf.write_text(yaml.safe_dump({"CartPole-v1": entry}))
    with pytest.warns(ValuesOverBoundWarning, match="passed the bound on true values -1000.0"):
        main(["train", "--algo", "dqn", "--env", "CartPole-v1", "-conf", str(conf), "-f", str(tmp_path / "logs"),
              "--eval-freq", "-1", "-tb", str(tmp_path / "tb"), "--log-interval", "1"])  # fmt: skip
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    [events] = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    accumulator = EventAccumulator(str(events.parent))
    accumulator.Reload()
    over = [scalar.value for scalar in accumulator.Scalars("eval/over_bound")]
    assert over and set(over) <= {0.0, 1.0} and max(over) == 1.0
    assert np.isfinite([s.value for s in accumulator.Scalars("eval/heldout_q")]).all()


def test_a_nan_value_is_over_the_bound_in_the_warning_in_diagnose_and_in_the_report(tmp_path, monkeypatch):
    """A network whose values went NaN has diverged: the live warning, the rules `diagnose` applies and the
    report's count all say over; control: a finite value under the bound is under in each."""
    import sb3_tedqn.callbacks as callbacks
    from sb3_tedqn import instability
    from sb3_tedqn.compare.report import q_summary

    bound = instability.Bound(100.0, 1.0, "test")
    nan = float("nan")
    assert instability.over_bound(nan, bound) and instability.overestimating(nan, 5.0)
    assert not instability.over_bound(99.0, bound) and not instability.overestimating(5.0, 5.0)
    run_ = {"q": {"timesteps": [0.0], "heldout_q": [nan], "predicted_q": [0.0], "discounted_return": [0.0]}}
    assert q_summary({"dqn": [run_]})["dqn"]["heldout_q_peak"][0] > bound.value
    monkeypatch.setattr(callbacks, "max_q", lambda policy, obs: np.full(len(obs), nan))
    _, records, [warning] = run(tmp_path, value_bound=100.0)
    assert records["eval/over_bound"] == [1, 1, 1] and "held-out max Q (nan)" in str(warning.message)
