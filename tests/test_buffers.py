"""The next actions of NextActionReplayBuffer against a brute-force replay of the same stream of steps."""

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_tedqn.buffers import DictNextActionReplayBuffer, NextActionReplayBuffer

N_ACTIONS = 5

# One step of the stream: per env, (action, event) with event 0 = continue, 1 = terminated, 2 = truncated,
# 3 = the next observation does not follow (a reset outside auto-reset); plus whether break_chain() is called.
step = st.tuples(st.lists(st.tuples(st.integers(0, N_ACTIONS - 1), st.integers(0, 3)), min_size=4, max_size=4), st.booleans())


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
    # an observation is (env, step within its chain, chain id): a fresh start gets a chain id never used before,
    # so it never equals the previous next observation
    fresh = iter(range(1, 10**6))
    current = np.array([[e, 0, next(fresh)] for e in range(n_envs)], dtype=np.float32)
    history = []  # per step: (actions, dones, chain_continues_from_previous_step per env)
    broken = np.ones(n_envs, dtype=bool)
    for env_events, call_break in steps:
        env_events = env_events[:n_envs]
        if call_break:
            buffer.break_chain()
            broken[:] = True
        actions = np.array([a for a, _ in env_events])
        events = np.array([e for _, e in env_events])
        next_obs = current.copy()
        next_obs[:, 1] += 0.5
        dones = events > 0
        infos = [{"TimeLimit.truncated": bool(e == 2)} for e in events]
        history.append((actions, dones & (events < 3), ~broken.copy()))
        obs_to_store = {"a": current, "b": current[:, 1:2]} if dict_obs else current
        next_to_store = {"a": next_obs, "b": next_obs[:, 1:2]} if dict_obs else next_obs
        # event 3 is stored as a plain continuing step whose successor starts elsewhere
        buffer.add(obs_to_store, next_to_store, actions, np.zeros(n_envs), dones & (events < 3), infos)
        current = next_obs.copy()
        broken[:] = False
        for e in range(n_envs):
            if events[e] > 0:  # reset episode (or discontinuity): the next stored obs does not follow
                current[e] = [e, 0, next(fresh)]
                broken[e] = True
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


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
@pytest.mark.parametrize("n_envs", [1, 3])
def test_samples_equal_sb3_buffer(optimize_memory_usage, n_envs):
    """Same stream, same seed: the same batches (and the same random draws) as SB3's ReplayBuffer."""
    rng = np.random.default_rng(0)
    kwargs = dict(device="cpu", n_envs=n_envs, optimize_memory_usage=optimize_memory_usage,
                  handle_timeout_termination=not optimize_memory_usage)  # fmt: skip
    obs_space = spaces.Box(-10, 10, (3,), np.float32)
    ours = NextActionReplayBuffer(40, obs_space, spaces.Discrete(3), **kwargs)
    theirs = ReplayBuffer(40, obs_space, spaces.Discrete(3), **kwargs)
    obs = rng.normal(size=(n_envs, 3)).astype(np.float32)
    for _ in range(60):
        next_obs = rng.normal(size=(n_envs, 3)).astype(np.float32)
        action, reward = rng.integers(0, 3, n_envs), rng.normal(size=n_envs)
        done = rng.random(n_envs) < 0.2
        infos = [{"TimeLimit.truncated": bool(rng.random() < 0.5)} for _ in range(n_envs)]
        for buffer in (ours, theirs):
            buffer.add(obs, next_obs, action, reward, done, infos)
        obs = next_obs
    np.random.seed(5)
    a = ours.sample(16)
    state_a = np.random.get_state()[1].copy()
    np.random.seed(5)
    b = theirs.sample(16)
    assert np.array_equal(state_a, np.random.get_state()[1])
    for field in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert (getattr(a, field) == getattr(b, field)).all(), field
    assert a.next_actions.shape == (16, 1) and a.next_action_valid.dtype == __import__("torch").bool
