"""The callbacks' state (EvalCallback's evaluations and best score, its eval env, ...), saved and restored in a resumed run."""

import os
import warnings
from typing import Any

import cloudpickle
import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_tedqn.checkpoint.env_state import restore_vec_env_state, vec_env_state


_CALLBACK_SKIP = {"model", "training_env", "logger", "parent", "locals", "globals", "pbar"}


def _callbacks_in(value: Any) -> list[BaseCallback]:
    """The callbacks an attribute holds: itself, or the callbacks of a list / tuple."""
    if isinstance(value, BaseCallback):
        return [value]
    if isinstance(value, (list, tuple)):
        return [item for item in value if isinstance(item, BaseCallback)]
    return []


def _children(callback: BaseCallback) -> list[BaseCallback]:
    return [child for name in sorted(vars(callback)) for child in _callbacks_in(getattr(callback, name))]


def flatten_callbacks(root: BaseCallback) -> list[BaseCallback]:
    """Every callback of a tree, depth first, without the containers (CallbackList), the progress bar and the
    restorer, so that ``[a, b]`` and ``CallbackList([a, b])`` match."""
    found: list[BaseCallback] = []
    seen: set[int] = set()

    def walk(callback: BaseCallback) -> None:
        if id(callback) in seen:
            return
        seen.add(id(callback))
        if not isinstance(callback, (CallbackList, ProgressBarCallback, _RestoreCallbacks)):
            found.append(callback)
        for child in _children(callback):
            walk(child)

    walk(root)
    return found


def _callback_state(callback: BaseCallback) -> dict[str, Any]:
    state: dict[str, Any] = {}
    for name, value in vars(callback).items():
        if name in _CALLBACK_SKIP or isinstance(value, (str, os.PathLike, BaseAlgorithm, gym.Env)) or _callbacks_in(value):
            continue  # paths come from the new callback; a plain gym.Env is the callback's own, reseeded copy
        if isinstance(value, VecEnv):
            state[name] = ("vec_env", vec_env_state(value))
            continue
        try:
            state[name] = ("value", cloudpickle.dumps(value))
        except Exception:
            continue
    return state


def callback_states(root: BaseCallback | None) -> list[tuple[str, dict[str, Any]]]:
    return [] if root is None else [(type(cb).__name__, _callback_state(cb)) for cb in flatten_callbacks(root)]


def restore_callback_states(root: BaseCallback, states: list[tuple[str, dict[str, Any]]]) -> None:
    callbacks = flatten_callbacks(root)
    names = [type(callback).__name__ for callback in callbacks]
    saved_names = [name for name, _ in states]
    if names != saved_names:
        raise ValueError(
            f"The callbacks given to resume ({names}) are not those of the checkpointed run ({saved_names}): "
            "pass the same callbacks, in the same order."
        )
    for callback, (_, state) in zip(callbacks, states, strict=True):
        for name, (kind, value) in state.items():
            if kind == "vec_env":
                if not restore_vec_env_state(getattr(callback, name), value):
                    message = f"{type(callback).__name__}.{name} could not be restored; it continues as new."
                    warnings.warn(message, stacklevel=2)
            else:
                setattr(callback, name, cloudpickle.loads(value))


class _RestoreCallbacks(BaseCallback):
    """First in a resumed run's callbacks: puts every other callback back into its checkpointed state once they
    have been initialised (``_init_callback`` may reset what it builds)."""

    def __init__(self, states: list[tuple[str, dict[str, Any]]]) -> None:
        super().__init__()
        self.states: list[tuple[str, dict[str, Any]]] | None = states

    def _on_training_start(self) -> None:
        if self.states is not None:
            restore_callback_states(self.locals.get("callback", self), self.states)
            self.states = None

    def _on_step(self) -> bool:
        return True
