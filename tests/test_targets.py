"""The target functions against a plain loop over samples and members, written independently here."""

import itertools

import pytest
import torch as th

from sb3_tedqn.targets import ESTIMATORS, blended_target, recency_weights, td_target

MIXES = [
    *[{name: 1.0} for name in ESTIMATORS],
    {"dqn": 0.5, "sarsa": 0.5},
    {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3},
    {"dqn": 0.1, "sarsa": 0.2, "ddqn": 0.3, "expected_sarsa": 0.4},
]


def reference_target(rewards, dones, gamma, member_q, decay, n_present, order, mix, online_q, next_actions, valid, eps):
    """y = Σ_k β_k (r + γ (1 - done) v_k), one sample and one member at a time. ``order``: slots, newest first."""
    n_actions = member_q.shape[2]
    raw = [decay**i for i in range(n_present)]
    weights = [value / sum(raw) for value in raw]
    targets, per_estimator = [], {name: [] for name in mix}
    for b in range(rewards.shape[0]):
        q_t = [sum(weights[i] * float(member_q[order[i], b, a]) for i in range(n_present)) for a in range(n_actions)]
        online = [float(online_q[b, a]) for a in range(n_actions)]
        greedy_online = max(range(n_actions), key=lambda a: (online[a], -a))  # first maximum
        expected = sum(((1 - eps) * (a == greedy_online) + eps / n_actions) * q_t[a] for a in range(n_actions))
        value = {
            "dqn": max(q_t),
            "ddqn": q_t[greedy_online],
            "expected_sarsa": expected,
            "sarsa": q_t[int(next_actions[b, 0])] if bool(valid[b, 0]) else expected,
        }
        y = 0.0
        for name, beta in mix.items():
            y_k = float(rewards[b, 0]) + gamma * (1 - float(dones[b, 0])) * value[name]
            per_estimator[name].append(y_k)
            y += beta * y_k
        targets.append(y)
    as_column = lambda values: th.tensor(values, dtype=th.float64).reshape(-1, 1)  # noqa: E731
    return as_column(targets), {name: as_column(values) for name, values in per_estimator.items()}


@pytest.mark.parametrize("n_members", [1, 3, 6])
@pytest.mark.parametrize("mix", MIXES, ids=lambda mix: "+".join(mix))
@pytest.mark.parametrize("decay", [1.0, 0.6])
def test_blended_target_matches_loop(n_members, mix, decay):
    generator = th.Generator().manual_seed(n_members * 100 + len(mix))
    batch, n_actions, eps, gamma = 17, 4, 0.2, 0.97
    member_q = th.randn(n_members, batch, n_actions, generator=generator)
    online_q = th.randn(batch, n_actions, generator=generator)
    rewards = th.randn(batch, 1, generator=generator)
    dones = (th.rand(batch, 1, generator=generator) < 0.3).float()
    next_actions = th.randint(0, n_actions, (batch, 1), generator=generator)
    valid = th.rand(batch, 1, generator=generator) < 0.7
    all_valid = th.ones(batch, 1, dtype=th.bool)
    for (n_present, newest), mask in itertools.product(
        itertools.product(sorted({1, n_members}), range(n_members)), [valid, all_valid]
    ):
        order = [(newest - age) % n_members for age in range(n_present)]
        weights = th.zeros(n_members)
        weights[order] = recency_weights(decay, n_present).float()
        target, values = blended_target(
            rewards, dones, gamma, member_q, weights, mix, online_q, next_actions, mask, exploration_rate=eps
        )
        expected, expected_each = reference_target(
            rewards, dones, gamma, member_q, decay, n_present, order, mix, online_q, next_actions, mask, eps
        )
        th.testing.assert_close(target.double(), expected, rtol=1e-5, atol=1e-5)
        assert list(values) == list(mix)
        for name, value in values.items():
            th.testing.assert_close(
                td_target(rewards, dones, gamma, value).double(), expected_each[name], rtol=1e-5, atol=1e-5
            )


def test_terminal_transitions_take_the_reward():
    member_q = th.full((3, 4, 2), 1e6)
    rewards = th.arange(4.0).reshape(-1, 1)
    target, _ = blended_target(rewards, th.ones(4, 1), 0.99, member_q, th.ones(3) / 3, {"dqn": 1.0})
    assert th.equal(target, rewards)


def test_n_step_discounts_per_sample():
    member_q = th.ones(1, 2, 3)
    discounts = th.tensor([[0.5], [0.25]])
    target, _ = blended_target(th.zeros(2, 1), th.zeros(2, 1), discounts, member_q, th.ones(1), {"dqn": 1.0})
    assert th.equal(target, discounts)


def test_recency_weights():
    weights = recency_weights(0.5, 3)
    th.testing.assert_close(weights, th.tensor([4 / 7, 2 / 7, 1 / 7], dtype=th.float64))
