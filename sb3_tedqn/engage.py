"""
A TEDQN that trains as DQN until its own run shows that it needs the ensemble (``TEDQN(engage=...)``).

Until it engages, every gradient step is DQN's: the target network alone and the max estimator, the same
numbers as ``stable_baselines3.DQN`` with the same random draws (the checks below draw none). The target
snapshots are pushed all along, so that the ensemble holds its K members the moment it engages. Once engaged it
stays engaged for the rest of the run: the ensemble pulls the values back under the bound and the score back
up, and a rule that then switched back would hand the run to the DQN that had just failed.

The checks run at each target update once learning has started, and read only what the run already holds:

- ``"q_bound"``: the values pass what the rewards allow. The signal is the largest max_a Q_target(s', a) over
  the last gradient step's batch; the bound is r_max⁺ / (1 − γ), r_max the largest reward the replay buffer
  holds (after ``VecNormalize``'s reward scaling, where there is one), with a margin of the largest |reward|. A
  check is over the line when signal > bound + margin.
- ``"score_drop"``: the score falls back after it has been learned. The signal is the mean return of the last
  ``WINDOW`` finished training episodes (SB3's ``ep_info_buffer``), against the first such mean of the run and
  the best one since. A check is over the line when the run has gained at least half the first mean's size
  (best − first ≥ |first| / 2, and > 0) and has since lost ``DROP`` of that gain (mean < best − DROP × gain).
  A check with no new finished episode since the last one is not counted.
- ``"either"``: both checks; the first to engage engages.
- ``"q_near_bound"``: the ``q_bound`` signal, over the line already when it passes ``NEAR`` × the bound, where
  the bound is positive (a task with positive rewards). On tasks whose rewards are all ≤ 0 the bound is 0 and the
  rule never engages. It engages before the values pass what the rewards allow, where ``q_bound`` engages after.

A rule engages after ``PATIENCE`` consecutive checks over the line, so one spike does not switch it. Its state
(``model.engage_state``, plain numbers) is saved with the model and in checkpoints, so a resumed run switches at
the same step; ``train/engaged`` is logged with each log dump, and the step at which it engaged is in
``engage_state["engaged_at"]``.
"""

from typing import Any

import numpy as np

RULES = ("q_bound", "score_drop", "either", "q_near_bound")
#: consecutive checks over the line before the ensemble engages
PATIENCE = 3
#: finished training episodes in each mean return (``score_drop``)
WINDOW = 20
#: the share of the gain lost that counts as falling back (``score_drop``)
DROP = 0.5
#: the share of a positive bound that the values must pass (``q_near_bound``)
NEAR = 0.9


def check_engage(value: Any) -> str | None:
    if value is None or value in RULES:
        return value
    raise ValueError(f"`engage` must be None (the ensemble always on) or one of {', '.join(map(repr, RULES))}, got {value!r}")


def new_state() -> dict[str, Any]:
    """A rule's state at the start of a run (JSON-friendly: it is saved with the model)."""
    return {
        "engaged": False,
        "engaged_at": None,
        "reason": None,
        "q_streak": 0,
        "score_streak": 0,
        "q_signal": None,
        "q_bound": None,
        "episodes_checked": 0,
        "first_mean": None,
        "best_mean": None,
        "score_signal": None,
    }


def value_over_bound(model: Any, state: dict[str, Any], near: bool = False) -> bool | None:
    """The ``q_bound`` check: whether the last batch's largest target value passes what the rewards allow (None
    when no gradient step has run since the last check); with ``near``, the ``q_near_bound`` check."""
    member_q = model._engage_batch
    if member_q is None:
        return None
    model._engage_batch = None
    buffer = model.replay_buffer
    rewards = buffer.rewards[: buffer.buffer_size if buffer.full else buffer.pos]
    if model._vec_normalize_env is not None:
        rewards = model._vec_normalize_env.normalize_reward(rewards)
    bound = max(float(rewards.max()), 0.0) / (1.0 - model.gamma)
    state["q_signal"], state["q_bound"] = float(member_q.max()), bound
    if np.isnan(state["q_signal"]):  # a NaN value has diverged (with check_finite=False it reaches here)
        return True
    if near:
        return bound > 0 and state["q_signal"] > NEAR * bound
    return state["q_signal"] > bound + float(np.abs(rewards).max())


def score_fell_back(model: Any, state: dict[str, Any]) -> bool | None:
    """The ``score_drop`` check: whether the mean return of the last ``WINDOW`` training episodes has lost
    ``DROP`` of what the run had gained (None when no episode has finished since the last check, or too few)."""
    if model._episode_num == state["episodes_checked"] or len(model.ep_info_buffer) < WINDOW:
        return None
    state["episodes_checked"] = model._episode_num
    mean = float(np.mean([info["r"] for info in list(model.ep_info_buffer)[-WINDOW:]]))
    if state["first_mean"] is None:
        state["first_mean"] = state["best_mean"] = mean
    state["best_mean"] = max(state["best_mean"], mean)
    state["score_signal"] = mean
    first, best = state["first_mean"], state["best_mean"]
    gain = best - first
    return gain > 0 and gain >= abs(first) / 2 and mean < best - DROP * gain


def _counted(state: dict[str, Any], key: str, over: bool | None) -> bool:
    """Update a streak with one check; whether it reaches ``PATIENCE``."""
    if over is not None:
        state[key] = state[key] + 1 if over else 0
    return state[key] >= PATIENCE


def check(model: Any) -> bool:
    """One check at a target update; whether the ensemble engages now."""
    state, rule = model.engage_state, model.engage
    reason = None
    if rule in ("q_bound", "either") and _counted(state, "q_streak", value_over_bound(model, state)):
        reason = "q_bound"
    if rule == "q_near_bound" and _counted(state, "q_streak", value_over_bound(model, state, near=True)):
        reason = "q_near_bound"
    if rule in ("score_drop", "either") and _counted(state, "score_streak", score_fell_back(model, state)):
        reason = reason or "score_drop"
    if reason is None:
        return False
    state.update(engaged=True, engaged_at=model.num_timesteps, reason=reason)
    if model.verbose >= 1:
        print(f"engage={rule}: the ensemble engages at step {model.num_timesteps} ({reason})")
    return True
