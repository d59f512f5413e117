"""
The paper's overestimation diagnostic (its Fig. 2b) as an SB3 callback.

Every ``eval_freq`` calls it logs, with the online network:

- ``eval/heldout_q``: the mean of max_a Q(s, a) over a fixed held-out set of states (collected once, before
  training, by a uniformly random policy in a separately seeded copy of the env: the same set for every
  algorithm and seed when ``heldout_seed`` is the same);
- ``eval/predicted_q`` and ``eval/discounted_return``: over ``n_eval_episodes`` greedy episodes, the mean of
  max_a Q(s_t, a) over the visited states and the mean of the discounted return actually obtained from them,
  G_t = Σ_k γ^k r_{t+k}; ``eval/overestimation`` is their difference (positive: the values are too high).

Against the bound on true values, max(r_max, 0) / (1 − γ) (``value_bound``, or else from the largest reward the
replay buffer holds, where the rewards take a few distinct values; see ``sb3_tedqn.instability``), it also logs
``eval/value_bound`` and ``eval/over_bound`` (1 when the held-out max Q is above the bound, else 0), and warns once,
naming the step and what to try, when the held-out max Q first passes it.

With ``log_path`` the series are also saved to ``<log_path>/q_diagnostic.npz`` (timesteps, heldout_q,
predicted_q, discounted_return), which ``sb3-tedqn report`` reads. From an RL Zoo YAML entry::

    callback:
      - sb3_tedqn.callbacks.QDiagnosticCallback:
          eval_freq: 5000
"""

import os
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_tedqn import instability


class ValuesOverBoundWarning(UserWarning):
    """The held-out max Q passed the bound on true values: the run's values are diverging."""


class QDiagnosticCallback(BaseCallback):
    """
    :param eval_freq: evaluate every ``eval_freq`` calls of the callback (env steps of one env)
    :param n_heldout_states: size of the held-out set
    :param n_eval_episodes: greedy episodes for the predicted-vs-actual comparison
    :param heldout_seed: seed of the env copy and of the random policy that collect the held-out set
    :param env_id: the env to copy (default: the training env's id)
    :param max_episode_steps: end each greedy episode after this many steps (a truncation, as a ``TimeLimit``
        gives; none: the env's own limit, if any). Set it where a greedy policy can stall in an episode that does
        not end: MinAtar's Seaquest, for example, where a sub held at the surface uses no oxygen
    :param log_path: folder for ``q_diagnostic.npz`` (none: not saved)
    :param value_bound: the bound on true values, r_max / (1 - gamma) (none: from the largest reward in the replay
        buffer, where the rewards take a few distinct values; a shaped reward then gives no bound)
    :param warn: warn once when the held-out max Q passes the bound
    """

    def __init__(
        self,
        eval_freq: int = 5_000,
        n_heldout_states: int = 512,
        n_eval_episodes: int = 3,
        heldout_seed: int = 12_345,
        env_id: str | None = None,
        max_episode_steps: int | None = None,
        log_path: str | None = None,
        value_bound: float | None = None,
        warn: bool = True,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.eval_freq = eval_freq
        self.n_heldout_states = n_heldout_states
        self.n_eval_episodes = n_eval_episodes
        self.heldout_seed = heldout_seed
        self.env_id = env_id
        self.max_episode_steps = max_episode_steps
        self.log_path = log_path
        self.value_bound = value_bound
        self.warn = warn
        self.warned_at: int | None = None  # the step of the warning, once given
        self.heldout_states: np.ndarray | None = None
        self.history: dict[str, list[float]] = {"timesteps": [], "heldout_q": [], "predicted_q": [], "discounted_return": []}
        self._eval_env: gym.Env | None = None

    def _init_callback(self) -> None:
        env_id = self.env_id or self.training_env.get_attr("spec", indices=[0])[0].id
        self._eval_env = gym.make(env_id, max_episode_steps=self.max_episode_steps)
        self.heldout_states, _ = heldout_states(self._eval_env, self.n_heldout_states, self.heldout_seed)
        self._episode_seed = self.heldout_seed + 1

    def evaluate(self) -> dict[str, float]:
        """One evaluation: the held-out mean max-Q, and predicted vs actual discounted return on greedy episodes."""
        assert self.heldout_states is not None and self._eval_env is not None, "the callback was not initialised"
        gamma = float(getattr(self.model, "gamma", 0.99))
        predicted, actual, _ = greedy_episodes(self.model, self._eval_env, self.n_eval_episodes, self._episode_seed, gamma)
        self._episode_seed += self.n_eval_episodes
        return {
            "heldout_q": float(max_q(self.model.policy, self.heldout_states).mean()),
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
            self._check_bound(result["heldout_q"])
            if self.log_path is not None:
                os.makedirs(self.log_path, exist_ok=True)
                arrays: dict[str, Any] = {key: np.array(values) for key, values in self.history.items()}
                np.savez(os.path.join(self.log_path, "q_diagnostic.npz"), **arrays)
        return True

    def bound(self) -> instability.Bound | None:
        """The bound on true values: given, or from the largest reward the replay buffer holds (None: no useful one)."""
        gamma = float(getattr(self.model, "gamma", 0.99))
        if self.value_bound is not None:
            return instability.Bound(float(self.value_bound), float(self.value_bound) * (1 - gamma), "value_bound")
        buffer = getattr(self.model, "replay_buffer", None)
        rewards = getattr(buffer, "rewards", None)
        if rewards is None:
            return None
        held = buffer.buffer_size if buffer.full else buffer.pos  # type: ignore[union-attr]
        return instability.bound_from_rewards(rewards[:held], gamma)

    def _check_bound(self, heldout_q: float) -> None:
        bound = self.bound()
        if bound is None:
            return
        over = instability.over_bound(heldout_q, bound)
        self.logger.record("eval/value_bound", bound.value)
        self.logger.record("eval/over_bound", int(over))
        if over and self.warn and self.warned_at is None:
            self.warned_at = self.num_timesteps
            env_id = self.env_id or self.training_env.get_attr("spec", indices=[0])[0].id
            # the advice `sb3-tedqn diagnose` gives the same run: DQN's for DQN, another for DQN + LayerNorm, an
            # ensemble or the recommended setting
            sentence, command = instability.advice_for("over_bound", instability.run_kind(self.model), env_id)
            what = f"{sentence} Next: {command}"
            warnings.warn(
                f"At step {self.num_timesteps} the held-out max Q ({heldout_q:.1f}) passed the bound on true values "
                f"{bound.value:.1f} = max(r_max, 0) / (1 - gamma), r_max {bound.r_max:g} ({bound.source}): the values "
                f"are diverging. {what}",
                ValuesOverBoundWarning,
                stacklevel=2,
            )

    def _on_training_end(self) -> None:
        if self._eval_env is not None:
            self._eval_env.close()

    def __getstate__(self) -> dict[str, Any]:  # the eval env is not pickled
        state = self.__dict__.copy()
        state["_eval_env"] = None
        return state


def heldout_states(env: gym.Env, n_states: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n_states`` states visited by a uniformly random policy in ``env`` (reset with ``seed``, actions seeded with
    it), and the rewards it received on the way."""
    states: list[Any] = []
    rewards: list[float] = []
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    while len(states) < n_states:
        states.append(obs)
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        rewards.append(float(reward))
        if terminated or truncated:
            obs, _ = env.reset()
    return np.array(states), np.array(rewards)


@th.no_grad()
def max_q(policy: Any, observations: np.ndarray) -> np.ndarray:
    """max_a Q(s, a) of the policy's online network at each observation, in eval mode."""
    obs_tensor, _ = policy.obs_to_tensor(observations)
    training = policy.training
    policy.set_training_mode(False)
    q_values = policy.q_net(obs_tensor)
    policy.set_training_mode(training)
    return q_values.max(dim=1)[0].cpu().numpy()


def greedy_episodes(
    model: Any, env: gym.Env, episodes: int, first_seed: int, gamma: float, chunk: int = 10_000
) -> tuple[list[float], list[float], list[float]]:
    """Over ``episodes`` greedy episodes (seeded ``first_seed``, ``first_seed + 1``, ...): max_a Q(s_t, a) at every
    visited state, the discounted return G_t obtained from it, and every reward received. The values are computed
    ``chunk`` states at a time as the episode goes, so a long episode holds at most ``chunk`` observations."""
    predicted: list[float] = []
    actual: list[float] = []
    received: list[float] = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=first_seed + episode)
        observations, rewards, done = [], [], False
        while not done:
            observations.append(obs)
            action, _ = model.predict(obs, deterministic=True)
            if isinstance(action, np.ndarray):  # a plain action (toy-text envs index tables with it); a discrete
                action = action.reshape(-1)[0].item()  # observation (FrozenLake-v1's) is predicted as a batch of one
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(float(reward))
            done = terminated or truncated
            if done or len(observations) == chunk:
                predicted.extend(max_q(model.policy, np.array(observations)).tolist())
                observations = []
        returns = np.zeros(len(rewards))
        running = 0.0
        for t in reversed(range(len(rewards))):
            running = rewards[t] + gamma * running
            returns[t] = running
        actual.extend(returns.tolist())
        received.extend(rewards)
    return predicted, actual, received
