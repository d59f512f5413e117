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

n-step returns (``NStepNextActionReplayBuffer``): SB3's n-step window of a row ends at the first termination,
time-limit truncation or the newest row, and bootstraps from that last row's next observation s_{t+m}; the next
action returned is the one taken at s_{t+m}, i.e. the next action of the window's last row, under the same
rules as above. It is therefore known only where the window runs its full n steps along one trajectory; where
the window ends early at a truncation or at the newest row, the Sarsa fallback applies, and at a termination
the bootstrap is masked. A broken chain ends the window as well: its row is stored as a time-limit truncation
(it is not terminal, and the trajectory really was cut there), so SB3's n-step code stops the return at it.

HER (``NextActionHerReplayBuffer``): a relabelled (virtual) transition keeps the action that was taken next in
the stored trajectory: relabelling changes the goal, not the sequence of actions.
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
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
    _records_cuts = False  # whether _chain_cut does anything (kept off the per-add path otherwise)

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
        self._chain_cut((self.pos - 1) % self.buffer_size, self._awaiting)
        self._awaiting[:] = False

    def _chain_cut(self, row: int, envs: np.ndarray) -> None:
        """The trajectory of ``envs`` was cut after ``row`` (no successor will come); a hook for subclasses."""

    def _continues(self, obs: Any, prev: int) -> "np.ndarray | bool":
        """Whether ``obs`` is the next observation stored for row ``prev``: True for every env, else [n_envs] bool."""
        raise NotImplementedError

    def _link(self, obs: Any, action: np.ndarray) -> None:
        """Before row ``pos`` is written: give the previous row of each env its next action."""
        prev = (self.pos - 1) % self.buffer_size
        if prev == self.pos:
            return
        same = self._continues(obs, prev)
        if same is True:  # the common case, one comparison of bytes: every env's trajectory goes on
            self.next_action_valid[prev] = self._awaiting
        else:
            linked = self._awaiting & same
            self.next_action_valid[prev] = linked
            if self._records_cuts:
                self._chain_cut(prev, self._awaiting & ~linked)
        # every env's: where the chain does not continue it is a placeholder (a valid action index), flagged invalid
        self.next_actions[prev] = action.reshape(self.n_envs, -1)

    def _after_add(self, action: np.ndarray, done: np.ndarray) -> None:
        # the new row's next action is unknown until the next add (its next_actions slot holds an earlier,
        # valid action index: zeros at first, then whatever was written there)
        self.next_action_valid[(self.pos - 1) % self.buffer_size] = False
        done = np.asarray(done)
        if done.dtype == bool and done.shape == self._awaiting.shape:
            np.logical_not(done, out=self._awaiting)
        else:
            self._awaiting = ~done.astype(bool).reshape(self.n_envs)

    def _next_action_fields(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> tuple[th.Tensor, th.Tensor]:
        # fancy indexing copies, so the tensors may share the gathered arrays' memory (from_numpy: no second copy)
        next_actions = th.from_numpy(self.next_actions[batch_inds, env_indices])
        valid = th.from_numpy(self.next_action_valid[batch_inds, env_indices].reshape(-1, 1))
        device: th.device = self.device  # type: ignore[attr-defined]
        if device.type != "cpu":
            return next_actions.to(device), valid.to(device)
        return next_actions, valid


def _same_rows(stored: np.ndarray, obs: np.ndarray, n_envs: int) -> "np.ndarray | bool":
    """True where every env's row is equal (checked on the bytes first: one comparison), else [n_envs] bool."""
    obs = np.asarray(obs)
    if stored.dtype == obs.dtype and stored.tobytes() == obs.tobytes():
        return True
    same = (stored.reshape(n_envs, -1) == obs.reshape(n_envs, -1)).all(axis=1)
    return True if same.all() else same


class NextActionReplayBuffer(_NextActionMixin, ReplayBuffer):
    """
    SB3's ``ReplayBuffer`` that also returns ``next_actions`` and ``next_action_valid`` (see the module docstring).
    Supports ``n_envs > 1``, ``optimize_memory_usage`` and ``handle_timeout_termination`` as SB3 does.
    Sampling draws exactly the same random numbers as SB3's buffer.
    """

    def _continues(self, obs: np.ndarray, prev: int) -> "np.ndarray | bool":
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

    def _continues(self, obs: dict[str, np.ndarray], prev: int) -> "np.ndarray | bool":  # type: ignore[override]
        same: np.ndarray | bool = True
        for key, stored in self.next_observations.items():
            key_same = _same_rows(stored[prev], obs[key], self.n_envs)
            if key_same is not True:
                same = key_same if same is True else same & key_same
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


class NStepNextActionReplayBuffer(_NextActionMixin, NStepReplayBuffer):
    """
    SB3's ``NStepReplayBuffer`` (n-step returns computed at sampling time) that also returns the action taken at
    the state the return bootstraps from (see the module docstring). The n-step fields are SB3's own, computed by
    SB3's code with the same random draws.
    """

    _records_cuts = True

    def _chain_cut(self, row: int, envs: np.ndarray) -> None:
        self.timeouts[row, envs] = 1.0  # stored as a truncation: SB3's n-step window ends there

    def _continues(self, obs: np.ndarray, prev: int) -> "np.ndarray | bool":
        return _same_rows(self.next_observations[prev], obs, self.n_envs)

    def _window_ends(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        """The last row of each sample's n-step window: the first row whose next action is unknown, else row n - 1."""
        indices = (batch_inds[:, None] + np.arange(self.n_steps)) % self.buffer_size  # [batch, n_steps]
        ends = ~self.next_action_valid[indices, env_indices[:, None]]
        offset = np.where(ends.any(axis=1), ends.argmax(axis=1), self.n_steps - 1)
        return (batch_inds + offset) % self.buffer_size

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> NextActionReplayBufferSamples:  # type: ignore[override]
        # SB3's n-step sampling draws the env indices first; draw them here the same way, then let it draw them again
        rng_state = np.random.get_state()
        env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)
        np.random.set_state(rng_state)
        samples = super()._get_samples(batch_inds, env)
        next_actions, valid = self._next_action_fields(self._window_ends(batch_inds, env_indices), env_indices)
        return NextActionReplayBufferSamples(*samples, next_actions=next_actions, next_action_valid=valid)


class NextActionHerReplayBuffer(_NextActionMixin, HerReplayBuffer):
    """
    SB3's ``HerReplayBuffer`` that also returns the next actions: a relabelled transition keeps the action taken
    next in its stored trajectory. Goals are sampled and rewards recomputed by SB3's own code.
    """

    _sampled: list[tuple[np.ndarray, np.ndarray]]

    def _continues(self, obs: dict[str, np.ndarray], prev: int) -> "np.ndarray | bool":  # type: ignore[override]
        return DictNextActionReplayBuffer._continues(self, obs, prev)  # type: ignore[arg-type]

    def _get_real_samples(self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None) -> Any:
        self._sampled.append((batch_indices, env_indices))
        return super()._get_real_samples(batch_indices, env_indices, env)

    def _get_virtual_samples(self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None) -> Any:
        self._sampled.append((batch_indices, env_indices))
        return super()._get_virtual_samples(batch_indices, env_indices, env)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictNextActionReplayBufferSamples:  # type: ignore[override]
        self._sampled = []
        samples = super().sample(batch_size, env)  # real samples first, then the virtual ones, concatenated
        rows = np.concatenate([rows for rows, _ in self._sampled])
        envs = np.concatenate([envs for _, envs in self._sampled])
        next_actions, valid = self._next_action_fields(rows, envs)
        return DictNextActionReplayBufferSamples(
            *samples[:5], discounts=None, next_actions=next_actions, next_action_valid=valid
        )

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state.pop("_sampled", None)
        return state
