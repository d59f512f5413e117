"""The random number generators a run draws from (numpy, Python, torch, the action space's): saved and set back."""

import random
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm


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
