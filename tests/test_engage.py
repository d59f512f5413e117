"""
``TEDQN(engage=...)``: until its rule engages, the run is SB3's DQN bit for bit (with the ensemble's K, blend and
replay buffer configured all along); the checks compute what their definitions say (reference computations
written out here); a rule engages after its patience, once, and its state travels with saves and checkpoints,
so that a resumed run engages at the same step as an uninterrupted one. Controls: a run that engages is not
DQN's; a checkpoint whose rule state is reset resumes into another run.
"""

import collections
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN, ResumableCheckpointCallback, engage
from tests.test_lean import KWARGS, LocalsReader, assert_same_runs


def engage_pair(rule: str, n_envs: int, steps: int = 2_400):
    """SB3's DQN and a TEDQN with ``engage=rule`` (K = 3, the default blend), each seeing the same envs."""
    reference, seen_reference = (
        SB3DQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs, seed=1), **KWARGS),
        LocalsReader(),
    )
    reference.learn(steps, callback=seen_reference)
    model, seen = TEDQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=n_envs, seed=1), engage=rule, **KWARGS), LocalsReader()
    model.learn(steps, callback=seen)
    return reference, seen_reference, model, seen


@pytest.mark.parametrize(
    ("rule", "n_envs"), [("q_bound", 1), ("score_drop", 1), ("either", 1), ("either", 4), ("q_near_bound", 1)]
)
def test_a_rule_that_never_engages_trains_as_sb3_dqn_bit_for_bit(rule, n_envs):
    """Parameters, optimizer state, replay buffer, callback locals and evaluations equal SB3's DQN's, although the
    model holds K = 3 snapshots, the blend and the next-action buffer it would switch to."""
    run = engage_pair(rule, n_envs)
    model = run[2]
    assert model.n_targets == 3 and set(model.target_mix) == {"dqn", "sarsa", "ddqn"}
    assert not model.engage_state["engaged"]
    if rule in ("q_bound", "either", "q_near_bound"):
        assert model.engage_state["q_signal"] is not None  # its checks ran
    if rule in ("score_drop", "either"):
        assert model.engage_state["episodes_checked"] > 0
    assert len(model.policy.target_ensemble.ages()) == 3  # the snapshots were pushed all along
    assert_same_runs(*run)


def test_control_a_rule_that_engages_is_not_dqn(monkeypatch):
    """The same comparison fails once the rule engages (patience 0: at the first check)."""
    monkeypatch.setattr(engage, "PATIENCE", 0)
    reference, seen_reference, model, seen = engage_pair("q_bound", 1)
    assert model.engage_state["engaged"] and model.engage_state["engaged_at"] == KWARGS["learning_starts"] + 100
    with pytest.raises(AssertionError):
        assert_same_runs(reference, seen_reference, model, seen)


def _model(rewards, member_q, gamma=0.99, episodes=(), episode_num=0):
    buffer = SimpleNamespace(rewards=np.asarray(rewards, dtype=np.float32).reshape(-1, 1), buffer_size=100, full=False,
                             pos=len(rewards))  # fmt: skip
    return SimpleNamespace(
        replay_buffer=buffer, gamma=gamma, _vec_normalize_env=None, _engage_batch=th.as_tensor(member_q),
        ep_info_buffer=collections.deque({"r": r} for r in episodes), _episode_num=episode_num,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("rewards", "largest_q", "over"),
    [
        ([1.0, 1.0, 0.0], 101.5, True),  # CartPole-like: bound 1 / 0.01 = 100, margin 1
        ([1.0, 1.0, 0.0], 100.5, False),  # past the bound, within the margin
        ([-1.0, -1.0, 0.0], 0.9, False),  # Acrobot-like: bound 0, margin 1
        ([-1.0, -1.0, 0.0], 1.1, True),
        ([-1.0, -1.0, -1.0], 0.5, False),  # MountainCar-like: no positive reward, bound 0
        ([0.5, -2.0], 52.5, True),  # bound 0.5 / 0.01 = 50, margin 2 (the largest |reward|)
        ([0.5, -2.0], 51.5, False),
    ],
)
def test_the_value_check_is_the_bound_from_the_buffers_rewards(rewards, largest_q, over):
    member_q = th.tensor([[[0.0, largest_q], [-3.0, -2.0]]])  # [K = 1, batch 2, actions 2]
    state = engage.new_state()
    model = _model(rewards, member_q)
    assert engage.value_over_bound(model, state) is over
    bound = max(max(rewards), 0.0) / (1 - 0.99)
    assert state["q_bound"] == pytest.approx(bound) and state["q_signal"] == pytest.approx(largest_q)
    assert model._engage_batch is None  # read once
    assert engage.value_over_bound(model, state) is None  # no gradient step since: not a check


@pytest.mark.parametrize(
    ("rewards", "largest_q", "over"),
    [
        ([1.0, 1.0, 0.0], 90.5, True),  # bound 100: over 0.9 x 100
        ([1.0, 1.0, 0.0], 89.5, False),
        ([-1.0, -1.0, 0.0], 5.0, False),  # bound 0: never
        ([-1.0, -1.0, -1.0], 5.0, False),
    ],
)
def test_the_near_bound_check_is_a_share_of_a_positive_bound(rewards, largest_q, over):
    state = engage.new_state()
    model = _model(rewards, th.tensor([[[0.0, largest_q], [-3.0, -2.0]]]))
    assert engage.value_over_bound(model, state, near=True) is over
    assert state["q_bound"] == pytest.approx(max(max(rewards), 0.0) / (1 - 0.99))


def test_the_score_check_reads_the_last_window_of_training_returns():
    window = engage.WINDOW
    state = engage.new_state()
    learning = [20.0] * window
    assert engage.score_fell_back(_model([1.0], [[[0.0]]], episodes=learning, episode_num=window), state) is False
    assert state["first_mean"] == state["best_mean"] == 20.0
    assert engage.score_fell_back(_model([1.0], [[[0.0]]], episodes=learning, episode_num=window), state) is None
    learned = learning + [300.0] * window  # the last window's mean: 300, a gain of 280
    assert engage.score_fell_back(_model([1.0], [[[0.0]]], episodes=learned, episode_num=2 * window), state) is False
    assert state["best_mean"] == 300.0
    # fell back: the last 20 returns' mean 155 is below 300 - 0.5 * 280 = 160; 165 is not
    for last, expected in ((165.0, False), (155.0, True)):
        episodes = learned + [last] * window
        assert (
            engage.score_fell_back(_model([1.0], [[[0.0]]], episodes=episodes, episode_num=3 * window + int(last)), state)
            is expected
        )
        assert state["score_signal"] == pytest.approx(np.mean(episodes[-window:]))


def test_a_small_gain_lost_is_not_a_fall_back():
    """Noise around the first level (a gain below half the first mean's size) does not count."""
    state = engage.new_state()
    window = engage.WINDOW
    for number, mean in enumerate((20.0, 28.0, 5.0), start=1):
        assert (
            engage.score_fell_back(_model([1.0], [[[0.0]]], episodes=[mean] * window, episode_num=number * window), state)
            is False
        )


def test_the_rule_engages_after_its_patience_once(monkeypatch):
    """Three consecutive checks over the line engage; one under the line resets the count; a check without news
    counts neither way."""
    answers = iter([True, True, False, True, None, True, True])
    monkeypatch.setattr(engage, "value_over_bound", lambda model, state: next(answers))
    model = SimpleNamespace(engage_state=engage.new_state(), engage="q_bound", num_timesteps=0, verbose=0)
    engaged = []
    for step in range(7):
        model.num_timesteps = step
        engaged.append(engage.check(model))
    assert engaged == [False, False, False, False, False, False, True]
    assert model.engage_state["engaged_at"] == 6 and model.engage_state["reason"] == "q_bound"


def test_an_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="engage"):
        TEDQN("MlpPolicy", "CartPole-v1", engage="always")


def test_engaging_switches_the_step_to_the_ensemble_and_is_logged(monkeypatch, tmp_path):
    """After it engages the train step evaluates all K snapshots and the blend (its logged target is the blend's),
    and ``train/engaged`` goes from 0 to 1 in the logs."""
    monkeypatch.setattr(engage, "value_over_bound", lambda model, state: model.num_timesteps >= 1_500)
    model = TEDQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=1, seed=1), engage="q_bound", **KWARGS)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(2_400, log_interval=1)
    assert model.engage_state["engaged_at"] == 1_500 + 2 * KWARGS["target_update_interval"]
    rows = np.genfromtxt(tmp_path / "progress.csv", delimiter=",", names=True)
    steps, engaged, held = rows["timetotal_timesteps"], rows["trainengaged"], rows["trainn_targets_held"]
    logged = ~np.isnan(engaged)
    assert set(engaged[logged][steps[logged] < 1_600]) == {0.0} and set(engaged[logged][steps[logged] > 1_800]) == {1.0}
    trained = ~np.isnan(held)  # the rows after a gradient step
    assert set(held[trained & (steps < 1_600)]) == {1.0} and set(held[trained & (steps > 1_800)]) == {3.0}


@pytest.mark.parametrize("reset_state", [False, True])
def test_a_resumed_run_engages_at_the_same_step(monkeypatch, tmp_path, reset_state):
    """A checkpoint taken while the rule's count is under way resumes into the uninterrupted run: the same step of
    engagement and the same parameters. Control: the same checkpoint with its rule state reset engages later."""
    th.set_num_threads(1)
    monkeypatch.setattr(engage, "value_over_bound", lambda model, state: model.num_timesteps >= 750)
    kwargs = dict(KWARGS, learning_starts=100, target_update_interval=50, seed=0)

    def env():
        return make_vec_env("CartPole-v1", n_envs=1, seed=0)

    full = TEDQN("MlpPolicy", env(), engage="q_bound", **kwargs)
    full.learn(1_200)
    assert full.engage_state["engaged_at"] == 850  # checks over the line at 750, 800, 850
    run = TEDQN("MlpPolicy", env(), engage="q_bound", **kwargs)
    run.learn(1_200, callback=ResumableCheckpointCallback(800, str(tmp_path)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resumed = TEDQN.load_checkpoint(str(tmp_path), env=env())
    assert resumed.num_timesteps == 800 and resumed.engage_state["q_streak"] == 2 and not resumed.engage_state["engaged"]
    if reset_state:
        resumed.engage_state = engage.new_state()
    resumed.resume(callback=ResumableCheckpointCallback(800, str(tmp_path)))
    assert (resumed.engage_state["engaged_at"] == 850) is not reset_state
    same = [
        th.equal(a, b) for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values(), strict=True)
    ]
    assert all(same) is not reset_state


def test_save_and_load_keep_the_rules_state(tmp_path, monkeypatch):
    monkeypatch.setattr(engage, "PATIENCE", 0)
    model = TEDQN("MlpPolicy", "CartPole-v1", engage="either", **dict(KWARGS, learning_starts=100))
    model.learn(400)
    model.save(tmp_path / "model.zip")
    loaded = TEDQN.load(tmp_path / "model.zip")
    assert loaded.engage == "either" and loaded.engage_state == model.engage_state and loaded.engage_state["engaged"]
    assert loaded._ensemble_on and loaded._mix == loaded.target_mix


def test_a_grid_run_records_whether_and_when_it_engaged(tmp_path):
    """``result.json`` of a grid run gets the engagement read from the final model's saved data; a model without a
    rule gets none."""
    from sb3_tedqn.compare.grid import _engage_record

    model = TEDQN("MlpPolicy", "CartPole-v1", engage="score_drop", **dict(KWARGS, learning_starts=100))
    model.engage_state.update(engaged=True, engaged_at=300, reason="score_drop")  # as a run that engaged leaves it
    model.save(tmp_path / "engaged.zip")
    TEDQN("MlpPolicy", "CartPole-v1").save(tmp_path / "plain.zip")
    assert _engage_record(tmp_path / "engaged.zip") == {"engaged": True, "engaged_at": 300, "reason": "score_drop"}
    assert _engage_record(tmp_path / "plain.zip") is None
    assert _engage_record(tmp_path / "missing.zip") is None


def test_the_report_counts_the_seeds_that_engaged():
    from sb3_tedqn.compare.report import engage_summary

    record = {"engaged": True, "engaged_at": 0, "reason": "q_bound"}
    runs = {
        "dqn": [{}, {}],
        "tedqn@engage=either": [
            {"engage": {**record, "engaged_at": 3_000}},
            {"engage": {**record, "engaged_at": 9_000, "reason": "score_drop"}},
            {"engage": {"engaged": False, "engaged_at": None, "reason": None}},
        ],
    }
    assert engage_summary(runs) == {
        "tedqn@engage=either": {"engaged": 2, "seeds": 3, "steps": [3_000, 9_000], "reasons": {"q_bound": 1, "score_drop": 1}}
    }
