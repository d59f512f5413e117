"""The next actions of NextActionReplayBuffer against a brute-force replay of the same stream of steps."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_tedqn.buffers import (
    DictNextActionReplayBuffer,
    NextActionHerReplayBuffer,
    NextActionReplayBuffer,
    NStepNextActionReplayBuffer,
)

N_ACTIONS = 5

# One step of the stream: per env, (action, event) with event 0 = continue, 1 = terminated, 2 = truncated,
# 3 = the next observation does not follow (a reset outside auto-reset); plus whether break_chain() is called.
step = st.tuples(st.lists(st.tuples(st.integers(0, N_ACTIONS - 1), st.integers(0, 3)), min_size=4, max_size=4), st.booleans())


def feed_stream(buffer, n_envs, steps, dict_obs=False):
    """
    Feed ``steps`` (see ``step``; rewards are distinct numbers) into ``buffer``. Returns the log of the stream,
    one entry per step: (actions, rewards, terminated, truncated, next_obs, continues_from_previous) per env.
    An observation is (env, step within its chain, chain id): a fresh start gets a chain id never used before,
    so it never equals the previous next observation. Event 3 is stored as a plain continuing step whose
    successor starts elsewhere.
    """
    fresh = iter(range(1, 10**6))
    current = np.array([[e, 0, next(fresh)] for e in range(n_envs)], dtype=np.float32)
    log, broken = [], np.ones(n_envs, dtype=bool)
    for t, (env_events, call_break) in enumerate(steps):
        env_events = env_events[:n_envs]
        if call_break:
            buffer.break_chain()
            broken[:] = True
        actions = np.array([a for a, _ in env_events])
        events = np.array([e for _, e in env_events])
        rewards = (t + 1) + 0.01 * np.arange(n_envs)
        next_obs = current.copy()
        next_obs[:, 1] += 0.5
        terminated, truncated = events == 1, events == 2
        infos = [{"TimeLimit.truncated": bool(x)} for x in truncated]
        log.append((actions, rewards, terminated, truncated, next_obs.copy(), ~broken.copy()))
        obs_to_store = {"a": current, "b": current[:, 1:2]} if dict_obs else current
        next_to_store = {"a": next_obs, "b": next_obs[:, 1:2]} if dict_obs else next_obs
        buffer.add(obs_to_store, next_to_store, actions, rewards, terminated | truncated, infos)
        current = next_obs.copy()
        broken[:] = False
        for e in range(n_envs):
            if events[e] > 0:  # a reset (after an episode's end), or a discontinuity (event 3)
                current[e] = [e, 0, next(fresh)]
                broken[e] = True
    return log


def run_stream(buffer_cls, n_envs, rows, steps, optimize_memory_usage, dict_obs=False):
    if dict_obs:
        obs_space = spaces.Dict({"a": spaces.Box(-1e9, 1e9, (3,), np.float32), "b": spaces.Box(-1e9, 1e9, (1,), np.float32)})
    else:
        obs_space = spaces.Box(-1e9, 1e9, (3,), np.float32)
    buffer = buffer_cls(
        rows * n_envs,
        obs_space,
        spaces.Discrete(N_ACTIONS),
        device="cpu",
        n_envs=n_envs,
        optimize_memory_usage=optimize_memory_usage,
        handle_timeout_termination=not optimize_memory_usage,
    )
    log = feed_stream(buffer, n_envs, steps, dict_obs)
    # per step: (actions, dones, chain_continues_from_previous_step per env)
    history = [(actions, terminated | truncated, follows) for actions, _, terminated, truncated, _, follows in log]
    return buffer, history


def expected_next_actions(history, rows, n_envs, optimize_memory_usage):
    """(row, env) -> next action, for every stored transition whose next action is known, by brute force."""
    total = len(history)
    expected = {}
    first_stored = max(0, total - rows)
    for t in range(first_stored, total):
        if optimize_memory_usage and total >= rows and t == first_stored:
            continue  # its observation was overwritten: never sampled
        for e in range(n_envs):
            _, dones, _ = history[t]
            known = t + 1 < total and not dones[e] and history[t + 1][2][e] and rows > 1
            expected[(t % rows, e)] = int(history[t + 1][0][e]) if known else None
    return expected


@settings(max_examples=400, deadline=None)
@given(
    n_envs=st.integers(1, 4),
    rows=st.integers(1, 7),
    steps=st.lists(step, min_size=1, max_size=30),
    optimize_memory_usage=st.booleans(),
    dict_obs=st.booleans(),
)
def test_next_actions_match_brute_force(n_envs, rows, steps, optimize_memory_usage, dict_obs):
    if dict_obs:
        optimize_memory_usage = False  # SB3's DictReplayBuffer does not support it
    buffer_cls = DictNextActionReplayBuffer if dict_obs else NextActionReplayBuffer
    buffer, history = run_stream(buffer_cls, n_envs, rows, steps, optimize_memory_usage, dict_obs)
    for (row, e), action in expected_next_actions(history, rows, n_envs, optimize_memory_usage).items():
        assert buffer.next_action_valid[row, e] == (action is not None), (row, e)
        if action is not None:
            assert buffer.next_actions[row, e, 0] == action, (row, e)
        assert 0 <= buffer.next_actions[row, e, 0] < N_ACTIONS  # always a valid action index


def test_brute_force_reference_sees_a_wrong_buffer():
    """The reference is strict enough to catch the naive 'next row' rule."""
    steps = [([(1, 0)] * 4, False), ([(2, 2)] * 4, False), ([(3, 0)] * 4, False), ([(4, 0)] * 4, False)]
    buffer, history = run_stream(NextActionReplayBuffer, 1, 8, steps, False)
    expected = expected_next_actions(history, 8, 1, False)
    naive = {(row, 0): int(buffer.actions[row + 1, 0, 0]) if row + 1 < len(history) else None for row in range(len(history))}
    assert naive != expected  # the truncated row 1 has no next action; the naive rule gives it 3


def sample_both(ours, theirs, n_envs, n_adds, batch_size, seed):
    """Add one random stream to both buffers, then sample both with one seed; checks the draws are the same."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n_envs, 3)).astype(np.float32)
    for _ in range(n_adds):
        next_obs = rng.normal(size=(n_envs, 3)).astype(np.float32)
        action, reward = rng.integers(0, 3, n_envs), rng.normal(size=n_envs)
        done = rng.random(n_envs) < 0.2
        infos = [{"TimeLimit.truncated": bool(rng.random() < 0.5)} for _ in range(n_envs)]
        for buffer in (ours, theirs):
            buffer.add(obs, next_obs, action, reward, done, infos)
        obs = np.where(done[:, None], rng.normal(size=(n_envs, 3)), next_obs).astype(np.float32)
    np.random.seed(5)
    a = ours.sample(batch_size)
    state_a = np.random.get_state()[1].copy()
    np.random.seed(5)
    b = theirs.sample(batch_size)
    assert np.array_equal(state_a, np.random.get_state()[1])
    return a, b


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
@pytest.mark.parametrize("n_envs", [1, 3])
def test_samples_equal_sb3_buffer(optimize_memory_usage, n_envs):
    """Same stream, same seed: the same batches (and the same random draws) as SB3's ReplayBuffer."""
    kwargs = dict(device="cpu", n_envs=n_envs, optimize_memory_usage=optimize_memory_usage,
                  handle_timeout_termination=not optimize_memory_usage)  # fmt: skip
    obs_space = spaces.Box(-10, 10, (3,), np.float32)
    ours = NextActionReplayBuffer(40, obs_space, spaces.Discrete(3), **kwargs)
    theirs = ReplayBuffer(40, obs_space, spaces.Discrete(3), **kwargs)
    a, b = sample_both(ours, theirs, n_envs, n_adds=60, batch_size=16, seed=0)
    for field in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert (getattr(a, field) == getattr(b, field)).all(), field
    assert a.next_actions.shape == (16, 1) and a.next_action_valid.dtype == __import__("torch").bool


# ---- n-step returns: SB3's n-step window, and the action taken where it bootstraps ----------------------------

GAMMA = 0.9


def n_step_reference(log, t, e, n):
    """
    By brute force along env e's own trajectory from step t: (n-step return, discount, bootstrap observation,
    terminal, action taken at the bootstrap observation or None).
    """
    total, ret = len(log), 0.0
    for k in range(n):
        _, rewards, terminated, truncated, next_obs, _ = log[t + k]
        ret += GAMMA**k * rewards[e]
        newest = t + k == total - 1
        follows = not newest and log[t + k + 1][5][e]
        if terminated[e] or truncated[e] or not follows or k == n - 1:
            break
    next_action = int(log[t + k + 1][0][e]) if follows and not (terminated[e] or truncated[e]) else None
    return ret, GAMMA ** (k + 1), next_obs[e], bool(terminated[e]), next_action


def sample_everything(buffer, repeats=6, seed=0):
    """Samples of every stored row (several times, so that every env is drawn), with the env index of each."""
    np.random.seed(seed)
    rows = np.arange(buffer.buffer_size if buffer.full else buffer.pos)
    batch = np.repeat(rows, repeats * buffer.n_envs)
    state = np.random.get_state()
    env_indices = np.random.randint(0, buffer.n_envs, size=batch.shape)
    np.random.set_state(state)
    return batch, env_indices, buffer._get_samples(batch)


def _n_step_buffer(n_envs, rows, n):
    obs_space = spaces.Box(-1e9, 1e9, (3,), np.float32)
    return NStepNextActionReplayBuffer(
        rows * n_envs, obs_space, spaces.Discrete(N_ACTIONS), device="cpu", n_envs=n_envs, n_steps=n, gamma=GAMMA
    )


def check_n_step(buffer, log, n, reference=n_step_reference):
    rows = buffer.buffer_size
    batch, env_indices, samples = sample_everything(buffer)
    total = len(log)
    for i, (row, e) in enumerate(zip(batch, env_indices, strict=True)):
        # the stored row holds the newest step t with t % rows == row
        t = max(s for s in range(total) if s % rows == row)
        ret, discount, bootstrap_obs, terminal, next_action = reference(log, t, e, n)
        assert np.isclose(samples.rewards[i, 0].item(), ret, rtol=1e-6), (t, e)
        assert np.isclose(samples.discounts[i, 0].item(), discount, rtol=1e-6), (t, e)
        assert np.array_equal(samples.next_observations[i].numpy(), bootstrap_obs), (t, e)
        assert samples.dones[i, 0].item() == float(terminal), (t, e)
        assert samples.next_action_valid[i, 0].item() == (next_action is not None), (t, e)
        if next_action is not None:
            assert samples.next_actions[i, 0].item() == next_action, (t, e)


@settings(max_examples=300, deadline=None)
@given(
    n_envs=st.integers(1, 3),
    rows=st.integers(2, 8),
    n=st.integers(1, 4),
    steps=st.lists(step, min_size=1, max_size=30),
)
def test_n_step_next_actions_match_brute_force(n_envs, rows, n, steps):
    buffer = _n_step_buffer(n_envs, rows, n)
    log = feed_stream(buffer, n_envs, steps)
    check_n_step(buffer, log, n)


def test_n_step_reference_sees_a_wrong_rule():
    """The check above fails for a buffer that gives the action after the *first* step of the window."""
    steps = [([(a, 0)] * 4, False) for a in (1, 2, 3, 4, 0, 1)]
    buffer = _n_step_buffer(1, 8, 3)
    log = feed_stream(buffer, 1, steps)

    def first_step_action(log, t, e, n):
        ret, discount, obs, terminal, _ = n_step_reference(log, t, e, n)
        return ret, discount, obs, terminal, int(log[t + 1][0][e]) if t + 1 < len(log) else None

    with pytest.raises(AssertionError):
        check_n_step(buffer, log, 3, reference=first_step_action)
    check_n_step(buffer, log, 3)


@pytest.mark.parametrize("n_envs", [1, 3])
def test_n_step_samples_equal_sb3_n_step_buffer(n_envs):
    """Without broken chains, every n-step field is SB3's NStepReplayBuffer's, from the same random draws."""
    obs_space = spaces.Box(-10, 10, (3,), np.float32)
    kwargs = dict(device="cpu", n_envs=n_envs, n_steps=3, gamma=GAMMA)
    ours = NStepNextActionReplayBuffer(30 * n_envs, obs_space, spaces.Discrete(3), **kwargs)
    theirs = NStepReplayBuffer(30 * n_envs, obs_space, spaces.Discrete(3), **kwargs)
    a, b = sample_both(ours, theirs, n_envs, n_adds=70, batch_size=64, seed=1)  # the buffer wraps around
    for field in ("observations", "actions", "next_observations", "dones", "rewards", "discounts"):
        assert th.equal(getattr(a, field), getattr(b, field)), field


# ---- HER: a relabelled transition keeps the action taken next in its trajectory ---------------------------------


@pytest.mark.parametrize("n_envs", [1, 2])
def test_her_next_actions_match_brute_force(n_envs):
    n_bits, rng = 4, np.random.default_rng(n_envs)
    venv = DummyVecEnv([lambda: BitFlippingEnv(n_bits=n_bits, continuous=False)] * n_envs)
    goal = spaces.MultiBinary(n_bits)
    # the env's spaces plus "t", the id of each stored step, so that every sample can be traced back to its step
    obs_space = spaces.Dict({"observation": goal, "achieved_goal": goal, "desired_goal": goal,
                             "t": spaces.Box(0, 1e9, (1,), np.float32)})  # fmt: skip
    buffer = NextActionHerReplayBuffer(
        400, obs_space, spaces.Discrete(n_bits), venv, device="cpu", n_envs=n_envs, n_sampled_goal=4
    )

    def observation(ident, desired):
        bits = rng.integers(0, 2, (n_envs, n_bits))
        return {"observation": bits, "achieved_goal": bits, "desired_goal": desired, "t": ident[:, None].astype(np.float32)}

    expected, desired = {}, rng.integers(0, 2, (n_envs, n_bits))  # step id -> next action (None: unknown)
    ident = np.arange(n_envs)
    obs, previous = observation(ident, desired), [None] * n_envs
    for _ in range(120):
        actions = rng.integers(0, n_bits, n_envs)
        ends = rng.random(n_envs) < 0.25
        truncated = ends & (rng.random(n_envs) < 0.5)
        next_obs = observation(ident + n_envs, desired)  # its "t" is the next step's, as an env's next obs would be
        buffer.add(obs, next_obs, actions, np.zeros(n_envs), ends, [{"TimeLimit.truncated": bool(x)} for x in truncated])
        for e in range(n_envs):
            if previous[e] is not None:
                expected[previous[e]] = int(actions[e])
            expected[int(ident[e])] = None
            previous[e] = None if ends[e] else int(ident[e])
        ident = ident + n_envs
        desired = np.where(ends[:, None], rng.integers(0, 2, (n_envs, n_bits)), desired)
        obs = observation(ident, desired)
        for key in ("observation", "achieved_goal"):  # the episodes that go on continue from next_obs
            obs[key] = np.where(ends[:, None], obs[key], next_obs[key])

    np.random.seed(0)
    samples = buffer.sample(512)
    relabelled = 0
    for i in range(512):
        step = int(samples.observations["t"][i, 0])
        row, e = divmod(step, n_envs)
        stored_goal = buffer.observations["desired_goal"][row, e]
        relabelled += not np.array_equal(samples.observations["desired_goal"][i].numpy(), stored_goal)
        action = expected[step]
        assert samples.next_action_valid[i, 0].item() == (action is not None), step
        if action is not None:
            assert samples.next_actions[i, 0].item() == action, step
    assert relabelled > 100  # virtual transitions are among those checked
    assert samples.next_action_valid.any() and not samples.next_action_valid.all()
