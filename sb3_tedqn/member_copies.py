"""
A warning when the K target snapshots can only be copies of one network.

A snapshot is pushed at each target update, every ``max(target_update_interval // n_envs, 1)`` calls of
``env.step``; the online network changes only in a gradient phase, every ``train_freq`` calls. Where two or more
target updates fall between two gradient phases (RL Zoo's tuned CartPole-v1 values: ``train_freq=256``,
``target_update_interval=10``), the snapshots pushed in between are the same network, and an ensemble of them
averages copies: TEDQN then trains as DQN (with the sarsa / ddqn blend) at the cost of K forward passes.
"""

import warnings
from typing import Any

from stable_baselines3.common.type_aliases import TrainFrequencyUnit


class EnsembleCopiesWarning(UserWarning):
    """The ensemble's members are copies of one network under these values (filter it like any ``UserWarning``)."""


def updates_per_gradient_phase(model: Any) -> float | None:
    """How many target updates fall between two gradient phases, or None where that is not fixed in advance
    (``train_freq`` counted in episodes, or no gradient step at all)."""
    train_freq = model.train_freq  # SB3's TrainFreq once the model is set up
    if train_freq.unit != TrainFrequencyUnit.STEP or model.gradient_steps == 0:
        return None
    period = max(model.target_update_interval // model.n_envs, 1)
    return train_freq.frequency / period


def copies_message(model: Any) -> str | None:
    """The warning's text where at least two target updates fall between two gradient phases and K > 1."""
    ratio = updates_per_gradient_phase(model)
    if model.n_targets < 2 or ratio is None or ratio < 2:
        return None
    copies = min(int(ratio), model.n_targets)
    who = "all" if copies == model.n_targets else f"{copies} consecutive"
    steps = model.train_freq.frequency * model.n_envs
    return (
        f"{type(model).__name__}: {int(ratio)} target updates fall between two gradient phases "
        f"(target_update_interval={model.target_update_interval}, train_freq={model.train_freq.frequency}, "
        f"n_envs={model.n_envs}), so {who} of the n_targets={model.n_targets} snapshots are copies of one network "
        "and the ensemble averages nothing. Set target_update_interval >= train_freq * n_envs "
        f"(>= {steps} here), or train more often (a smaller train_freq, with gradient_steps scaled down to keep "
        "their ratio), so that each snapshot follows at least one gradient phase."
    )


def warn_if_members_are_copies(model: Any) -> None:
    message = copies_message(model)
    if message is not None:
        warnings.warn(message, EnsembleCopiesWarning, stacklevel=3)
