"""
Checkpoints that resume bit for bit.

``model.save`` (SB3) keeps the networks, the optimizer and the counters, but not the replay buffer, the RNG
states (numpy's global generator, Python's, torch's, the action space's) nor the env, so a resumed run
drifts from an uninterrupted one. A checkpoint is a folder holding all of them:

    model.zip           model.save(...)
    replay_buffer.pkl   model.save_replay_buffer(...)
    state.pkl           RNG states and, when it can be pickled, the training VecEnv (mid-episode state included)

It is written into a temporary folder first and renamed into place, so a crash never leaves half a checkpoint.
"""

import os
import pickle
import random
import shutil
import tempfile
import warnings
from typing import Any, TypeVar

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv

SelfAlgorithm = TypeVar("SelfAlgorithm", bound=BaseAlgorithm)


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


def save_checkpoint(model: BaseAlgorithm, path: str) -> None:
    """Write a checkpoint folder at ``path`` (replacing an older one atomically)."""
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".checkpoint-", dir=parent)
    try:
        model.save(os.path.join(tmp, "model.zip"))
        model.save_replay_buffer(os.path.join(tmp, "replay_buffer.pkl"))  # type: ignore[attr-defined]
        env_bytes = None
        try:
            env_bytes = cloudpickle.dumps(model.get_env())
        except Exception as error:  # an env with open files or C handles: resumed runs start new episodes
            message = f"The training env could not be pickled ({error}); a resumed run starts with a reset env."
            warnings.warn(message, stacklevel=2)
        with open(os.path.join(tmp, "state.pkl"), "wb") as file:
            pickle.dump({"rng": _rng_states(model), "env": env_bytes}, file)
        old = path + ".old"
        if os.path.exists(path):
            os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load_checkpoint(
    cls: type[SelfAlgorithm], path: str, env: GymEnv | None = None, device: th.device | str = "auto"
) -> SelfAlgorithm:
    """
    Load a checkpoint written by ``save_checkpoint``. With ``env=None`` the saved env is restored and training
    continues where it stopped (``learn(..., reset_num_timesteps=False)``); with another env it is reset.
    """
    with open(os.path.join(path, "state.pkl"), "rb") as file:
        state = pickle.load(file)
    restored_env = env is None and state["env"] is not None
    if restored_env:
        env = cloudpickle.loads(state["env"])
    model = cls.load(os.path.join(path, "model.zip"), env=env, device=device, force_reset=not restored_env)
    model.load_replay_buffer(os.path.join(path, "replay_buffer.pkl"))  # type: ignore[attr-defined]
    _set_rng_states(model, state["rng"])
    return model
