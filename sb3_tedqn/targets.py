"""
The target estimators of TEDQN and their blend: pure functions of tensors.

Notation (docs/method.md; Chen et al. 2018, section 3): K target snapshots Q_1..Q_K (Q_1 newest), recency weights
w_i = λ^(i-1) / Σ_j λ^(j-1), the temporal ensemble Q_T = Σ_i w_i Q_i, and the blended one-step target

    y = Σ_k β_k · y_k,    y_k = r + γ (1 - done) · v_k(s')

with the bootstrap values v_k of each estimator:

    dqn             max_a' Q_T(s', a')                              (paper eq. 10)
    sarsa           Q_T(s', a_{t+1})                                (paper eq. 11)
    ddqn            Q_T(s', argmax_a' Q(s', a'; θ))                 (paper eq. 12, read as Double DQN's eq. 3)
    expected_sarsa  Σ_a' π_ε(a' | s') Q_T(s', a'),  π_ε ε-greedy on the online Q(s', ·; θ)

Because Σ β_k = 1, Σ β_k y_k = r + γ (1 - done) Σ β_k v_k, which is what is computed.
"""

import functools
from collections.abc import Mapping

import torch as th

#: Every estimator name accepted in ``target_mix``.
ESTIMATORS = ("dqn", "sarsa", "ddqn", "expected_sarsa")
#: Estimators whose bootstrap value needs the online network at s'.
NEEDS_ONLINE_NEXT = frozenset({"sarsa", "ddqn", "expected_sarsa"})
#: Estimators that need the next action a_{t+1} from the replay buffer.
NEEDS_NEXT_ACTION = frozenset({"sarsa"})


def recency_weights(decay: float, n_members: int) -> th.Tensor:
    """
    w_i = λ^(i-1) / Σ_j λ^(j-1) for i = 1..n_members, i = 1 the newest snapshot (float64, shape [n_members]).
    """
    powers = th.tensor([decay**i for i in range(n_members)], dtype=th.float64)
    return powers / powers.sum()


def temporal_ensemble(member_q_values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """
    Q_T(s', ·) = Σ_i w_i Q_i(s', ·).

    :param member_q_values: [K, batch, n_actions], the members' Q-values at s'
    :param weights: [K], one weight per member (zero for an empty ring slot)
    :return: [batch, n_actions]
    """
    n_members, batch, n_actions = member_q_values.shape
    return th.matmul(weights.to(member_q_values.dtype), member_q_values.reshape(n_members, -1)).reshape(batch, n_actions)


def greedy_value(q_values: th.Tensor) -> th.Tensor:
    """max_a Q(s', a), shape [batch, 1]."""
    return q_values.max(dim=1)[0].reshape(-1, 1)


def _expected_from_greedy(ensemble_q: th.Tensor, greedy: th.Tensor, exploration_rate: th.Tensor | float) -> th.Tensor:
    """
    Σ_a π_ε(a | s') Q_T(s', a) for the ε-greedy policy on the online network: ε · mean_a Q_T(s', a)
    + (1 - ε) · Q_T(s', argmax_a Q(s', a; θ)), given ``greedy`` = Q_T at the online argmax (ties: first action).
    """
    return exploration_rate * ensemble_q.mean(dim=1, keepdim=True) + (1.0 - exploration_rate) * greedy


def bootstrap_values(
    ensemble_q: th.Tensor,
    target_mix: Mapping[str, float],
    online_next_q: th.Tensor | None = None,
    next_actions: th.Tensor | None = None,
    next_action_valid: th.Tensor | None = None,
    exploration_rate: th.Tensor | float = 0.0,
) -> dict[str, th.Tensor]:
    """
    The bootstrap value v_k(s') of every estimator named in ``target_mix`` (weights are not applied here).

    Sarsa uses the stored next action where it is known; where it is not (the newest transition of an env,
    a time-limit truncation, a broken chain: see ``NextActionReplayBuffer``), it uses the expected-Sarsa value
    under the current ε-greedy policy, i.e. the expectation of what a freshly drawn next action would give.

    :param ensemble_q: [batch, n_actions], Q_T at s'
    :param target_mix: estimator name -> weight (only the names are used)
    :param online_next_q: [batch, n_actions], the online network at s' (sarsa, ddqn, expected_sarsa)
    :param next_actions: [batch, 1] integer, a_{t+1} (sarsa)
    :param next_action_valid: [batch, 1] bool, whether a_{t+1} is known (sarsa)
    :param exploration_rate: ε of the current behaviour policy (sarsa fallback, expected_sarsa)
    :return: name -> [batch, 1]
    """
    unknown = [name for name in target_mix if name not in ESTIMATORS]
    if unknown:
        raise ValueError(f"Unknown estimator {unknown[0]!r}; expected one of {ESTIMATORS}")
    values: dict[str, th.Tensor] = {}
    if "dqn" in target_mix:
        values["dqn"] = greedy_value(ensemble_q)
    if not NEEDS_ONLINE_NEXT.isdisjoint(target_mix):
        assert online_next_q is not None, "ddqn, expected_sarsa and sarsa need the online Q-values at s'"
        # Q_T at the online network's greedy action, shared by ddqn, expected Sarsa and the Sarsa fallback
        greedy = th.gather(ensemble_q, dim=1, index=online_next_q.argmax(dim=1, keepdim=True))
        if "ddqn" in target_mix:
            values["ddqn"] = greedy
        expected = _expected_from_greedy(ensemble_q, greedy, exploration_rate) if "expected_sarsa" in target_mix else None
        if expected is not None:
            values["expected_sarsa"] = expected
        if "sarsa" in target_mix:
            assert next_actions is not None and next_action_valid is not None, "sarsa needs the next actions and their mask"
            taken = th.gather(ensemble_q, dim=1, index=next_actions.long())
            # (compiled: no data-dependent branch, th.where gives the same values)
            if not th.compiler.is_compiling() and bool(next_action_valid.all()):
                values["sarsa"] = taken
            else:
                fallback = expected if expected is not None else _expected_from_greedy(ensemble_q, greedy, exploration_rate)
                values["sarsa"] = th.where(next_action_valid, taken, fallback)
    return {name: values[name] for name in target_mix}


def td_target(rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor | float, values: th.Tensor) -> th.Tensor:
    """y = r + (1 - done) · γ · v, written in the same order as SB3's DQN so that K = 1 DQN is bit-identical."""
    return rewards + (1 - dones) * discounts * values


def blend(values: Mapping[str, th.Tensor], target_mix: Mapping[str, float]) -> th.Tensor:
    """Σ_k β_k v_k. A lone estimator of weight 1 is returned as it is (so K = 1 DQN stays bit-identical)."""
    if len(target_mix) == 1 and next(iter(target_mix.values())) == 1.0:
        return values[next(iter(target_mix))]
    stacked = th.cat([values[name] for name in target_mix], dim=1)  # [batch, n_estimators]
    betas = _betas.__wrapped__ if th.compiler.is_compiling() else _betas  # compiled: a constant of the graph
    return th.matmul(stacked, betas(tuple(target_mix.values()), stacked.dtype, stacked.device)).reshape(-1, 1)


@functools.lru_cache(maxsize=32)
def _betas(betas: tuple[float, ...], dtype: th.dtype, device: th.device) -> th.Tensor:
    return th.tensor(betas, dtype=dtype, device=device)


def blended_target(
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
    member_q_values: th.Tensor,
    weights: th.Tensor,
    target_mix: Mapping[str, float],
    online_next_q: th.Tensor | None = None,
    next_actions: th.Tensor | None = None,
    next_action_valid: th.Tensor | None = None,
    exploration_rate: th.Tensor | float = 0.0,
) -> tuple[th.Tensor, dict[str, th.Tensor]]:
    """
    The TEDQN target y = r + γ (1 - done) Σ_k β_k v_k(s') with every v_k computed on Q_T.

    :param rewards: [batch, 1]
    :param dones: [batch, 1], 1 where s' is terminal (time-limit truncations are 0: they bootstrap)
    :param discounts: γ, or [batch, 1] (γ^n for n-step returns)
    :param member_q_values: [K, batch, n_actions], every target snapshot at s'
    :param weights: [K], the recency weights (zero for an empty ring slot)
    :param target_mix: estimator name -> β, only names with β > 0
    :return: the blended target y [batch, 1], and each estimator's bootstrap value v_k [batch, 1] (its own
        target is ``td_target(rewards, dones, discounts, v_k)``)
    """
    ensemble_q = temporal_ensemble(member_q_values, weights) if member_q_values.shape[0] > 1 else member_q_values[0]
    values = bootstrap_values(ensemble_q, target_mix, online_next_q, next_actions, next_action_valid, exploration_rate)
    return td_target(rewards, dones, discounts, blend(values, target_mix)), values
