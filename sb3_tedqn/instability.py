"""
The decision guide's diagnosis as rules: is a DQN run unstable, and in which way, and what to run next.

One place for the rules that ``QDiagnosticCallback``'s live warning, ``sb3-tedqn diagnose`` and the guide's
"What to set" table (docs/when.md, tested against ``ADVICE``) share, and the advice for a run of another
algorithm (``advice_for``):

- **the bound on true values**: with rewards of at most r_max a step and discount γ, no true value exceeds
  max(r_max, 0) / (1 − γ). r_max is given, or else the largest reward observed, but only where the rewards take
  a few distinct values (a reward per step, a step cost, a goal reward: CartPole-v1, Acrobot-v1, MountainCar-v0).
  A shaped reward of many values (LunarLander-v3's, with a one-off landing bonus) has no useful maximum: there the
  overestimation gap stands in;
- **over the bound**: the held-out max Q (the mean over held-out states of max_a Q(s, a)) above the bound;
- **overestimating** (no bound): the values predicted on greedy episodes exceed the discounted returns obtained
  from them by more than those returns' own size;
- **fell back**: the evaluated score reached the threshold and later came back to the floor, the score of a policy
  that has learned nothing (a seeded uniformly random policy's mean return), within a tenth of the way from the
  floor to the threshold.
"""

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: rewards of at most this many distinct values have a maximum worth bounding the values with
FEW_REWARD_VALUES = 10
#: "back to the floor": within this share of the way from the floor to the threshold
FLOOR_SHARE = 0.1


@dataclasses.dataclass(frozen=True)
class Bound:
    value: float  # max(r_max, 0) / (1 - gamma)
    r_max: float
    source: str  # where r_max comes from, in words


def value_bound(r_max: float, gamma: float, source: str) -> Bound:
    if not 0 <= gamma < 1:
        raise ValueError(f"the bound needs a discount 0 <= gamma < 1, got {gamma}")
    return Bound(max(float(r_max), 0.0) / (1.0 - gamma), float(r_max), source)


def bound_from_rewards(rewards: np.ndarray | Sequence[float], gamma: float) -> Bound | None:
    """The bound from the largest of the observed rewards, or None where they have no useful maximum (no reward
    observed, or a shaped reward of more than ``FEW_REWARD_VALUES`` distinct values)."""
    values = np.unique(np.asarray(rewards, dtype=np.float64).ravel())
    if values.size == 0 or values.size > FEW_REWARD_VALUES:
        return None
    return value_bound(float(values.max()), gamma, "the largest reward observed")


def rewards_are_shaped(rewards: np.ndarray | Sequence[float]) -> bool:
    return np.unique(np.asarray(rewards, dtype=np.float64).ravel()).size > FEW_REWARD_VALUES


def over_bound(heldout_q: float, bound: Bound) -> bool:
    """Whether the held-out max Q passed the bound; a NaN one (a network whose values went NaN) has diverged too."""
    return math.isnan(float(heldout_q)) or float(heldout_q) > bound.value


def overestimating(predicted_q: float, discounted_return: float) -> bool:
    """Where no bound is useful: the predicted values exceed the returns obtained by more than their own size (a NaN
    prediction counts as diverged)."""
    if math.isnan(float(predicted_q)):
        return True
    return float(predicted_q) - float(discounted_return) > max(abs(float(discounted_return)), 1.0)


def fell_back(scores: Sequence[float], threshold: float | None, floor: float) -> bool | None:
    """Whether the evaluated mean scores reached ``threshold`` and later came back to ``floor`` (within
    ``FLOOR_SHARE`` of the way up); None without a threshold, False where the threshold was never reached."""
    if threshold is None:
        return None
    scores = [float(s) for s in scores]
    first = next((i for i, s in enumerate(scores) if s >= threshold), None)
    if first is None:
        return False
    line = floor + FLOOR_SHARE * (threshold - floor)
    return any(s <= line for s in scores[first + 1 :])


def random_policy_score(env_id: str, episodes: int = 10, seed: int = 0) -> float:
    """The floor: the mean return of a uniformly random policy over ``episodes`` seeded episodes."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


@dataclasses.dataclass(frozen=True)
class Advice:
    verdict: str
    row: str  # the first cell of its row in the guide's "What to set" table, word for word
    run: str  # the second cell of that row, word for word
    sentence: str  # the advice, as a sentence
    algo: str  # what to train next
    params: tuple[str, ...] = ()  # and its -params

    def command(self, env_id: str) -> str:
        return train_command(self.algo, env_id, self.params)


def train_command(algo: str, env_id: str, params: Sequence[str] = ()) -> str:
    """The ``sb3-tedqn train`` command line of ``algo`` on ``env_id`` with ``-params``."""
    extra = f" -params {' '.join(params)}" if params else ""
    return f"sb3-tedqn train --algo {algo} --env {env_id}{extra}"


ADVICE: dict[str, Advice] = {
    advice.verdict: advice
    for advice in (
        Advice(
            "over_bound",
            row="ends **above the bound** on some seeds, and the score collapses with it",
            run="`TEDQN` with its defaults (K = 3, λ = 1, the paper's blend)",
            sentence="Your DQN's values pass what any policy can be worth: run TEDQN with its defaults, which beat "
            "DQN where DQN's values passed the bound and kept them under it.",
            algo="tedqn",
        ),
        Advice(
            "falls_back",
            row="stays below the bound, but with a **short target-update period** the evaluated score falls back "
            "to the floor after it has reached the threshold",
            run="`TEDQN` with LayerNorm (`policy_kwargs=dict(layer_norm=True)`), or with its defaults",
            sentence="Your DQN's values stay under the bound but its score falls back to the floor after it has "
            "reached the threshold: run TEDQN with LayerNorm, which beat DQN there.",
            algo="tedqn",
            params=("layer_norm:True",),
        ),
        Advice(
            "stable",
            row="stays **below the bound**, and the score holds once learned",
            run="keep DQN (or DDQN)",
            sentence="Your DQN looks stable: keep it (TEDQN tied or lost where DQN was stable); LayerNorm cost DQN "
            "nothing on the tasks checked.",
            algo="dqn",
            params=("layer_norm:True",),
        ),
    )
}


def verdict(over: Sequence[bool | None], falls: Sequence[bool | None]) -> str:
    """Over seeds: the values over the bound (or overestimating) on any seed first, then a fall-back on any seed."""
    if any(bool(o) for o in over):
        return "over_bound"
    if any(bool(f) for f in falls):
        return "falls_back"
    return "stable"


# ---- runs of other algorithms -----------------------------------------------------------------------------------
# The rules above were measured on DQN runs, and ADVICE says what to run instead of DQN. A run of another algorithm
# (DQN + LayerNorm, TEDQN, or another class of the family) gets only the advice that fits it.

#: the recommended setting's command, with the -params form that every env takes
RECOMMENDED_PARAMS = ("layer_norm:True", "target_decay:0.2")


@dataclasses.dataclass(frozen=True)
class RunKind:
    """What made a run: ``algo`` (``sb3_dqn``, ``dqn``, ``tedqn``, ``ddqn``, ...), in words, and its switches."""

    algo: str
    description: str
    layer_norm: bool = False
    recommended: bool = False  # TEDQN with the recommended setting's values

    @property
    def is_dqn(self) -> bool:
        """A DQN run without LayerNorm: what the rules and ADVICE were measured on."""
        return self.algo in ("sb3_dqn", "dqn") and not self.layer_norm


def run_kind(model: Any) -> RunKind:
    """What made the run, read from the loaded model: SB3's DQN, or this package's class with its settings."""
    from stable_baselines3 import DQN as SB3DQN

    from sb3_tedqn import TEDQN
    from sb3_tedqn.tedqn import DEFAULT_TARGET_MIX

    if not isinstance(model, TEDQN):
        name = "stable_baselines3.DQN" if type(model) is SB3DQN else type(model).__name__
        return RunKind("sb3_dqn", f"DQN ({name})")
    # which class of the family the arguments make (the file is loaded as TEDQN, whichever class saved it)
    mix = {k: float(v) for k, v in dict(model.target_mix).items() if float(v) > 0}
    k = int(model.n_targets)
    decay = None if callable(model.target_decay) else float(model.target_decay)  # a schedule of λ: no fixed value
    single = next(iter(mix)) if len(mix) == 1 else None
    if k == 1:
        algo = {"dqn": "dqn", "ddqn": "ddqn", "sarsa": "dsn"}.get(single or "", "edqn")
    else:
        algo = "adqn" if single == "dqn" and decay == 1.0 else "tedqn"
    layer_norm = bool(getattr(model.policy, "layer_norm", False))
    ln = " + LayerNorm" if layer_norm else ""
    if algo != "tedqn":
        name = {"dqn": "DQN", "ddqn": "DDQN", "dsn": "DSN", "edqn": "EDQN", "adqn": f"ADQN (K = {k})"}[algo]
        return RunKind(algo, f"{name}{ln}", layer_norm=layer_norm)
    default = dict(DEFAULT_TARGET_MIX)
    same_mix = mix.keys() == default.keys() and all(abs(mix[key] - default[key]) < 1e-9 for key in mix)
    recommended = layer_norm and k == 3 and decay == 0.2 and same_mix
    what = f"TEDQN (K = {k}, λ = {'scheduled' if decay is None else f'{decay:g}'}{', LayerNorm' if layer_norm else ''}"
    what += ": the recommended setting)" if recommended else ")"
    return RunKind("tedqn", what, layer_norm=layer_norm, recommended=recommended)


def advice_for(verdict: str, kind: RunKind, env_id: str) -> tuple[str, str]:
    """(the advice, the command to run next) for a run of ``kind`` whose diagnosis gave ``verdict``."""
    if kind.is_dqn:
        advice = ADVICE[verdict]
        return advice.sentence, advice.command(env_id)
    run = f"This {kind.description} run"
    compare = (f"sb3-tedqn compare --env {env_id} --algos dqn dqn@layer_norm=true "
               "tedqn@layer_norm=true,target_decay=0.2 --seeds 5 --full")  # fmt: skip
    if verdict == "stable":
        sentence = (f"{run} looks stable (its values stayed under the bound and its score held): keep it. The "
                    "guide's advice to keep DQN is about DQN runs; to learn whether DQN (with LayerNorm, which costs "
                    "no ensemble) does as well on this task, diagnose a DQN run of it.")  # fmt: skip
        return sentence, f"sb3-tedqn diagnose --env {env_id} --seeds 3"
    trouble = ("its values pass what any policy can be worth" if verdict == "over_bound"
               else "its score falls back to the floor after it has reached the threshold")  # fmt: skip
    if kind.algo == "dqn":  # DQN + LayerNorm
        if verdict == "over_bound":
            return (f"{run}: {trouble}. Run TEDQN with its defaults, which beat DQN + LayerNorm where DQN's values "
                    "passed the bound.", train_command("tedqn", env_id))  # fmt: skip
        return (f"{run}: {trouble}. Run the recommended setting (TEDQN with LayerNorm, λ = 0.2), which beat DQN + "
                "LayerNorm where DQN's score fell back.", train_command("tedqn", env_id, RECOMMENDED_PARAMS))  # fmt: skip
    if kind.recommended:
        return (f"{run}: {trouble}. The recommended setting was checked on five low-dimensional settings, where it "
                "won or tied against DQN; compare it with DQN and DQN + LayerNorm on this task before you keep it.",
                compare)  # fmt: skip
    return (f"{run}: {trouble}. Run the recommended setting (TEDQN with LayerNorm, λ = 0.2), which did not lose "
            "to DQN on any setting it was checked on and won where DQN was unstable.",
            train_command("tedqn", env_id, RECOMMENDED_PARAMS))  # fmt: skip
