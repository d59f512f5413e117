"""
Prioritized replay and dueling heads, against references written out here: the sampling distribution
p_i^α / Σ p^α, the importance-sampling weights, the priority updates, the weighted loss of a pinned batch, and
V + A - mean(A). Each statistical check has a control that fails for a wrong input.
"""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from scipy import stats
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.vec_env import DummyVecEnv
from torch.func import functional_call

from sb3_tedqn import ADQN, DDQN, DQN, DSN, EDQN, TEDQN, PrioritizedReplayBuffer
from sb3_tedqn.dueling import DuelingQNetwork
from sb3_tedqn.prioritized import PrioritizedDictReplayBuffer, PrioritizedNStepReplayBuffer, SumTree

CARTPOLE = gym.make("CartPole-v1")


def _filled_buffer(n_rows, n_envs=1, alpha=0.6, beta=0.4, seed=0, **kwargs):
    """A buffer of n_rows * n_envs transitions whose observation [row, env] is (row, env, 0, 0)."""
    rng = np.random.default_rng(seed)
    buffer = PrioritizedReplayBuffer(
        n_rows * n_envs, CARTPOLE.observation_space, CARTPOLE.action_space, device="cpu", n_envs=n_envs,
        alpha=alpha, beta=beta, **kwargs,
    )  # fmt: skip
    for row in range(n_rows):
        obs = np.array([[row, env, 0, 0] for env in range(n_envs)], dtype=np.float32)
        next_obs = obs + np.array([1, 0, 0, 0], dtype=np.float32)
        action = rng.integers(0, 2, size=n_envs)
        buffer.add(obs, next_obs, action, rng.random(n_envs).astype(np.float32), np.zeros(n_envs), [{}] * n_envs)
    return buffer


def test_sum_tree_finds_the_leaf_of_a_brute_force_prefix_search():
    rng = np.random.default_rng(1)
    for size, branching in [(1, 2), (7, 2), (1_000, 4), (5_000, 128), (70_000, 16)]:
        tree = SumTree(size, branching)
        leaves = rng.random(size) * (rng.random(size) > 0.2)  # some leaves zero: never found
        leaves[0] = max(leaves[0], 0.1)
        tree.update(np.arange(size), leaves)
        tree.update(rng.integers(0, size, 5), np.zeros(5))  # later updates, zeros included
        changed = rng.choice(size, min(size, 50), replace=False)
        leaves[np.flatnonzero(tree.leaves[:size] == 0)] = 0
        leaves[changed] = rng.random(len(changed)) + 0.05
        tree.update(changed, leaves[changed])
        prefix = np.cumsum(leaves)
        values = rng.random(2_000) * prefix[-1]
        assert np.array_equal(tree.find(values), np.searchsorted(prefix, values, side="right"))
        assert np.isclose(tree.total(), leaves.sum(), rtol=1e-12) and tree.min() == leaves[leaves > 0].min()


@pytest.mark.parametrize("control_alpha", [None, 1.0, 0.3])
def test_sampling_follows_p_to_the_alpha(control_alpha):
    """Chi-square test of 25,600 draws against p_i^α / Σ_k p_k^α for α = 0.6; controls: the same draws tested
    against α = 1 and α = 0.3 are rejected."""
    buffer = _filled_buffer(40, alpha=0.6)
    td = np.linspace(0.01, 3.0, 40) ** 2
    buffer.update_priorities(np.arange(40), td)
    np.random.seed(0)
    counts = np.zeros(40)
    for _ in range(400):
        np.add.at(counts, buffer.sample(64).leaves, 1)
    alpha = 0.6 if control_alpha is None else control_alpha
    expected = (np.abs(td) + buffer.epsilon) ** alpha
    expected = expected / expected.sum() * counts.sum()
    p_value = stats.chisquare(counts, expected).pvalue
    if control_alpha is None:
        assert p_value > 1e-3, p_value
    else:
        assert p_value < 1e-6, p_value


def test_weights_and_priority_updates_match_the_formulas():
    buffer = _filled_buffer(30, n_envs=2, alpha=0.7, beta=0.5, epsilon=1e-3)
    rng = np.random.default_rng(2)
    priorities, largest = np.ones(60), 1.0  # new transitions at the largest priority so far (1 at first): p^α = 1
    assert np.array_equal(buffer.tree.leaves[:60], priorities)
    for _ in range(5):
        sample = buffer.sample(16)
        # IS weights: (N P(i))^-β / max_j (N P(j))^-β over the whole buffer
        probabilities = priorities**0.7 / (priorities**0.7).sum()
        reference = (60 * probabilities[sample.leaves]) ** -0.5 / ((60 * probabilities) ** -0.5).max()
        assert np.allclose(sample.weights.numpy().ravel(), reference, rtol=1e-6)
        # the rows gathered are those of the leaves (row * n_envs + env)
        rows, envs = np.divmod(sample.leaves, 2)
        assert np.array_equal(sample.observations[:, :2].numpy(), np.stack([rows, envs], axis=1))
        td = rng.normal(size=16)
        buffer.update_priorities(sample.leaves, th.as_tensor(td).reshape(-1, 1))
        priorities[sample.leaves] = np.abs(td) + 1e-3
        largest = max(largest, priorities.max())  # the largest ever seen, not the largest held
        assert np.allclose(buffer.tree.leaves[:60], priorities**0.7, rtol=1e-12)
        assert buffer.max_priority == largest
    # a new transition gets the largest priority seen
    buffer.add(np.zeros((2, 4)), np.zeros((2, 4)), np.zeros(2), np.zeros(2), np.zeros(2), [{}, {}])
    assert np.allclose(buffer.tree.leaves[:2], buffer.max_priority**0.7)


def test_beta_anneals_linearly_to_its_final_value():
    buffer = _filled_buffer(4, beta=0.4)
    for remaining, beta in [(1.0, 0.4), (0.5, 0.7), (0.0, 1.0)]:
        buffer.anneal(remaining)
        assert buffer.beta == pytest.approx(beta)


def test_optimize_memory_usage_never_samples_the_overwritten_row():
    buffer = _filled_buffer(8, optimize_memory_usage=True, handle_timeout_termination=False)
    for row in range(8, 11):  # full: each add overwrites the observation of the row after it
        obs = np.array([[row, 0, 0, 0]], dtype=np.float32)
        buffer.add(obs, obs + 1, np.zeros(1), np.zeros(1), np.zeros(1), [{}])
        assert buffer.tree.leaves[buffer.pos] == 0
        assert buffer.pos not in np.concatenate([buffer.sample(32).leaves for _ in range(20)])


def test_n_step_returns_of_the_sampled_rows_of_two_envs():
    rng = np.random.default_rng(3)
    buffer = PrioritizedNStepReplayBuffer(
        80, CARTPOLE.observation_space, CARTPOLE.action_space, device="cpu", n_envs=2, n_steps=3, gamma=0.9
    )
    rewards, dones = rng.random((40, 2)).astype(np.float32), rng.random((40, 2)) < 0.15
    for row in range(40):
        obs = np.array([[row, 0, 0, 0], [row, 1, 0, 0]], dtype=np.float32)
        next_obs = obs + np.array([1, 0, 0, 0], dtype=np.float32)  # the next row's: one trajectory per env
        buffer.add(obs, next_obs, np.zeros(2), rewards[row], dones[row].astype(np.float32), [{}, {}])
    for _ in range(10):
        sample = buffer.sample(32)
        rows, envs = np.divmod(sample.leaves, 2)
        assert np.array_equal(sample.observations[:, :2].numpy(), np.stack([rows, envs], axis=1))
        for i, (row, env) in enumerate(zip(rows, envs, strict=True)):
            ret, discount = 0.0, 1.0
            for step in range(3):  # written out: the window stops at a done or at the newest row
                ret += discount * rewards[row + step, env]
                discount *= 0.9
                if dones[row + step, env] or row + step == 39:
                    break
            assert sample.rewards[i, 0].item() == pytest.approx(ret, rel=1e-5)
            assert sample.discounts[i, 0].item() == pytest.approx(discount, rel=1e-5)


def test_pinned_batch_loss_is_weighted_and_priorities_come_from_the_blended_target(monkeypatch):
    """One gradient step of TEDQN (K = 3, the default blend) on a recorded batch equals a step on the loss
    mean_i w_i huber(y_i - Q_i) written out here, with y the target the model trains on; its priorities are
    (|y - Q| + ε)^α. Control: the unweighted loss gives other parameters."""
    th.manual_seed(0)
    model = TEDQN("MlpPolicy", make_vec_env("CartPole-v1", seed=0), learning_starts=64, buffer_size=500, batch_size=32,
                  target_update_interval=20, replay_buffer_class=PrioritizedReplayBuffer, policy_kwargs=dict(net_arch=[16]),
                  seed=0)  # fmt: skip
    model.learn(300)
    recorded = {}
    sample = model.replay_buffer.sample

    def record(*args, **kwargs):
        recorded["batch"] = sample(*args, **kwargs)
        return recorded["batch"]

    monkeypatch.setattr(model.replay_buffer, "sample", record)
    before, optimizer_state = copy.deepcopy(model.policy), copy.deepcopy(model.policy.optimizer.state_dict())
    model.train(gradient_steps=1, batch_size=32)
    batch = recorded["batch"]
    assert batch.weights.min() < 1.0  # the weights are not all one: the check below can tell them apart

    def reference_step(weighted):
        policy = copy.deepcopy(before)
        policy.optimizer.load_state_dict(optimizer_state)
        with th.no_grad():
            target, _ = __import__("sb3_tedqn.targets", fromlist=["blended_target"]).blended_target(
                batch.rewards, batch.dones, model.gamma, policy.target_ensemble(batch.next_observations),
                policy.target_ensemble.weights(1.0), model.target_mix,
                online_next_q=policy.q_net(batch.next_observations), next_actions=batch.next_actions,
                next_action_valid=batch.next_action_valid, exploration_rate=model.exploration_rate,
            )  # fmt: skip
        q = policy.q_net(batch.observations).gather(1, batch.actions.long())
        error = (target - q).abs()
        huber = th.where(error < 1, 0.5 * error**2, error - 0.5)
        loss = (batch.weights * huber).sum() / len(huber) if weighted else huber.mean()
        policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
        policy.optimizer.step()
        return policy, error.detach()

    reference, error = reference_step(weighted=True)
    for name, value in model.policy.q_net.state_dict().items():
        assert th.allclose(value, reference.q_net.state_dict()[name], atol=1e-6), name
    expected = (error.numpy().ravel() + model.replay_buffer.epsilon) ** model.replay_buffer.alpha
    assert np.allclose(model.replay_buffer.tree.leaves[batch.leaves], expected, rtol=1e-5)
    unweighted, _ = reference_step(weighted=False)
    trained = model.policy.q_net.state_dict()
    assert not all(th.allclose(value, unweighted.q_net.state_dict()[name], atol=1e-6) for name, value in trained.items())


@pytest.mark.parametrize("algo", [DQN, DDQN, DSN, EDQN, ADQN, TEDQN])
@pytest.mark.parametrize("setting", ["plain", "n_steps", "n_envs", "optimize_memory_usage", "dict"])
def test_every_class_trains_with_prioritized_replay_and_dueling(algo, setting):
    kwargs = dict(learning_starts=50, buffer_size=400, batch_size=16, target_update_interval=25, seed=0,
                  replay_buffer_class=PrioritizedReplayBuffer)  # fmt: skip
    policy, env, buffer_class = "MlpPolicy", make_vec_env("CartPole-v1", seed=0), PrioritizedReplayBuffer
    if setting == "n_steps":
        kwargs["n_steps"], buffer_class = 3, PrioritizedNStepReplayBuffer
    elif setting == "n_envs":
        env = make_vec_env("CartPole-v1", n_envs=3, seed=0)
    elif setting == "optimize_memory_usage":
        kwargs.update(optimize_memory_usage=True, replay_buffer_kwargs=dict(handle_timeout_termination=False))
    elif setting == "dict":
        env = DummyVecEnv([lambda: BitFlippingEnv(n_bits=4, max_steps=4)])
        policy, buffer_class = "MultiInputPolicy", PrioritizedDictReplayBuffer
    model = algo(policy, env, policy_kwargs=dict(dueling=True, net_arch=[16]), **kwargs)
    assert type(model.replay_buffer) is buffer_class and isinstance(model.q_net, DuelingQNetwork)
    model.learn(300)
    leaves = model.replay_buffer.tree.leaves
    assert model._n_updates > 0 and len(np.unique(leaves[leaves > 0])) > 2  # priorities were updated


def test_her_with_priorities_fails_at_construction():
    env = DummyVecEnv([lambda: BitFlippingEnv(n_bits=4, max_steps=4)])
    with pytest.raises(ValueError, match="HerReplayBuffer cannot be prioritized"):
        TEDQN("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=dict(alpha=0.6))


@pytest.mark.parametrize(("key", "value"), [("alpha", 1.5), ("beta", -0.1), ("epsilon", 0), ("final_beta", "1")])
def test_bad_buffer_arguments_are_named(key, value):
    with pytest.raises(ValueError, match=key):
        TEDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=PrioritizedReplayBuffer, replay_buffer_kwargs={key: value})


def test_dueling_forward_is_value_plus_centred_advantages():
    model = TEDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(dueling=True, net_arch=[32, 32]), seed=0)
    obs = th.randn(10, 4)
    q_net = model.q_net.q_net
    hidden = q_net[:-2](obs)  # the shared MLP, up to the last linear layer
    weight, bias = q_net[-2].weight, q_net[-2].bias
    value = hidden @ weight[0] + bias[0]  # [10]
    advantages = hidden @ weight[1:].T + bias[1:]  # [10, 2]
    reference = value[:, None] + advantages - advantages.mean(dim=1, keepdim=True)
    assert th.allclose(model.q_net(obs), reference, atol=1e-6)
    assert model.q_net(obs).shape == (10, 2)


@pytest.mark.parametrize("policy", ["MlpPolicy", "CnnPolicy"])
def test_the_batched_ensemble_evaluates_each_dueling_snapshot(policy):
    """Every member of the target ensemble, evaluated in one batched call (the hand-batched MLP path, or vmap for
    a CNN), equals the dueling network with that member's parameters; the MLP takes the hand-batched path."""
    if policy == "CnnPolicy":
        env = DummyVecEnv([lambda: gym.wrappers.TransformObservation(
            gym.make("CartPole-v1"), lambda o: np.zeros((36, 36, 1), np.uint8),
            gym.spaces.Box(0, 255, (36, 36, 1), np.uint8))])  # fmt: skip
        obs = th.randint(0, 255, (5, 1, 36, 36)).float()
    else:
        env, obs = "CartPole-v1", th.randn(5, 4)
    model = TEDQN(policy, env, n_targets=3, policy_kwargs=dict(dueling=True), buffer_size=100, seed=0)
    ensemble = model.policy.target_ensemble
    for _ in range(3):
        with th.no_grad():
            for parameter in model.q_net_target.parameters():
                parameter.add_(th.randn_like(parameter) * 0.1)
        ensemble.push(model.q_net_target)
    assert (ensemble._mlp is not None) == (policy == "MlpPolicy")
    together = ensemble(obs)
    for slot in range(3):
        alone = functional_call(ensemble.template, ensemble.member_state(slot), (obs,))
        assert th.allclose(together[slot], alone, atol=1e-5)


def test_dueling_models_save_and_load(tmp_path):
    model = DDQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(dueling=True), buffer_size=100, seed=0)
    model.save(tmp_path / "model.zip")
    loaded = DDQN.load(tmp_path / "model.zip")
    assert isinstance(loaded.q_net, DuelingQNetwork)
    obs = th.randn(3, 4)
    assert th.equal(loaded.q_net(obs), model.q_net(obs))


def test_one_leaf_updates_keep_every_sum_and_the_minimum_exact():
    """The one-leaf path of SumTree.update (every add) leaves each level equal, bit for bit, to the sums of the level
    below recomputed in full, and the minimum to a search over every leaf, through single and batched updates
    mixed; control: a sum off by one ulp is caught by the comparison."""
    from sb3_tedqn.prioritized import SumTree

    rng = np.random.default_rng(0)
    tree = SumTree(5_000)
    for step in range(3_000):
        if step % 7 == 0:
            leaves = rng.choice(5_000, size=32, replace=False)
            tree.update(leaves, rng.random(32))
        else:
            tree.update(np.array([rng.integers(5_000)]), np.array([rng.random() * (step % 5)]))  # zeros too
    for below, level in zip(tree.levels[:-1], tree.levels[1:], strict=True):
        sums = below.reshape(-1, tree.branching).sum(axis=1)  # a level is padded with zeros to whole groups
        assert np.array_equal(level[: len(sums)], sums) and not level[len(sums) :].any()
    positive = tree.leaves[tree.leaves > 0]
    assert tree.min() == positive.min() and tree.leaves[tree._argmin] == positive.min()
    sums = tree.levels[0].reshape(-1, tree.branching).sum(axis=1)
    off = tree.levels[1][: len(sums)].copy()
    off[3] = np.nextafter(off[3], np.inf)
    assert not np.array_equal(off, sums)
