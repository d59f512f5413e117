"""
The paper's overestimation diagnostic (its Fig. 2b) as an SB3 callback.

Every ``eval_freq`` calls it logs, with the online network:

- ``eval/heldout_q``: the mean of max_a Q(s, a) over a fixed held-out set of states (collected once, before
  training, by a uniformly random policy in a separately seeded copy of the env: the same set for every
  algorithm and seed when ``heldout_seed`` is the same);
- ``eval/predicted_q`` and ``eval/discounted_return``: over ``n_eval_episodes`` greedy episodes, the mean of
  max_a Q(s_t, a) over the visited states and the mean of the discounted return actually obtained from them,
  G_t = Σ_k γ^k r_{t+k}; ``eval/overestimation`` is their difference (positive: the values are too high).

With ``log_path`` the series are also saved to ``<log_path>/q_diagnostic.npz`` (timesteps, heldout_q,
predicted_q, discounted_return), which ``sb3-tedqn report`` reads. From an RL Zoo YAML entry::

    callback:
      - sb3_tedqn.callbacks.QDiagnosticCallback:
          eval_freq: 5000
"""

import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback


class QDiagnosticCallback(BaseCallback):
    """
    :param eval_freq: evaluate every ``eval_freq`` calls of the callback (env steps of one env)
    :param n_heldout_states: size of the held-out set
    :param n_eval_episodes: greedy episodes for the predicted-vs-actual comparison
    :param heldout_seed: seed of the env copy and of the random policy that collect the held-out set
    :param env_id: the env to copy (default: the training env's id)
    :param log_path: folder for ``q_diagnostic.npz`` (none: not saved)
    """

    def __init__(
        self,
        eval_freq: int = 5_000,
        n_heldout_states: int = 512,
        n_eval_episodes: int = 3,
        heldout_seed: int = 12_345,
        env_id: str | None = None,
        log_path: str | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.eval_freq = eval_freq
        self.n_heldout_states = n_heldout_states
        self.n_eval_episodes = n_eval_episodes
        self.heldout_seed = heldout_seed
        self.env_id = env_id
        self.log_path = log_path
        self.heldout_states: np.ndarray | None = None
        self.history: dict[str, list[float]] = {"timesteps": [], "heldout_q": [], "predicted_q": [], "discounted_return": []}
        self._eval_env: gym.Env | None = None

    def _init_callback(self) -> None:
        env_id = self.env_id or self.training_env.get_attr("spec", indices=[0])[0].id
        self._eval_env = gym.make(env_id)
        states: list[Any] = []
        obs, _ = self._eval_env.reset(seed=self.heldout_seed)
        self._eval_env.action_space.seed(self.heldout_seed)
        while len(states) < self.n_heldout_states:
            states.append(obs)
            obs, _, terminated, truncated, _ = self._eval_env.step(self._eval_env.action_space.sample())
            if terminated or truncated:
                obs, _ = self._eval_env.reset()
        self.heldout_states = np.array(states)
        self._episode_seed = self.heldout_seed + 1

    @th.no_grad()
    def _max_q(self, observations: np.ndarray) -> np.ndarray:
        policy = self.model.policy
        obs_tensor, _ = policy.obs_to_tensor(observations)
        training = policy.training
        policy.set_training_mode(False)
        q_values = policy.q_net(obs_tensor)  # type: ignore[operator]
        policy.set_training_mode(training)
        return q_values.max(dim=1)[0].cpu().numpy()

    def evaluate(self) -> dict[str, float]:
        """One evaluation: the held-out mean max-Q, and predicted vs actual discounted return on greedy episodes."""
        assert self.heldout_states is not None and self._eval_env is not None, "the callback was not initialised"
        gamma = float(getattr(self.model, "gamma", 0.99))
        predicted, actual = [], []
        for _ in range(self.n_eval_episodes):
            obs, _ = self._eval_env.reset(seed=self._episode_seed)
            self._episode_seed += 1
            observations, rewards, done = [], [], False
            while not done:
                observations.append(obs)
                action, _ = self.model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = self._eval_env.step(action)
                rewards.append(float(reward))
                done = terminated or truncated
            returns = np.zeros(len(rewards))
            running = 0.0
            for t in reversed(range(len(rewards))):
                running = rewards[t] + gamma * running
                returns[t] = running
            predicted.extend(self._max_q(np.array(observations)).tolist())
            actual.extend(returns.tolist())
        return {
            "heldout_q": float(self._max_q(self.heldout_states).mean()),
            "predicted_q": float(np.mean(predicted)),
            "discounted_return": float(np.mean(actual)),
        }

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            result = self.evaluate()
            self.history["timesteps"].append(float(self.num_timesteps))
            for key, value in result.items():
                self.history[key].append(value)
                self.logger.record(f"eval/{key}", value)
            self.logger.record("eval/overestimation", result["predicted_q"] - result["discounted_return"])
            if self.log_path is not None:
                os.makedirs(self.log_path, exist_ok=True)
                arrays: dict[str, Any] = {key: np.array(values) for key, values in self.history.items()}
                np.savez(os.path.join(self.log_path, "q_diagnostic.npz"), **arrays)
        return True

    def _on_training_end(self) -> None:
        if self._eval_env is not None:
            self._eval_env.close()

    def __getstate__(self) -> dict[str, Any]:  # the eval env is not pickled
        state = self.__dict__.copy()
        state["_eval_env"] = None
        return state
