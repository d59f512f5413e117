"""Small test environments."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class DictObsEnv(gym.Env):
    """A Dict-observation walk on a line: reach the right end; time limit after 30 steps."""

    def __init__(self, size: int = 6, max_steps: int = 30):
        self.size, self.max_steps = size, max_steps
        self.observation_space = spaces.Dict(
            {"position": spaces.Box(0.0, 1.0, (1,), np.float32), "noise": spaces.Box(-1.0, 1.0, (2,), np.float32)}
        )
        self.action_space = spaces.Discrete(2)

    def _obs(self):
        return {
            "position": np.array([self.pos / self.size], np.float32),
            "noise": self.np_random.uniform(-1, 1, 2).astype(np.float32),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = max(0, self.pos + (1 if action == 1 else -1))
        self.t += 1
        terminated = self.pos >= self.size
        return self._obs(), float(terminated), terminated, self.t >= self.max_steps, {}


class ImageEnv(gym.Env):
    """A tiny image-observation env (36x36x1 uint8), enough for a CNN policy to run."""

    def __init__(self, max_steps: int = 20):
        self.max_steps = max_steps
        self.observation_space = spaces.Box(0, 255, (36, 36, 1), np.uint8)
        self.action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.t += 1
        return (
            self.np_random.integers(0, 255, (36, 36, 1), dtype=np.uint8),
            float(action == 1),
            False,
            self.t >= self.max_steps,
            {},
        )


class EndlessEnv(gym.Env):
    """An episode that never ends (no termination, no time limit): a reward of 1 every step, whatever the action.
    Past ``fail_after`` steps in one episode it raises, so that a test of a limit fails instead of hanging."""

    metadata = {"render_modes": ["rgb_array"]}
    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, render_mode=None, fail_after: int = 100_000):
        self.render_mode, self.fail_after = render_mode, fail_after

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        if self.t > self.fail_after:
            raise RuntimeError(f"the episode ran past {self.fail_after} steps: nothing ended it")
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), 1.0, False, False, {}

    def render(self):
        return np.zeros((4, 4, 3), np.uint8)
