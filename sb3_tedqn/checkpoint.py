"""
Checkpoints that resume bit for bit, taken during ``learn()`` or between two calls.

SB3's ``model.save`` keeps the networks, the optimizer and the counters, but not the replay buffer, the RNG
states, the env nor the callbacks, so a resumed run drifts from an uninterrupted one. A checkpoint is a folder:

    model.zip           model.save(...): networks, ensemble, optimizer, counters, the run's total budget
    replay_buffer.pkl   model.save_replay_buffer(...)
    state.pkl           the RNG states (numpy, Python, torch, the action space's), the training env's state
                        (every sub-env mid-episode, the VecEnv wrappers, the monitor file written so far), the
                        callbacks' state (EvalCallback's evaluations and best score, its eval env, ...) and the
                        tensorboard folder of the run

    manifest.json       written last: the size and SHA-256 of each file above

It is written into a temporary folder and renamed into place, so a kill during the write leaves the previous
checkpoint whole. Loading verifies the manifest: a damaged or incomplete newest checkpoint (a truncated copy, a
bit flipped on disk, a missing file) is reported by a warning that names the file, and the newest valid one is
loaded instead; if none is valid, :class:`CheckpointError` is raised and nothing is deleted. A checkpoint is
never written while a parameter of the model is not finite, and a write that fails (a full disk: ENOSPC, EIO)
removes its temporary folder and leaves the previous checkpoint in place; during ``learn()`` the run then goes
on, with a warning, and tries again at the next checkpoint.

Taken by :class:`ResumableCheckpointCallback` at the start of a rollout, after the previous rollout's gradient
steps, the one point of SB3's loop where nothing is half done: :func:`resume_learning`
continues from there to the original budget, so every schedule (ε, learning rate) continues as it would have.

Restoring the env needs a ``DummyVecEnv`` or a ``SubprocVecEnv`` whose sub-envs can be pickled (a
``SubprocVecEnv``'s are pickled in their worker processes, through SB3's ``set_attr`` / ``env_method``); an env
holding C handles is reset instead, with a warning: the run continues, but not bit for bit. An env that pickles
as a new one through gymnasium's ``EzPickle`` (Box2D, MuJoCo: the constructor's arguments only) is restored by
replaying its episode: its resets (the RNG state before each, their arguments) and the actions since are
recorded, and a restore resets a new env the same way and steps it through them. :class:`ResumableCheckpointCallback`
starts the recording when training starts (the episodes that ``learn()``'s seeded reset began included; an eval
env's from its first reset); a checkpoint written without it starts it. Each write checks that the replay ends
where the live env is (its RNG state and last observation); where it does not, or where the episode began
before the recording, the env is reset on resume with a warning.
"""

import copy
import glob
import hashlib
import json
import os
import pickle
import random
import re
import shutil
import tempfile
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import cloudpickle
import gymnasium as gym
import numpy as np
import torch as th
from gymnasium.utils import EzPickle
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.logger import KVWriter, Logger, TensorBoardOutputFormat, make_output_format
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

SelfAlgorithm = TypeVar("SelfAlgorithm", bound=BaseAlgorithm)

FORMAT_VERSION = 3
CHECKPOINT_NAME = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps$")
MANIFEST = "manifest.json"
CHECKPOINT_FILES = ("model.zip", "replay_buffer.pkl", "state.pkl")


class CheckpointError(RuntimeError):
    """No checkpoint that can be loaded: every one found is damaged or incomplete (the message names them)."""


class NonFiniteParametersError(ValueError):
    """A checkpoint was asked for while some parameter of the model is NaN or infinite."""


def _digest(path: str) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def write_manifest(folder: str) -> None:
    """``manifest.json``: the size and SHA-256 of each checkpoint file, flushed to disk (written last)."""
    files = {name: {"size": os.path.getsize(os.path.join(folder, name)), "sha256": _digest(os.path.join(folder, name))}
             for name in CHECKPOINT_FILES}  # fmt: skip
    with open(os.path.join(folder, MANIFEST), "w") as file:
        json.dump({"version": FORMAT_VERSION, "files": files}, file)
        file.flush()
        os.fsync(file.fileno())


def verify_checkpoint(folder: str) -> str | None:
    """None if the checkpoint folder is whole, else what is wrong with it, naming the file."""
    manifest_path = os.path.join(folder, MANIFEST)
    if not os.path.exists(manifest_path):
        state = os.path.join(folder, "state.pkl")
        try:
            with open(state, "rb") as file:
                version = pickle.load(file).get("version", 0)
        except Exception:  # a missing or unreadable state.pkl: incomplete either way
            version = FORMAT_VERSION
        if version < FORMAT_VERSION and all(os.path.exists(os.path.join(folder, n)) for n in CHECKPOINT_FILES):
            return None  # written before checkpoints had manifests: nothing to verify against
        return f"{manifest_path} is missing (an incomplete checkpoint)"
    try:
        with open(manifest_path) as file:
            files = json.load(file)["files"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        return f"{manifest_path} cannot be read ({error})"
    for name, expected in files.items():
        path = os.path.join(folder, name)
        if not os.path.exists(path):
            return f"{path} is missing"
        size = os.path.getsize(path)
        if size != expected["size"]:
            return f"{path} has {size} bytes, the manifest says {expected['size']} (truncated or overwritten)"
        if _digest(path) != expected["sha256"]:
            return f"{path} does not match its checksum in the manifest (damaged)"
    return None


def non_finite_parameters(model: BaseAlgorithm) -> list[str]:
    """The names of the policy's parameters and buffers that hold a NaN or an infinity."""
    tensors = [*model.policy.named_parameters(), *model.policy.named_buffers()]
    return [name for name, tensor in tensors if tensor.is_floating_point() and not bool(th.isfinite(tensor).all())]


# RNG states
def _rng_states(model: BaseAlgorithm) -> dict[str, Any]:
    return {
        "numpy": np.random.get_state(),
        "python": random.getstate(),
        "torch": th.get_rng_state(),
        "torch_cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else None,
        "action_space": model.action_space.np_random.bit_generator.state,
    }


def _set_rng_states(model: BaseAlgorithm, states: dict[str, Any]) -> None:
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    th.set_rng_state(states["torch"])
    if states["torch_cuda"] is not None and th.cuda.is_available():
        th.cuda.set_rng_state_all(states["torch_cuda"])
    model.action_space.np_random.bit_generator.state = states["action_space"]


# Env state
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


_VEC_SKIP = {"venv", "envs", "class_attributes", "observation_space", "action_space", "results_writer", "remotes",
             "work_remotes", "processes"}  # fmt: skip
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


# Callback state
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


# Writing and finding checkpoints
def save_checkpoint(model: BaseAlgorithm, path: str, callback: BaseCallback | None = None) -> None:
    """Write a checkpoint folder at ``path`` (replacing an older one atomically). ``callback``: the run's callback
    tree, whose state is saved too (during ``learn()`` that is what :class:`ResumableCheckpointCallback` passes)."""
    bad = non_finite_parameters(model)
    if bad:
        raise NonFiniteParametersError(
            f"Not writing a checkpoint at {path}: the model's parameters are not finite ({', '.join(bad[:3])}"
            + (", ..." if len(bad) > 3 else "") + ")"
        )  # fmt: skip
    path = os.path.abspath(path)
    parent = os.path.dirname(path)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".checkpoint-", dir=parent)
    try:
        model.save(os.path.join(tmp, "model.zip"))
        model.save_replay_buffer(os.path.join(tmp, "replay_buffer.pkl"))  # type: ignore[attr-defined]
        env = model.get_env()
        state = {
            "version": FORMAT_VERSION,
            "rng": _rng_states(model),
            "env": None if env is None else vec_env_state(env),
            "callbacks": callback_states(callback),
            "logger_dir": logger.get_dir() if (logger := getattr(model, "_logger", None)) is not None else None,
        }  # the budget and the progress are in model.zip (_total_timesteps, num_timesteps)
        with open(os.path.join(tmp, "state.pkl"), "wb") as file:
            pickle.dump(state, file)
            file.flush()
            os.fsync(file.fileno())
        write_manifest(tmp)
        old = path + ".old"
        if os.path.exists(path):
            os.replace(path, old)
        try:
            os.replace(tmp, path)
        except OSError:
            if os.path.exists(old):
                os.replace(old, path)  # the checkpoint that was there stays
            raise
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _is_checkpoint(folder: str) -> bool:
    return any(os.path.exists(os.path.join(folder, name)) for name in (MANIFEST, *CHECKPOINT_FILES))


def list_checkpoints(save_path: str) -> list[tuple[int, str]]:
    """(steps, folder) of the checkpoint folders in ``save_path``, oldest first (whole or not: see
    :func:`verify_checkpoint`)."""
    found = []
    for folder in glob.glob(os.path.join(glob.escape(save_path), "*_steps")):
        match = CHECKPOINT_NAME.match(os.path.basename(folder))
        if match and os.path.isdir(folder) and _is_checkpoint(folder):
            found.append((int(match["steps"]), folder))
    return sorted(found)


def latest_checkpoint(path: str, warn: bool = True) -> str | None:
    """
    ``path`` itself if it is a checkpoint, else the newest *valid* checkpoint inside it. A damaged or incomplete
    checkpoint is skipped with a warning naming the file (``warn``). None: there is no checkpoint at all;
    :class:`CheckpointError`: there are some, and none is valid (nothing is deleted).
    """
    candidates = [path] if _is_checkpoint(path) else [folder for _, folder in reversed(list_checkpoints(path))]
    problems = []
    for folder in candidates:
        problem = verify_checkpoint(folder)
        if problem is None:
            return folder
        problems.append(problem)
        if warn:
            warnings.warn(f"Skipping a damaged checkpoint: {problem}", stacklevel=2)
    if problems:
        raise CheckpointError(f"No valid checkpoint in {path}: " + "; ".join(problems))
    return None


def load_checkpoint(
    cls: type[SelfAlgorithm], path: str, env: GymEnv | None = None, device: th.device | str = "auto"
) -> SelfAlgorithm:
    """
    Load a checkpoint: ``path`` is one checkpoint folder, or a folder of them (the newest is taken). With
    ``env=None`` the saved env is rebuilt from the checkpoint; with an env (a fresh one of the same make, as a
    resumed script creates it) that env is put back into the saved state. Continue with :func:`resume_learning`.
    """
    found = latest_checkpoint(path)  # the newest valid one; CheckpointError if every one is damaged
    if found is None:
        raise FileNotFoundError(f"No checkpoint in {path}")
    with open(os.path.join(found, "state.pkl"), "rb") as file:
        state = pickle.load(file)
    saved_env = state.get("env")
    if isinstance(saved_env, bytes):  # the format of version 0.2.0: the whole VecEnv, pickled
        saved_env = {"pickled": saved_env}
    if env is None and saved_env is not None:
        env = cloudpickle.loads(saved_env["pickled"]) if "pickled" in saved_env else _rebuild_env(saved_env)
        restored = True
    else:
        restored = False
    model = cls.load(os.path.join(found, "model.zip"), env=env, device=device, force_reset=False)
    # the episode in progress goes on: HER must not truncate it
    model.load_replay_buffer(os.path.join(found, "replay_buffer.pkl"), truncate_last_traj=False)  # type: ignore[attr-defined]
    if env is not None and not restored:
        model_env = model.get_env()
        assert model_env is not None
        restored = saved_env is not None and "pickled" not in saved_env and restore_vec_env_state(model_env, saved_env)
        if not restored:
            warnings.warn("The env's state was not restored: the run continues from reset envs.", stacklevel=2)
    if not restored:
        model._last_obs = None  # type: ignore[assignment]  # start new episodes: learn() resets the env
    _set_rng_states(model, state["rng"])
    model._checkpoint_state = state  # type: ignore[attr-defined]  # read by resume_learning
    return model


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


def _continued_logger(folder: str, verbose: int, step: int) -> Logger:
    """The run's logger again, in its own folder; tensorboard hides what the killed run wrote after ``step``."""
    from torch.utils.tensorboard import SummaryWriter

    tensorboard = TensorBoardOutputFormat.__new__(TensorBoardOutputFormat)  # its writer, with purge_step
    tensorboard.writer = SummaryWriter(log_dir=folder, purge_step=step)
    tensorboard._is_closed = False
    outputs: list[KVWriter] = [tensorboard]
    if verbose >= 1:
        outputs.insert(0, make_output_format("stdout", folder))
    return Logger(folder=folder, output_formats=outputs)


def resume_learning(
    model: SelfAlgorithm, callback: MaybeCallback = None, log_interval: int = 4, progress_bar: bool = False, **kwargs: Any
) -> SelfAlgorithm:
    """
    Continue a run loaded by :func:`load_checkpoint` to its original budget. ``callback``: the same callbacks as
    the run had (new objects, built as the original script built them): their checkpointed state is restored.
    """
    state = getattr(model, "_checkpoint_state", None)
    if state is None:
        raise ValueError("resume_learning continues a model returned by load_checkpoint")
    remaining = int(model._total_timesteps - model.num_timesteps)
    callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
    folder, tensorboard_log = state.get("logger_dir"), getattr(model, "tensorboard_log", None)
    if folder and tensorboard_log and os.path.abspath(folder).startswith(os.path.abspath(tensorboard_log)):
        model.set_logger(_continued_logger(folder, model.verbose, model.num_timesteps))  # the same tensorboard run
    model._checkpoint_state = None  # type: ignore[attr-defined]
    if remaining <= 0:
        return model
    return model.learn(  # type: ignore[return-value]
        remaining,
        callback=[_RestoreCallbacks(state.get("callbacks", [])), *callbacks],
        log_interval=log_interval,
        reset_num_timesteps=False,
        progress_bar=progress_bar,
        **kwargs,
    )


class ResumableCheckpointCallback(BaseCallback):
    """
    Save a resumable checkpoint every ``save_freq`` env steps (all envs counted, as ``num_timesteps``) into
    ``save_path/<name_prefix>_<steps>_steps``, keeping the newest ``keep``. Put it first among the callbacks.
    Resume with ``Algo.load_checkpoint(save_path, env=...)`` and ``resume_learning(model, callback=[...])``.
    """

    def __init__(self, save_freq: int, save_path: str, name_prefix: str = "checkpoint", keep: int = 2, verbose: int = 0):
        super().__init__(verbose)
        if save_freq <= 0 or keep < 1:
            raise ValueError(f"save_freq must be > 0 and keep >= 1, got {save_freq} and {keep}")
        self.save_freq, self.save_path, self.name_prefix, self.keep = save_freq, save_path, name_prefix, keep
        self.last_checkpoint_step: int | None = None

    def _init_callback(self) -> None:
        os.makedirs(self.save_path, exist_ok=True)
        for stale in glob.glob(os.path.join(glob.escape(self.save_path), ".checkpoint-*")):
            shutil.rmtree(stale, ignore_errors=True)  # a write that a kill interrupted

    def _on_training_start(self) -> None:
        if self.last_checkpoint_step is None:
            self.last_checkpoint_step = self.model.num_timesteps
        # envs that pickle as new ones are replayed on restore: their episodes are recorded from the start
        fresh = self.model.num_timesteps == 0  # just reset by learn(), seeded with the model's seed
        start_recording(self.training_env, self.model.seed if fresh else None)
        for callback in flatten_callbacks(self.locals.get("callback", self)):
            for value in vars(callback).values():
                if isinstance(value, VecEnv) and value is not self.training_env:
                    start_recording(value)  # an eval env: from its next reset

    def _on_rollout_start(self) -> None:
        assert self.last_checkpoint_step is not None
        steps = self.model.num_timesteps
        if steps - self.last_checkpoint_step >= self.save_freq and steps < self.model._total_timesteps:
            self.last_checkpoint_step = steps
            path = os.path.join(self.save_path, f"{self.name_prefix}_{steps}_steps")
            try:
                save_checkpoint(self.model, path, callback=self.locals.get("callback", self))
            except (OSError, NonFiniteParametersError) as error:
                # the previous checkpoints stay (none is pruned); the run goes on and tries again next time
                warnings.warn(f"Checkpoint at {steps} steps not written, the previous ones are kept: {error}", stacklevel=2)
                return
            for _, old in list_checkpoints(self.save_path)[: -self.keep]:
                shutil.rmtree(old, ignore_errors=True)
            if self.verbose >= 1:
                print(f"Saving checkpoint to {path}")

    def _on_step(self) -> bool:
        return True
