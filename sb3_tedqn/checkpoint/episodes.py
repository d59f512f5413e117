"""
Recording and replaying a sub-env's episode, for envs that pickle as new ones (gymnasium's ``EzPickle``: Box2D,
MuJoCo): the RNG state before each reset, the reset's arguments and the actions since, so that a new env reset
and stepped the same way ends where the live one is.
"""

import copy
import pickle
from typing import Any

import cloudpickle
import gymnasium as gym
from gymnasium.utils import EzPickle


_RECORDER = "_sb3_tedqn_episode_recorder"


class _EpisodeRecorder:
    """
    Set on an env whose pickled copy is a new env: records the RNG state before each reset, the reset's arguments
    and the actions since, so that a new env reset and stepped the same way ends where this one is.
    """

    def __init__(self, env: gym.Env, episode: dict[str, Any] | None = None) -> None:
        self.episode = episode  # None until the first reset seen
        self._reset, self._step = env.reset, env.step
        self._env = env
        env.reset, env.step = self.reset, self.step  # type: ignore[method-assign]
        setattr(env, _RECORDER, self)

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        before = copy.deepcopy(getattr(self._env, "_np_random", None))
        # an unseeded reset of a never-seeded env draws its seed from the OS: that episode cannot be replayed
        replayable = not args and (kwargs.get("seed") is not None or before is not None)
        result = self._reset(*args, **kwargs)
        self.episode = {"rng": before, "kwargs": dict(kwargs), "actions": [], "replayable": replayable,
                        "observation": copy.deepcopy(result[0])}  # fmt: skip
        return result

    def step(self, action: Any) -> Any:
        recorded = copy.deepcopy(action)  # as it was given
        result = self._step(action)
        if self.episode is not None:
            self.episode["actions"].append(recorded)
            self.episode["observation"] = copy.deepcopy(result[0])
        return result


def _episode_since_reset(env: gym.Env) -> dict[str, Any]:
    """The current episode's record (its start, the actions since, the RNG state now), recording from now on if
    it was not; TypeError where the episode cannot be replayed (it began before the recording)."""
    recorder = vars(env).get(_RECORDER)
    if recorder is None:
        _EpisodeRecorder(env)
        raise TypeError(f"{type(env).__name__} pickles as a new env (EzPickle); its episodes are recorded from now on")
    if recorder.episode is None or not recorder.episode["replayable"]:
        raise TypeError(f"{type(env).__name__} pickles as a new env (EzPickle); its episode began unrecorded")
    return {**copy.deepcopy(recorder.episode), "rng_now": copy.deepcopy(getattr(env, "_np_random", None))}


def _replay(env: gym.Env, episode: dict[str, Any]) -> Any:
    """Reset a new env as the recorded episode began and step it through its actions; the last observation."""
    if episode["rng"] is not None:
        env._np_random = copy.deepcopy(episode["rng"])  # type: ignore[attr-defined]
    observation, _ = env.reset(**episode["kwargs"])
    for action in episode["actions"]:
        observation = env.step(action)[0]
    return observation


def _replays(env: gym.Env, episode: dict[str, Any]) -> bool:
    observation = _replay(env, episode)
    rng, expected = getattr(env, "_np_random", None), episode["rng_now"]
    same_rng = (rng is None) == (expected is None) and (rng is None or rng.bit_generator.state == expected.bit_generator.state)
    return same_rng and pickle.dumps(observation) == pickle.dumps(episode["observation"])  # arrays, dicts of arrays


def _start_recording(env: gym.Env, seed: int | None) -> bool:
    """
    Record an EzPickle sub-env's episodes from now on. ``seed``: the seed its first reset is thought to have had
    (the VecEnv's, ``model.seed + index``), for the episode under way; it is taken only where a new env reset with
    it has this env's RNG state, and then that episode can be replayed too. True where the env is recorded.
    """
    base = env.unwrapped
    if not isinstance(base, EzPickle) or callable(getattr(base, "clone_state", None)) or _RECORDER in vars(base):
        return False
    recorder = _EpisodeRecorder(base)
    live = getattr(base, "_np_random", None)
    if seed is not None and live is not None:
        new = cloudpickle.loads(cloudpickle.dumps(base))
        observation, _ = new.reset(seed=seed)
        if new._np_random.bit_generator.state == live.bit_generator.state:
            recorder.episode = {"rng": None, "kwargs": {"seed": seed}, "actions": [], "replayable": True,
                                "observation": observation}  # fmt: skip
        new.close()
    return True
