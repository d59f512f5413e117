"""A VecEnv's state (its wrappers, the base VecEnv, every sub-env), saved and put back into a fresh env of the same make."""

import warnings
from collections.abc import Callable
from typing import Any

import cloudpickle
import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from sb3_tedqn.checkpoint.episodes import _start_recording
from sb3_tedqn.checkpoint.sub_env import _restore_sub_env, _sub_env_state_or_error
from sb3_tedqn.checkpoint.workers import _in_workers


def _picklable_attributes(obj: Any, skip: set[str]) -> dict[str, bytes]:
    state = {}
    for name, value in vars(obj).items():
        if name in skip:
            continue
        try:
            state[name] = cloudpickle.dumps(value)
        except Exception:  # a handle (file, window, process): left as the new object has it
            continue
    return state


_VEC_SKIP = {"venv", "envs", "class_attributes", "observation_space", "action_space", "results_writer", "remotes",
             "work_remotes", "processes"}  # fmt: skip


def start_recording(venv: VecEnv, seed: int | None = None) -> None:
    """
    Record the episodes of ``venv``'s sub-envs that pickle as new envs (EzPickle), so that every checkpoint can
    replay them. With ``seed``, just after the VecEnv's first reset (seeded ``seed + index``), the episodes under
    way are recorded too; otherwise recording starts with each sub-env's next reset.
    """
    base: VecEnv = venv
    while isinstance(base, VecEnvWrapper):
        base = base.venv
    seeds = [None if seed is None else seed + index for index in range(base.num_envs)]
    if isinstance(base, DummyVecEnv):
        for env, env_seed in zip(base.envs, seeds, strict=True):
            _start_recording(env, env_seed)
    elif isinstance(base, SubprocVecEnv):
        _in_workers(base, "record", [{"seed": env_seed} for env_seed in seeds])


def vec_env_state(venv: VecEnv) -> dict[str, Any] | None:
    """Everything needed to put a VecEnv back where it was, or None (with a warning) where that is not possible."""
    layers = []
    base: VecEnv = venv
    while isinstance(base, VecEnvWrapper):
        layers.append({"class": type(base).__name__, "attributes": _picklable_attributes(base, _VEC_SKIP)})
        base = base.venv
    if not isinstance(base, (DummyVecEnv, SubprocVecEnv)):
        warnings.warn(f"{type(base).__name__} cannot be checkpointed; a resumed run resets it.", stacklevel=3)
        return None
    try:
        # a SubprocVecEnv's sub-envs are pickled in their worker processes and sent back
        sub_envs = (
            [_sub_env_state_or_error(env) for env in base.envs] if isinstance(base, DummyVecEnv) else _in_workers(base, "save")
        )
        for sub_env in sub_envs:
            if isinstance(sub_env, Exception):
                raise sub_env
    except Exception as error:  # an env with C handles (some simulators): resumed runs start new episodes
        warnings.warn(f"The env could not be pickled ({error!r}); a resumed run resets it.", stacklevel=3)
        return None
    return {"layers": layers, "base": _picklable_attributes(base, _VEC_SKIP), "sub_envs": sub_envs,
            "class": type(base).__name__}  # fmt: skip


def restore_vec_env_state(venv: VecEnv, state: dict[str, Any] | None) -> bool:
    """Put ``venv`` (a fresh env of the same make) back into the saved state; False where it could not be."""
    if state is None:
        return False
    layer: VecEnv = venv
    for saved in state["layers"]:
        if type(layer).__name__ != saved["class"]:
            raise ValueError(f"The env's wrappers differ from the checkpoint's: {type(layer).__name__} != {saved['class']}")
        vars(layer).update({name: cloudpickle.loads(value) for name, value in saved["attributes"].items()})
        layer = layer.venv  # type: ignore[attr-defined]
    kind = state.get("class", "DummyVecEnv")
    if type(layer).__name__ != kind or layer.num_envs != len(state["sub_envs"]):  # type: ignore[attr-defined]
        raise ValueError(f"The env ({layer}) is not a {kind} with {len(state['sub_envs'])} envs, as the checkpoint's")
    vars(layer).update({name: cloudpickle.loads(value) for name, value in state["base"].items()})
    if isinstance(layer, SubprocVecEnv):
        _in_workers(layer, "restore", state["sub_envs"])
        return True
    assert isinstance(layer, DummyVecEnv)
    layer.envs = [_restore_sub_env(old, saved) for old, saved in zip(layer.envs, state["sub_envs"], strict=True)]
    return True


def _constant(env: gym.Env) -> Callable[[], gym.Env]:
    return lambda: env


def _rebuild_env(saved: dict[str, Any]) -> VecEnv:
    if saved.get("class", "DummyVecEnv") != "DummyVecEnv":
        raise ValueError(f"This checkpoint's env is a {saved['class']}: pass env= (a fresh env of the same make)")
    if saved["layers"]:
        raise ValueError("This checkpoint's env has VecEnv wrappers: pass env= (a fresh env of the same make)")
    venv = DummyVecEnv([_constant(cloudpickle.loads(sub["env"])) for sub in saved["sub_envs"]])
    vars(venv).update({name: cloudpickle.loads(value) for name, value in saved["base"].items()})
    return venv
