"""
A ``SubprocVecEnv``'s sub-envs, saved, restored and recorded in their worker processes, through SB3's ``set_attr``
and ``env_method``.
"""

from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_tedqn.checkpoint.episodes import _RECORDER, _EpisodeRecorder, _replay, _start_recording
from sb3_tedqn.checkpoint.sub_env import _restore_sub_env, _sub_env_state_or_error


_WORKER_HOOK = "_sb3_tedqn_checkpoint_hook"


class _InWorker:
    """
    A SubprocVecEnv's sub-env lives in a worker process that SB3 reaches through ``set_attr`` / ``env_method``
    only. This object is set on the sub-env with ``set_attr`` and called with ``env_method``; in the worker it
    finds the env that holds it, then saves (``"save"``: the same state as a DummyVecEnv's sub-env) or restores
    (``"restore"``: the sub-env is put back in place, as the worker keeps its own reference to it) its state.
    """

    def __call__(self, op: str, state: dict[str, Any] | None = None) -> Any:
        env = self._owner()
        delattr(env, _WORKER_HOOK)  # not part of the env's state
        if op == "save":
            return _sub_env_state_or_error(env)  # an error is raised in the main process (here it ends the worker)
        assert state is not None
        if op == "record":
            return _start_recording(env, state["seed"])
        if env.unwrapped is env and state.get("episode") is not None:
            # a bare EzPickle env is replayed in place: its physics holds references to it (Box2D's contact listener)
            if _RECORDER not in vars(env):
                _EpisodeRecorder(env)
            _replay(env, state["episode"])  # recorded again as it is replayed
            return True
        new = _restore_sub_env(env, state)  # the monitor files pass to the new env, the old one is closed
        if type(new) is not type(env):
            raise ValueError(f"The env differs from the checkpoint's: {type(env).__name__} != {type(new).__name__}")
        vars(env).clear()
        vars(env).update(vars(new))
        return True

    def _owner(self) -> gym.Env:
        import gc

        for holder in gc.get_referrers(self):
            if isinstance(holder, gym.Env) and vars(holder).get(_WORKER_HOOK) is self:
                return holder  # (Python >= 3.11 may hold instance attributes without a separate dict)
            if isinstance(holder, dict) and holder.get(_WORKER_HOOK) is self:
                for owner in gc.get_referrers(holder):
                    if isinstance(owner, gym.Env) and vars(owner) is holder:
                        return owner
        raise RuntimeError("The sub-env holding the checkpoint hook was not found")


def _in_workers(venv: SubprocVecEnv, op: str, states: list[dict[str, Any]] | None = None) -> list[Any]:
    if states is None:
        venv.set_attr(_WORKER_HOOK, _InWorker())
        return venv.env_method(_WORKER_HOOK, op)
    results = []
    for index, state in enumerate(states):
        venv.set_attr(_WORKER_HOOK, _InWorker(), indices=[index])
        results += venv.env_method(_WORKER_HOOK, op, state, indices=[index])
    return results
