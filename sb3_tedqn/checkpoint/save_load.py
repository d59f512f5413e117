"""Writing a checkpoint atomically, loading one (the newest whole one), and resuming its run to the original budget."""

import os
import pickle
import shutil
import tempfile
import warnings
from typing import Any, TypeVar

import cloudpickle
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger, TensorBoardOutputFormat, make_output_format
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_tedqn.checkpoint.callback_state import _RestoreCallbacks, callback_states
from sb3_tedqn.checkpoint.env_state import _rebuild_env, restore_vec_env_state, vec_env_state
from sb3_tedqn.checkpoint.manifest import FORMAT_VERSION, latest_checkpoint, write_manifest
from sb3_tedqn.checkpoint.rng import _rng_states, _set_rng_states


SelfAlgorithm = TypeVar("SelfAlgorithm", bound=BaseAlgorithm)


class NonFiniteParametersError(ValueError):
    """A checkpoint was asked for while some parameter of the model is NaN or infinite."""


def non_finite_parameters(model: BaseAlgorithm) -> list[str]:
    """The names of the policy's parameters and buffers that hold a NaN or an infinity."""
    tensors = [*model.policy.named_parameters(), *model.policy.named_buffers()]
    return [name for name, tensor in tensors if tensor.is_floating_point() and not bool(th.isfinite(tensor).all())]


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
