"""
The rollout side of every sb3_tedqn algorithm: action selection on a fast path with DQN's random draws and
actions, the non-finite check of what the env returns, and the next-action chain kept whole when a callback stops.
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import RolloutReturn, TrainFreq
from stable_baselines3.common.vec_env import VecEnv

from sb3_tedqn import finite, lean
from sb3_tedqn.buffers import _NextActionMixin


def predict_batch(model: SB3DQN, observation: object, deterministic: bool) -> np.ndarray | None:
    """
    DQN's ``predict`` for a batch of Box or Discrete observations (what the rollout passes, one per env), straight
    through the Q-network: the same random draws (one ``np.random.rand()`` unless deterministic, then the action
    space's samples) and the same greedy actions. None, before any draw, for any other input: SB3's generic
    ``predict`` handles it (it spends about half of a rollout step on checks and conversions such a batch does not
    need).
    """
    space = model.observation_space
    if (
        not isinstance(observation, np.ndarray)
        or not isinstance(space, (spaces.Box, spaces.Discrete))
        or observation.shape == space.shape
        or observation.shape[1:] != space.shape
    ):
        return None
    if not deterministic and np.random.rand() < model.exploration_rate:
        return np.array([model.action_space.sample() for _ in range(observation.shape[0])])
    if model.policy.training:
        model.policy.set_training_mode(False)
    with th.no_grad():
        actions = lean.predict(model.policy, th.as_tensor(observation, device=model.device), deterministic)
    return actions.cpu().numpy().reshape(-1)


class RolloutMixin(SB3DQN):
    """DQN's rollout, with a fast ``predict`` for batches, the env's output checked (``check_finite``) and the
    next-action buffer's chain broken where a callback stops training between a step and its storing."""

    check_finite: bool

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """DQN's ``predict``, with the same random draws and actions; a batch of Box or Discrete observations (what the
        rollout passes) takes the fast path of :func:`predict_batch`."""
        if state is None:
            actions = predict_batch(self, observation, deterministic)
            if actions is not None:
                return actions, None
        return super().predict(observation, state, episode_start, deterministic)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: Any = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        rollout = super().collect_rollouts(
            env, callback, train_freq, replay_buffer, action_noise, learning_starts, log_interval
        )
        if not rollout.continue_training and isinstance(replay_buffer, _NextActionMixin):
            # A callback stopped training after env.step() and before the step was stored (SB3 #2056)
            replay_buffer.break_chain()
        return rollout

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self.check_finite:
            finite.check_env_output(self, new_obs, reward)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
