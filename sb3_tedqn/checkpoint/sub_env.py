"""One sub-env's state: the pickled env (its Monitor files' text set aside), an emulator's own state, the replayed episode."""

import copy
from typing import Any

import cloudpickle
import gymnasium as gym
from gymnasium.utils import EzPickle
from stable_baselines3.common.monitor import Monitor

from sb3_tedqn.checkpoint.episodes import _EpisodeRecorder, _episode_since_reset, _replay, _replays


def _monitors(env: gym.Env) -> list[Monitor]:
    found = []
    while True:
        if isinstance(env, Monitor):
            found.append(env)
        if not isinstance(env, gym.Wrapper):
            return found
        env = env.env


def _sub_env_state(env: gym.Env) -> dict[str, Any]:
    """The pickled env (Monitor's open file set aside) and the text its Monitor files hold so far."""
    monitors = _monitors(env)
    writers = [monitor.results_writer for monitor in monitors]
    files: list[str | None] = []
    for writer in writers:
        if writer is None:
            files.append(None)
            continue
        writer.file_handler.flush()
        with open(writer.file_handler.name) as file:
            files.append(file.read())
    # an emulator pickles as a new one (ale_py's AtariEnv): its own state, RNG included, goes beside it
    clone = getattr(env.unwrapped, "clone_state", None)
    # EzPickle pickles the constructor's arguments only (Box2D, MuJoCo): the copy is a new env, replayed to the live one
    episode = _episode_since_reset(env.unwrapped) if isinstance(env.unwrapped, EzPickle) and not callable(clone) else None
    try:
        for monitor in monitors:
            monitor.results_writer = None
        pickled = cloudpickle.dumps(env)
    finally:
        for monitor, writer in zip(monitors, writers, strict=True):
            monitor.results_writer = writer
    if episode is not None and not _replays(cloudpickle.loads(pickled).unwrapped, episode):
        raise TypeError(f"{type(env.unwrapped).__name__}'s episode does not replay to its state (not deterministic?)")
    emulator = cloudpickle.dumps(clone(include_rng=True)) if callable(clone) else None
    return {"env": pickled, "monitor_files": files, "emulator": emulator, "episode": episode}


def _sub_env_state_or_error(env: gym.Env) -> dict[str, Any] | Exception:
    """Every sub-env is tried, so that each starts recording its episodes at the same checkpoint."""
    try:
        return _sub_env_state(env)
    except Exception as error:
        return error


def _restore_sub_env(old: gym.Env, state: dict[str, Any]) -> gym.Env:
    new = cloudpickle.loads(state["env"])
    if state.get("emulator") is not None:
        new.unwrapped.restore_state(cloudpickle.loads(state["emulator"]))
    if state.get("episode") is not None:
        _replay(new.unwrapped, state["episode"])
        episode = {key: value for key, value in state["episode"].items() if key != "rng_now"}
        _EpisodeRecorder(new.unwrapped, copy.deepcopy(episode))  # the next checkpoint replays the same episode on
    for old_monitor, new_monitor, text in zip(_monitors(old), _monitors(new), state["monitor_files"], strict=True):
        writer, old_monitor.results_writer = old_monitor.results_writer, None
        new_monitor.results_writer = writer
        if writer is not None and text is not None:  # the file as it was at the checkpoint (no duplicate rows)
            writer.file_handler.seek(0)
            writer.file_handler.truncate()
            writer.file_handler.write(text)
            writer.file_handler.flush()
    try:
        old.close()
    except Exception:
        pass
    return new
