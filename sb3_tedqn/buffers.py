"""
Replay buffers that also know each transition's next action a_{t+1} (for the Sarsa estimator).

The next action of a row is filled in when the *following* transition of the same env is added, and only
when that transition really continues the same trajectory. A row's next action stays unknown
(``next_action_valid`` False) when:

- it is the newest row of its env (a_{t+1} has not been chosen yet);
- it ended its episode, by termination (masked by ``dones`` anyway) or by a time-limit truncation (the next
  stored step belongs to the reset episode, so it is not a_{t+1});
- the chain was broken: the next stored observation is not the row's next observation (a reset outside
  auto-reset, ``set_env``, a buffer loaded into another run), or ``break_chain()`` was called (TEDQN calls it
  when a callback stops training mid-rollout, SB3 issue #2056, since that step is never stored).

Unknown next actions are stored as a valid action index (so that ``0 * Q`` never meets a NaN); the Sarsa
estimator uses its fallback there (see ``sb3_tedqn.targets.bootstrap_values``).
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize


class NextActionReplayBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    next_actions: th.Tensor  # [batch, action_dim], a_{t+1}
    next_action_valid: th.Tensor  # [batch, 1] bool, whether a_{t+1} is known


class DictNextActionReplayBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    next_actions: th.Tensor
    next_action_valid: th.Tensor


class _NextActionMixin:
    """Bookkeeping of next actions shared by the flat and the Dict buffer."""

    buffer_size: int
    n_envs: int
    pos: int
    actions: np.ndarray
    optimize_memory_usage: bool
    next_actions: np.ndarray  # [rows, n_envs, action_dim]
    next_action_valid: np.ndarray  # [rows, n_envs] bool
    _awaiting: np.ndarray  # [n_envs] bool: the newest row of this env continues and awaits its next action

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)  # the SB3 buffer's own arguments
        self.next_actions = np.zeros_like(self.actions)
        self.next_action_valid = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        self._awaiting = np.zeros(self.n_envs, dtype=bool)

    def add(
        self, obs: Any, next_obs: Any, action: np.ndarray, reward: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]
    ) -> None:
        self._link(obs, action)
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]
        self._after_add(action, done)

    def break_chain(self) -> None:
        """Forget the pending rows: the next transition added does not follow them."""
        self._awaiting[:] = False

    def _continues(self, obs: Any, prev: int) -> np.ndarray:
        """[n_envs] bool: ``obs`` is the next observation stored for row ``prev`` of each env."""
        raise NotImplementedError

    def _link(self, obs: Any, action: np.ndarray) -> None:
        """Before row ``pos`` is written: give the previous row of each env its next action."""
        prev = (self.pos - 1) % self.buffer_size
        if prev == self.pos or not self._awaiting.any():
            return
        linked = self._awaiting & self._continues(obs, prev)
        action = action.reshape(self.n_envs, -1)
        self.next_actions[prev, linked] = action[linked]
        self.next_action_valid[prev, linked] = True

    def _after_add(self, action: np.ndarray, done: np.ndarray) -> None:
        row = (self.pos - 1) % self.buffer_size
        self.next_actions[row] = action.reshape(self.n_envs, -1)  # a placeholder that is a valid action
        self.next_action_valid[row] = False
        self._awaiting = ~np.asarray(done, dtype=bool).reshape(self.n_envs)

    def _next_action_fields(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> tuple[th.Tensor, th.Tensor]:
        next_actions = th.as_tensor(self.next_actions[batch_inds, env_indices], device=self.device)  # type: ignore[attr-defined]
        valid = th.as_tensor(self.next_action_valid[batch_inds, env_indices].reshape(-1, 1), device=self.device)  # type: ignore[attr-defined]
        return next_actions, valid


def _same_rows(stored: np.ndarray, obs: np.ndarray, n_envs: int) -> np.ndarray:
    return (stored.reshape(n_envs, -1) == np.asarray(obs).reshape(n_envs, -1)).all(axis=1)


class NextActionReplayBuffer(_NextActionMixin, ReplayBuffer):
    """
    SB3's ``ReplayBuffer`` that also returns ``next_actions`` and ``next_action_valid`` (see the module docstring).
    Supports ``n_envs > 1``, ``optimize_memory_usage`` and ``handle_timeout_termination`` as SB3 does.
    Sampling draws exactly the same random numbers as SB3's buffer.
    """

    def _continues(self, obs: np.ndarray, prev: int) -> np.ndarray:
        stored = self.observations[self.pos] if self.optimize_memory_usage else self.next_observations[prev]
        return _same_rows(stored, obs, self.n_envs)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> NextActionReplayBufferSamples:  # type: ignore[override]
        # The same draw as ReplayBuffer._get_samples, so that the sampled batches match SB3's
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :]
        else:
            next_obs = self.next_observations[batch_inds, env_indices, :]
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        next_actions, valid = self._next_action_fields(batch_inds, env_indices)
        return NextActionReplayBufferSamples(
            observations=self.to_torch(self._normalize_obs(self.observations[batch_inds, env_indices, :], env)),  # type: ignore[arg-type]
            actions=self.to_torch(self.actions[batch_inds, env_indices, :]),
            next_observations=self.to_torch(self._normalize_obs(next_obs, env)),  # type: ignore[arg-type]
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            discounts=None,
            next_actions=next_actions,
            next_action_valid=valid,
        )


class DictNextActionReplayBuffer(_NextActionMixin, DictReplayBuffer):
    """SB3's ``DictReplayBuffer`` (Dict observations) that also returns the next actions."""

    def _continues(self, obs: dict[str, np.ndarray], prev: int) -> np.ndarray:  # type: ignore[override]
        same = np.ones(self.n_envs, dtype=bool)
        for key, stored in self.next_observations.items():
            same &= _same_rows(stored[prev], obs[key], self.n_envs)
        return same

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DictNextActionReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        obs = self._normalize_obs({key: obs[batch_inds, env_indices, :] for key, obs in self.observations.items()}, env)
        next_obs = self._normalize_obs(
            {key: obs[batch_inds, env_indices, :] for key, obs in self.next_observations.items()}, env
        )
        assert isinstance(obs, dict) and isinstance(next_obs, dict)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        next_actions, valid = self._next_action_fields(batch_inds, env_indices)
        return DictNextActionReplayBufferSamples(
            observations={key: self.to_torch(value) for key, value in obs.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={key: self.to_torch(value) for key, value in next_obs.items()},
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            discounts=None,
            next_actions=next_actions,
            next_action_valid=valid,
        )
