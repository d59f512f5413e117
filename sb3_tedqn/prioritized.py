"""
Prioritized experience replay (Schaul et al. 2016, "Prioritized Experience Replay", the proportional variant).

Transition i is sampled with probability P(i) = p_i^α / Σ_k p_k^α, where p_i = ``|δ_i| + ε`` is the absolute TD error
of its last training step (new transitions get the largest priority seen so far), and its loss is weighted by
the importance-sampling weight w_i = (N · P(i))^-β / max_j w_j, the maximum taken over the whole buffer, so that
weights only scale updates down. β rises linearly from ``beta`` to ``final_beta`` over the run.

Every buffer here is one of this package's next-action buffers (``sb3_tedqn.buffers``) with priorities on top, so
the sarsa estimator, n-step returns, several envs and ``optimize_memory_usage`` combine with it. The sampled
rows are gathered by the buffer's own (SB3's) code; only which rows is decided here.
"""

import copy
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize

from sb3_tedqn.buffers import DictNextActionReplayBuffer, NextActionReplayBuffer, NStepNextActionReplayBuffer


class SumTree:
    """
    Sums over ``size`` non-negative leaves in a tree of branching ``branching``, stored level by level as flat
    arrays (``levels[0]`` the leaves, each next level the sums of ``branching`` consecutive entries of the one
    below, the last one at most ``branching`` long). Every operation is vectorised over a batch of leaves: the
    only Python loop is over the levels (4 for a million leaves with the default branching of 32, the fastest of
    16, 32 and 128 measured by benchmarks/prioritized_replay.py).

    ``find`` maps values in [0, total) to the leaf whose prefix-sum interval holds each (so leaf i is found with
    probability leaf_i / total for a uniform value); ``min`` is the smallest positive leaf, kept up to date with
    its index (a search over every leaf only when that leaf itself is updated).
    """

    def __init__(self, size: int, branching: int = 32) -> None:
        if size < 1 or branching < 2:
            raise ValueError(f"SumTree needs size >= 1 and branching >= 2, got {size}, {branching}")
        self.size, self.branching = size, branching
        lengths = [size]
        while lengths[-1] > branching:
            lengths[-1] = -(-lengths[-1] // branching) * branching  # padded with zero leaves to whole groups
            lengths.append(lengths[-1] // branching)
        self.levels = [np.zeros(length) for length in lengths]
        self._min, self._argmin = np.inf, -1  # the smallest positive leaf and its index (-1: none)

    @property
    def leaves(self) -> np.ndarray:
        return self.levels[0]

    def total(self) -> float:
        return float(self.levels[-1].sum())

    def min(self) -> float:
        return self._min

    def update(self, leaves: np.ndarray, values: np.ndarray) -> None:
        """Set ``levels[0][leaves] = values`` (each leaf at most once) and the sums above them."""
        if len(leaves) == 1:  # a transition added (every env step): the same sums, by slices
            self._update_one(int(leaves[0]), values[0])
            return
        self.levels[0][leaves] = values
        groups = leaves
        for below, level in zip(self.levels[:-1], self.levels[1:], strict=True):
            groups = groups // self.branching
            level[groups] = below.reshape(-1, self.branching)[groups].sum(axis=1)
        if (leaves == self._argmin).any():  # the smallest leaf changed: search them all (rare: it is seldom sampled)
            self._search_min()
        else:
            smallest = int(np.where(values > 0, values, np.inf).argmin())
            if 0 < values[smallest] < self._min:
                self._min, self._argmin = float(values[smallest]), int(leaves[smallest])

    def _update_one(self, leaf: int, value: float) -> None:
        """``update`` of one leaf: each sum over the ``branching`` entries below it, as a slice (the same numbers as
        the batched sums, numpy summing both alike, at half the cost of the fancy indexing per level)."""
        self.levels[0][leaf] = value
        node, width = leaf, self.branching
        for below, level in zip(self.levels[:-1], self.levels[1:], strict=True):
            node //= width
            level[node] = below[node * width : (node + 1) * width].sum()
        if leaf == self._argmin:  # the smallest leaf changed: search them all
            self._search_min()
        elif 0 < value < self._min:
            self._min, self._argmin = float(value), leaf

    def _search_min(self) -> None:
        """The smallest positive leaf and its index, by a search over every leaf (-1: none)."""
        positive = np.where(self.levels[0] > 0, self.levels[0], np.inf)
        self._argmin = int(positive.argmin())
        self._min = float(positive[self._argmin])
        if self._min == np.inf:
            self._argmin = -1

    def find(self, values: np.ndarray) -> np.ndarray:
        """The leaf of each value in [0, total): the first leaf whose inclusive prefix sum exceeds the value."""
        top = self.levels[-1]
        prefix = np.cumsum(top)
        node = np.minimum(np.searchsorted(prefix, values, side="right"), len(top) - 1)
        rest = values - (prefix[node] - top[node])
        rows = np.arange(len(values))
        for level in reversed(self.levels[:-1]):
            children = level.reshape(-1, self.branching)[node]  # [batch, branching]
            prefix = np.cumsum(children, axis=1)
            child = np.minimum(np.count_nonzero(prefix <= rest[:, None], axis=1), self.branching - 1)
            rest = rest - (prefix[rows, child] - children[rows, child])
            node = node * self.branching + child
        empty = self.levels[0][node] <= 0
        if empty.any():  # rounding at a group's edge reached a zero leaf: the exact search over all leaves (rare)
            positive = np.flatnonzero(self.levels[0] > 0)
            prefix = np.cumsum(self.levels[0][positive])
            node[empty] = positive[np.minimum(np.searchsorted(prefix, values[empty], side="right"), len(positive) - 1)]
        return node


class PrioritizedReplayBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    next_actions: th.Tensor
    next_action_valid: th.Tensor
    weights: th.Tensor  # [batch, 1] importance-sampling weights, at most 1
    leaves: np.ndarray  # [batch] the transitions sampled (row * n_envs + env), for update_priorities


class PrioritizedDictReplayBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    next_actions: th.Tensor
    next_action_valid: th.Tensor
    weights: th.Tensor
    leaves: np.ndarray


def _check_exponent(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"`replay_buffer_kwargs['{name}']` must be a number in [0, 1], got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"`replay_buffer_kwargs['{name}']` must lie in [0, 1], got {value!r}")
    return float(value)


class _PrioritizedMixin:
    """
    Priorities over the transitions of a next-action buffer, one leaf of a ``SumTree`` per (row, env).

    :param alpha: α >= 0, how much prioritization is used (0: uniform sampling)
    :param beta: β at the start of the run, the importance-sampling correction (1: full correction)
    :param final_beta: β at the end of the run; β moves linearly from ``beta`` to it with the progress of
        ``learn`` (the algorithm calls ``anneal`` before each round of gradient steps)
    :param epsilon: ε > 0 added to ``|δ|``, so that no transition's priority falls to zero
    """

    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    optimize_memory_usage: bool
    _get_samples: Any
    to_torch: Any

    def __init__(
        self, *args: Any, alpha: float = 0.6, beta: float = 0.4, final_beta: float = 1.0, epsilon: float = 1e-6, **kwargs: Any
    ) -> None:
        self.alpha = _check_exponent("alpha", alpha)
        self.initial_beta = _check_exponent("beta", beta)
        self.final_beta = _check_exponent("final_beta", final_beta)
        if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float, np.integer, np.floating)) or not epsilon > 0:
            raise ValueError(f"`replay_buffer_kwargs['epsilon']` must be a number > 0, got {epsilon!r}")
        self.epsilon = float(epsilon)
        super().__init__(*args, **kwargs)  # the next-action buffer's (and SB3's) own arguments
        self.beta = self.initial_beta
        self.max_priority = 1.0  # the largest |δ| + ε seen so far, given to new transitions
        self.tree = SumTree(self.buffer_size * self.n_envs)

    def anneal(self, progress_remaining: float) -> None:
        """β for the coming gradient steps: ``beta`` at progress remaining 1, ``final_beta`` at 0."""
        self.beta = self.final_beta + (self.initial_beta - self.final_beta) * progress_remaining

    def add(self, *args: Any, **kwargs: Any) -> None:
        row = self.pos
        super().add(*args, **kwargs)  # type: ignore[misc]
        leaves = row * self.n_envs + np.arange(self.n_envs)
        self.tree.update(leaves, np.full(self.n_envs, self.max_priority**self.alpha))
        if self.optimize_memory_usage and self.full:
            # one array holds obs and next obs: the row at pos lost its observation to the newest next obs
            self.tree.update(self.pos * self.n_envs + np.arange(self.n_envs), np.zeros(self.n_envs))

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Any:
        """
        ``batch_size`` transitions drawn with probability P(i) ∝ p_i^α, stratified: one uniform draw in each of
        ``batch_size`` equal segments of the total priority. Also returns their ``weights`` and ``leaves``.
        """
        total = self.tree.total()
        values = (np.arange(batch_size) + np.random.random_sample(batch_size)) * (total / batch_size)
        leaves = self.tree.find(np.minimum(values, np.nextafter(total, 0.0)))
        if self.n_envs == 1:
            samples = self._get_samples(leaves, env)
        else:
            leaves, samples = self._gather_by_env(leaves, env)
        weights = (self.tree.leaves[leaves] / self.tree.min()) ** -self.beta  # (N P(i))^-β / max_j (N P(j))^-β
        dict_obs = isinstance(samples.observations, dict)
        fields: type[Any] = PrioritizedDictReplayBufferSamples if dict_obs else PrioritizedReplayBufferSamples
        return fields(*samples, self.to_torch(weights.reshape(-1, 1).astype(np.float32)), leaves)

    def update_priorities(self, leaves: np.ndarray, td_errors: np.ndarray | th.Tensor) -> None:
        """New priorities ``p = |δ| + ε`` for the transitions ``leaves`` of the last ``sample``."""
        if isinstance(td_errors, th.Tensor):
            td_errors = td_errors.detach().cpu().numpy()
        priorities = np.abs(np.asarray(td_errors, dtype=np.float64).reshape(-1)) + self.epsilon
        self.max_priority = max(self.max_priority, float(priorities.max()))
        self.tree.update(leaves, priorities**self.alpha)

    def _gather_by_env(self, leaves: np.ndarray, env: VecNormalize | None) -> tuple[np.ndarray, Any]:
        """Several envs: the rows of each env gathered by the buffer's own code on a one-env view of the buffer."""
        leaves = leaves[np.argsort(leaves % self.n_envs, kind="stable")]
        rows, envs = np.divmod(leaves, self.n_envs)
        parts = [type(self)._get_samples(self._env_view(e), rows[envs == e], env) for e in np.unique(envs)]
        return leaves, _concatenate(parts)

    def _env_view(self, env_index: int) -> Any:
        view = copy.copy(self)
        view.n_envs = 1

        def stored(value: Any) -> bool:  # an array of one entry per (row, env)
            return isinstance(value, np.ndarray) and value.shape[:2] == (self.buffer_size, self.n_envs)

        for name, value in vars(self).items():
            if stored(value):
                setattr(view, name, value[:, env_index : env_index + 1])
            elif isinstance(value, dict) and value and all(stored(v) for v in value.values()):
                setattr(view, name, {key: v[:, env_index : env_index + 1] for key, v in value.items()})
        return view


def _concatenate(parts: list[Any]) -> Any:
    def cat(values: list[Any]) -> Any:
        if values[0] is None:
            return None
        if isinstance(values[0], dict):
            return {key: th.cat([value[key] for value in values]) for key in values[0]}
        return th.cat(values)

    return type(parts[0])(*[cat([part[i] for part in parts]) for i in range(len(parts[0]))])


class PrioritizedReplayBuffer(_PrioritizedMixin, NextActionReplayBuffer):
    """
    Prioritized replay (proportional) over SB3's ``ReplayBuffer`` layout, also recording next actions. Pass it as
    ``replay_buffer_class`` to any class of this package; with Dict observations or ``n_steps > 1`` the algorithm
    takes the matching variant below. Supports ``n_envs > 1`` and ``optimize_memory_usage``.
    """


class PrioritizedDictReplayBuffer(_PrioritizedMixin, DictNextActionReplayBuffer):
    """Prioritized replay over SB3's ``DictReplayBuffer`` (Dict observations)."""


class PrioritizedNStepReplayBuffer(_PrioritizedMixin, NStepNextActionReplayBuffer):
    """Prioritized replay over SB3's ``NStepReplayBuffer``: the priority of a row is that of its n-step target."""


#: the arguments prioritized replay adds to a buffer's
PRIORITY_ARGUMENTS = frozenset({"alpha", "beta", "final_beta", "epsilon"})
#: the variant of ``PrioritizedReplayBuffer`` for each observation / return layout
PRIORITIZED_BUFFERS = (PrioritizedReplayBuffer, PrioritizedDictReplayBuffer, PrioritizedNStepReplayBuffer)
