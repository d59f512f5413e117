"""
Optuna samplers for TEDQN's own arguments, on top of rl_zoo3's DQN sampler (same signature as the zoo's).

Each sampler suggests the zoo's DQN hyperparameters, plus, where the algorithm has them:
``n_targets`` (K in 1..10), ``target_decay`` (λ in [0.3, 1]) and the blend β as one raw weight per estimator
in [0, 1], normalised to sum to 1 (all zero falls back to ``dqn``). The converters turn a trial's stored
``params`` back into hyperparameters (``--trial-id`` / best trial), as the zoo's converters do.
"""

from collections.abc import Callable
from typing import Any

import optuna
from rl_zoo3.hyperparams_opt import convert_offpolicy_params, sample_dqn_params

from sb3_tedqn.targets import ESTIMATORS


def _suggest_ensemble(trial: optuna.Trial, n_targets: bool, decay: bool, mix: bool) -> dict[str, Any]:
    params: dict[str, Any] = {}
    if n_targets:
        params["n_targets"] = trial.suggest_int("n_targets", 1, 10)
    if decay:
        params["target_decay"] = trial.suggest_float("target_decay", 0.3, 1.0)
    if mix:
        for name in ESTIMATORS:
            params[f"beta_{name}"] = trial.suggest_float(f"beta_{name}", 0.0, 1.0)
    return params


def _ensemble_from_params(params: dict[str, Any]) -> dict[str, Any]:
    """n_targets, target_decay and target_mix from a trial's raw parameters (the others are left to the zoo)."""
    out: dict[str, Any] = {key: params[key] for key in ("n_targets", "target_decay") if key in params}
    raw = {name: float(params[f"beta_{name}"]) for name in ESTIMATORS if f"beta_{name}" in params}
    if raw:
        total = sum(raw.values())
        out["target_mix"] = {n: w / total for n, w in raw.items() if w > 0} if total > 0 else {"dqn": 1.0}
    return out


def _dqn_part(params: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if not k.startswith("beta_") and k not in ("n_targets", "target_decay")}


def _make(n_targets: bool, decay: bool, mix: bool) -> tuple[Callable[..., dict[str, Any]], Callable[..., dict[str, Any]]]:
    def sampler(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        hyperparams = sample_dqn_params(trial, n_actions, n_envs, additional_args)
        hyperparams.update(_ensemble_from_params(_suggest_ensemble(trial, n_targets, decay, mix)))
        return hyperparams

    def converter(params: dict[str, Any]) -> dict[str, Any]:
        return {**convert_offpolicy_params(_dqn_part(params)), **_ensemble_from_params(params)}

    return sampler, converter


_FLAGS = {
    "tedqn": (True, True, True),
    "dqn": (False, False, False),
    "ddqn": (False, False, False),
    "dsn": (False, False, False),
    "edqn": (False, False, True),
    "adqn": (True, False, False),
    "sb3_dqn": (False, False, False),
}
SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {}
CONVERTERS: dict[str, Callable[..., dict[str, Any]]] = {}
for _key, _flags in _FLAGS.items():
    SAMPLERS[_key], CONVERTERS[_key] = _make(*_flags)
