"""The checks of TEDQN's own arguments (each raises a ``ValueError`` naming the argument), and its errors."""

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.type_aliases import Schedule

from sb3_tedqn.targets import ESTIMATORS

#: The default blend: the paper's three estimators with equal weight.
DEFAULT_TARGET_MIX: dict[str, float] = {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3}


class UnsupportedSpaceError(ValueError, AssertionError):
    """
    A space this algorithm cannot handle. A ``ValueError`` with a message that names the argument, and also an
    ``AssertionError``, the exception SB3 raises there, so that code written for SB3's DQN catches it.
    """


def check_n_targets(n_targets: Any) -> int:
    if isinstance(n_targets, bool) or not isinstance(n_targets, (int, np.integer)) or n_targets < 1:
        raise ValueError(f"`n_targets` must be an int >= 1 (the number K of target snapshots), got {n_targets!r}")
    return int(n_targets)


def check_target_decay(target_decay: Any) -> float | Schedule:
    """λ: a float in (0, 1] or a callable of progress remaining (1 -> 0) returning one."""
    if callable(target_decay):
        for progress in (1.0, 0.5, 0.0):
            check_target_decay(float(target_decay(progress)))
        return target_decay
    if isinstance(target_decay, bool) or not isinstance(target_decay, (int, float, np.floating, np.integer)):
        raise ValueError(f"`target_decay` must be a float in (0, 1] or a schedule, got {target_decay!r}")
    if not 0.0 < float(target_decay) <= 1.0 or math.isnan(target_decay):
        raise ValueError(f"`target_decay` (λ) must lie in (0, 1], got {target_decay!r}")
    return float(target_decay)


def check_compile_train_step(compile_train_step: Any) -> bool | dict[str, Any]:
    """False, True, or a mapping of ``torch.compile`` keyword arguments (e.g. ``{"mode": "max-autotune"}``)."""
    if isinstance(compile_train_step, bool):
        return compile_train_step
    if isinstance(compile_train_step, Mapping) and all(isinstance(key, str) for key in compile_train_step):
        return dict(compile_train_step)
    raise ValueError(f"`compile_train_step` must be a bool or a dict of torch.compile arguments, got {compile_train_step!r}")


def check_target_mix(target_mix: Any) -> dict[str, float]:
    """β: estimator name -> weight >= 0, summing to 1. Returns only the estimators of positive weight."""
    if not isinstance(target_mix, Mapping) or len(target_mix) == 0:
        raise ValueError(f"`target_mix` must be a non-empty mapping from {ESTIMATORS} to weights, got {target_mix!r}")
    mix: dict[str, float] = {}
    for name, weight in target_mix.items():
        if name not in ESTIMATORS:
            raise ValueError(f"`target_mix`: unknown estimator {name!r}; accepted: {', '.join(ESTIMATORS)}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating, np.integer)) or not weight >= 0:
            raise ValueError(f"`target_mix[{name!r}]` must be a number >= 0, got {weight!r}")
        if weight > 0:
            mix[name] = float(weight)
    total = sum(mix.values())
    if not math.isclose(total, 1.0, rel_tol=0.0, abs_tol=1e-6):
        raise ValueError(f"`target_mix` weights must sum to 1, got {total} from {dict(target_mix)}")
    return mix


def check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"`{name}` must be a bool, got {value!r}")
    return bool(value)


def check_fixed_arguments(model: Any) -> None:
    """The arguments that a baseline class fixes (``_fixed_arguments``) have its values: a file saved by another
    class of the package does not load into it."""
    for name, value in model._fixed_arguments.items():
        if getattr(model, name) != value:
            raise ValueError(
                f"{type(model).__name__} fixes {name}={value!r}, but this model has {name}={getattr(model, name)!r}: "
                "it was saved by another sb3_tedqn class; load it with that class (or with TEDQN)."
            )
