"""TEDQN (Chen et al. 2018): DQN with a temporal ensemble of K target snapshots and a blend of target estimators."""

import math
import warnings
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, RolloutReturn, Schedule, TensorDict, TrainFreq
from stable_baselines3.common.utils import FloatSchedule
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.dqn import policies as sb3_policies
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
from torch import nn
from torch.nn import functional as F

from sb3_tedqn.buffers import (
    DictNextActionReplayBuffer,
    NextActionHerReplayBuffer,
    NextActionReplayBuffer,
    NStepNextActionReplayBuffer,
    _NextActionMixin,
)
from sb3_tedqn.prioritized import (
    PRIORITIZED_BUFFERS,
    PRIORITY_ARGUMENTS,
    PrioritizedDictReplayBuffer,
    PrioritizedNStepReplayBuffer,
    PrioritizedReplayBuffer,
    _PrioritizedMixin,
)
from sb3_tedqn.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, TEDQNPolicy
from sb3_tedqn.targets import ESTIMATORS, NEEDS_NEXT_ACTION, NEEDS_ONLINE_NEXT, blended_target, td_target, temporal_ensemble

SelfTEDQN = TypeVar("SelfTEDQN", bound="TEDQN")

#: The default blend: the paper's three estimators with equal weight.
DEFAULT_TARGET_MIX: dict[str, float] = {"dqn": 1 / 3, "sarsa": 1 / 3, "ddqn": 1 / 3}

# Modules that behave differently in train and eval mode: with one of them in the online network, its pass
# at s' switches to eval mode (see ``TEDQN._online_next_q_values``).
_MODE_DEPENDENT = (
    nn.modules.batchnorm._BatchNorm,
    nn.modules.dropout._DropoutNd,
    nn.modules.instancenorm._InstanceNorm,
    nn.RReLU,
)


#: SB3's replay buffers -> the subclass of each that also records the next actions (for the sarsa estimator)
NEXT_ACTION_BUFFERS: dict[type[ReplayBuffer], type[ReplayBuffer]] = {
    ReplayBuffer: NextActionReplayBuffer,
    DictReplayBuffer: DictNextActionReplayBuffer,
    NStepReplayBuffer: NStepNextActionReplayBuffer,
    HerReplayBuffer: NextActionHerReplayBuffer,
}

#: SB3's DQN policies -> this package's (the same networks plus the target ensemble): models saved by SB3's DQN
#: load into every sb3_tedqn class
SB3_POLICIES: dict[type[BasePolicy], type[TEDQNPolicy]] = {
    sb3_policies.DQNPolicy: MlpPolicy,
    sb3_policies.CnnPolicy: CnnPolicy,
    sb3_policies.MultiInputPolicy: MultiInputPolicy,
}


class NonFiniteError(FloatingPointError):
    """
    Training met a NaN or an infinity (``check_finite=True``, the default): the message says what went
    non-finite first (a reward or observation from the env, the target, the loss, the gradient) and at which
    step. Raised before the optimizer step that would spread it into the parameters, so the model in memory and
    every checkpoint hold finite parameters, and the run can resume from its last checkpoint.
    """


class UnsupportedSpaceError(ValueError, AssertionError):
    """
    A space this algorithm cannot handle. A ``ValueError`` with a message that names the argument, and also an
    ``AssertionError``, the exception SB3 raises there, so that code written for SB3's DQN catches it.
    """


def check_n_targets(n_targets: Any) -> int:
    if isinstance(n_targets, bool) or not isinstance(n_targets, (int, np.integer)) or n_targets < 1:
        raise ValueError(f"`n_targets` must be an int >= 1 (the number K of target snapshots), got {n_targets!r}")
    return int(n_targets)


def check_target_decay(target_decay: Any) -> float | Schedule:
    """λ: a float in (0, 1] or a callable of progress remaining (1 -> 0) returning one."""
    if callable(target_decay):
        for progress in (1.0, 0.5, 0.0):
            check_target_decay(float(target_decay(progress)))
        return target_decay
    if isinstance(target_decay, bool) or not isinstance(target_decay, (int, float, np.floating, np.integer)):
        raise ValueError(f"`target_decay` must be a float in (0, 1] or a schedule, got {target_decay!r}")
    if not 0.0 < float(target_decay) <= 1.0 or math.isnan(target_decay):
        raise ValueError(f"`target_decay` (λ) must lie in (0, 1], got {target_decay!r}")
    return float(target_decay)


def check_compile_train_step(compile_train_step: Any) -> bool | dict[str, Any]:
    """False, True, or a mapping of ``torch.compile`` keyword arguments (e.g. ``{"mode": "max-autotune"}``)."""
    if isinstance(compile_train_step, bool):
        return compile_train_step
    if isinstance(compile_train_step, Mapping) and all(isinstance(key, str) for key in compile_train_step):
        return dict(compile_train_step)
    raise ValueError(f"`compile_train_step` must be a bool or a dict of torch.compile arguments, got {compile_train_step!r}")


def check_target_mix(target_mix: Any) -> dict[str, float]:
    """β: estimator name -> weight >= 0, summing to 1. Returns only the estimators of positive weight."""
    if not isinstance(target_mix, Mapping) or len(target_mix) == 0:
        raise ValueError(f"`target_mix` must be a non-empty mapping from {ESTIMATORS} to weights, got {target_mix!r}")
    mix: dict[str, float] = {}
    for name, weight in target_mix.items():
        if name not in ESTIMATORS:
            raise ValueError(f"`target_mix`: unknown estimator {name!r}; accepted: {', '.join(ESTIMATORS)}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating, np.integer)) or not weight >= 0:
            raise ValueError(f"`target_mix[{name!r}]` must be a number >= 0, got {weight!r}")
        if weight > 0:
            mix[name] = float(weight)
    total = sum(mix.values())
    if not math.isclose(total, 1.0, rel_tol=0.0, abs_tol=1e-6):
        raise ValueError(f"`target_mix` weights must sum to 1, got {total} from {dict(target_mix)}")
    return mix


class TEDQN(SB3DQN):
    """
    Temporal-ensemble DQN (TEDQN, Chen et al. 2018, "Ensemble Network Architecture for Deep Reinforcement Learning").

    Every DQN argument keeps its meaning (see ``stable_baselines3.DQN``). The target network is replaced by the
    K most recent snapshots, pushed at every target update (``target_update_interval``, soft with ``tau`` as in DQN)
    and combined with recency weights w_i ∝ λ^(i-1); the TD target blends several estimators computed on that
    ensemble. With ``n_targets=1, target_mix={"dqn": 1}`` training is bit-identical to ``stable_baselines3.DQN``.

    :param n_targets: K >= 1, the number of target snapshots kept. The ensemble starts with one member
        and grows by one at each target update until it holds K; weights are renormalised over the members held.
    :param target_decay: λ in (0, 1], or a schedule (a callable of progress remaining, 1 -> 0): member i
        (i = 1 the newest) weighs λ^(i-1) / Σ_j λ^(j-1). λ = 1 is the plain average (Averaged-DQN).
    :param target_mix: β, estimator name -> weight (>= 0, summing to 1) over ``dqn``, ``sarsa``, ``ddqn`` and
        ``expected_sarsa`` (ε-greedy on the online network with the current exploration rate). Estimators of
        weight 0 are not computed.
    :param compile_train_step: off by default. ``True`` (or a dict of ``torch.compile`` keyword arguments)
        compiles the gradient step with ``torch.compile``: the targets, loss and backward as one function and
        gradient clipping + the optimizer step as another. The first ``train()`` call pays the compilation (about
        20 s on a 2-core CPU); results equal the eager step within floating-point tolerance, not bit for bit.
    :param check_finite: on by default. A non-finite reward or observation from the env, or a non-finite loss or
        gradient norm in a gradient step, stops training with :class:`NonFiniteError` (what went non-finite
        first, and at which step) before any parameter is changed by it. ``False`` keeps SB3's behaviour
        (training goes on, and NaNs spread into the parameters). The checks read values that the step computes
        anyway (the loss, read for the log, and the norm returned by gradient clipping).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: TEDQNPolicy
    target_decay_schedule: Schedule
    #: Arguments a subclass (a baseline) fixes; a saved model whose values differ does not load into it.
    _fixed_arguments: ClassVar[dict[str, Any]] = {}
    _tb_log_name: ClassVar[str] = "TEDQN"

    def __init__(
        self,
        policy: str | type[TEDQNPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 10000,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10,
        n_targets: int = 3,
        target_decay: float | Schedule = 1.0,
        target_mix: Mapping[str, float] | None = None,
        compile_train_step: bool | Mapping[str, Any] = False,
        check_finite: bool = True,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        self.n_targets = check_n_targets(n_targets)
        self.target_decay = check_target_decay(target_decay)
        self.target_mix = check_target_mix(DEFAULT_TARGET_MIX if target_mix is None else target_mix)
        self.compile_train_step = check_compile_train_step(compile_train_step)
        if not isinstance(check_finite, (bool, np.bool_)):
            raise ValueError(f"`check_finite` must be a bool, got {check_finite!r}")
        self.check_finite = bool(check_finite)
        try:
            super().__init__(
                policy,
                env,
                learning_rate=learning_rate,
                buffer_size=buffer_size,
                learning_starts=learning_starts,
                batch_size=batch_size,
                tau=tau,
                gamma=gamma,
                train_freq=train_freq,
                gradient_steps=gradient_steps,
                replay_buffer_class=replay_buffer_class,
                replay_buffer_kwargs=replay_buffer_kwargs,
                optimize_memory_usage=optimize_memory_usage,
                n_steps=n_steps,
                target_update_interval=target_update_interval,
                exploration_fraction=exploration_fraction,
                exploration_initial_eps=exploration_initial_eps,
                exploration_final_eps=exploration_final_eps,
                max_grad_norm=max_grad_norm,
                stats_window_size=stats_window_size,
                tensorboard_log=tensorboard_log,
                policy_kwargs=policy_kwargs,
                verbose=verbose,
                seed=seed,
                device=device,
                _init_setup_model=False,
            )
        except AssertionError as error:  # SB3 asserts the action space; say which argument and what is accepted
            if "as action spaces" not in str(error):
                raise
            raise UnsupportedSpaceError(
                f"`env`: {type(self).__name__} needs a Discrete action space (one Q-value per action); {error}"
            ) from error
        if _init_setup_model:
            self._setup_model()

    @property
    def needs_next_actions(self) -> bool:
        """Whether an estimator of the mix needs a_{t+1} from the replay buffer."""
        return any(name in NEEDS_NEXT_ACTION for name in self.target_mix)

    def _check_fixed_arguments(self) -> None:
        for name, value in self._fixed_arguments.items():
            if getattr(self, name) != value:
                raise ValueError(
                    f"{type(self).__name__} fixes {name}={value!r}, but this model has {name}={getattr(self, name)!r}: "
                    "it was saved by another sb3_tedqn class; load it with that class (or with TEDQN)."
                )

    def _choose_replay_buffer(self) -> bool:
        """
        With sarsa in the mix, the buffer that records next actions: SB3's choice (plain, Dict, n-step, or the
        user's SB3 buffer class, HER included) replaced by its next-action subclass. Returns whether n-step
        returns were set up here (SB3 would otherwise warn that a custom buffer class ignores ``n_steps``).
        """
        if isinstance(self.replay_buffer_class, type) and issubclass(self.replay_buffer_class, PRIORITIZED_BUFFERS):
            return self._choose_prioritized_buffer()
        if isinstance(self.replay_buffer_class, type) and issubclass(self.replay_buffer_class, HerReplayBuffer):
            asked = sorted(PRIORITY_ARGUMENTS.intersection(self.replay_buffer_kwargs or {}))
            if asked:
                raise ValueError(
                    f"`replay_buffer_kwargs` has {', '.join(asked)}, arguments of PrioritizedReplayBuffer, but "
                    "HerReplayBuffer cannot be prioritized: HER relabels goals at sampling time, so a stored "
                    "transition has no fixed TD error. Use one or the other."
                )
        if not self.needs_next_actions:
            return False
        chosen, n_step_setup = self.replay_buffer_class, False
        if chosen is None:
            if isinstance(self.observation_space, spaces.Dict):
                if self.n_steps > 1:
                    raise UnsupportedSpaceError("N-step returns are not supported for Dict observation spaces yet.")
                chosen = DictReplayBuffer
            elif self.n_steps > 1:
                chosen, n_step_setup = NStepReplayBuffer, True
                self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "n_steps": self.n_steps, "gamma": self.gamma}
            else:
                chosen = ReplayBuffer
        if chosen in NEXT_ACTION_BUFFERS:
            chosen = NEXT_ACTION_BUFFERS[chosen]
        elif not issubclass(chosen, _NextActionMixin):
            raise ValueError(
                f"`target_mix` uses sarsa, which needs the next action of each transition, but "
                f"`replay_buffer_class={chosen.__name__}` cannot give it. Use one of SB3's ReplayBuffer, "
                "DictReplayBuffer, NStepReplayBuffer, HerReplayBuffer (replaced by their sb3_tedqn.buffers "
                "counterparts), leave it None, or use a target_mix without sarsa."
            )
        self.replay_buffer_class = chosen
        # (a model loaded from a file: its n-step buffer was set up here when it was created)
        return n_step_setup or (issubclass(chosen, NStepNextActionReplayBuffer) and "n_steps" in self.replay_buffer_kwargs)

    def _choose_prioritized_buffer(self) -> bool:
        """``PrioritizedReplayBuffer``: its variant for Dict observations or n-step returns (see ``_choose_replay_buffer``)."""
        dict_obs = isinstance(self.observation_space, spaces.Dict)
        if dict_obs and self.n_steps > 1:
            raise UnsupportedSpaceError("N-step returns are not supported for Dict observation spaces yet.")
        if self.n_steps > 1:
            self.replay_buffer_class = PrioritizedNStepReplayBuffer
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "n_steps": self.n_steps, "gamma": self.gamma}
            return True
        if self.replay_buffer_class is PrioritizedNStepReplayBuffer:  # a model loaded from a file: set up already
            return "n_steps" in self.replay_buffer_kwargs
        self.replay_buffer_class = PrioritizedDictReplayBuffer if dict_obs else PrioritizedReplayBuffer
        return False

    def _setup_model(self) -> None:
        self._check_fixed_arguments()
        # SB3's own DQN policies (given by name of class, or found in a file saved by stable_baselines3.DQN)
        self.policy_class = SB3_POLICIES.get(self.policy_class, self.policy_class)  # type: ignore[arg-type]
        if isinstance(self.policy_class, type) and not issubclass(self.policy_class, TEDQNPolicy):
            raise ValueError(
                f"{type(self).__name__} needs a TEDQNPolicy (MlpPolicy, CnnPolicy, MultiInputPolicy of sb3_tedqn, "
                f"or SB3's DQN policies, which are mapped to them), got {self.policy_class.__name__}."
            )
        n_step_setup = self._choose_replay_buffer()
        user_policy_kwargs = self.policy_kwargs
        # n_targets reaches the policy without being saved in policy_kwargs: so that a TEDQN file loaded into
        # stable_baselines3.DQN fails with TEDQNPolicy's clear message instead of training a plain DQN
        self.policy_kwargs = {**user_policy_kwargs, "n_targets": self.n_targets}
        try:
            with warnings.catch_warnings():
                if n_step_setup:  # n-step returns were set up here, in the next-action buffer
                    warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
                super()._setup_model()
        finally:
            self.policy_kwargs = user_policy_kwargs
        self.target_decay_schedule = FloatSchedule(self.target_decay)
        self._mode_dependent = any(isinstance(module, _MODE_DEPENDENT) for module in self.q_net.modules())
        self._last_step: tuple[Any, ...] | None = None
        self._one = th.ones(1, device=self.device)
        self._compiled_step: tuple[Any, Any] | None = None
        # what the mix needs, decided once (read at every gradient step)
        self._need_online_next = not NEEDS_ONLINE_NEXT.isdisjoint(self.target_mix)
        self._need_next_actions = self.needs_next_actions
        self._prioritized = isinstance(self.replay_buffer, _PrioritizedMixin)

    def _on_step(self) -> None:
        super()._on_step()
        # The same condition as DQN's target update, which has just run
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            self.policy.target_ensemble.push(self.q_net_target)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: Any = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        rollout = super().collect_rollouts(
            env, callback, train_freq, replay_buffer, action_noise, learning_starts, log_interval
        )
        if not rollout.continue_training and isinstance(replay_buffer, _NextActionMixin):
            # A callback stopped training after env.step() and before the step was stored (SB3 #2056)
            replay_buffer.break_chain()
        return rollout

    def _online_next_q_values(self, next_observations: Any) -> th.Tensor:
        """
        The online network at s', without gradient. It stands for the behaviour policy, which SB3 runs in eval mode:
        where the network has a mode-dependent module (BatchNorm, dropout, ...) this pass runs in eval mode, so it
        updates no BatchNorm statistic and draws no dropout mask. (A pass fused with the one at s was measured
        slower on CPU: its backward runs over both halves; see docs/performance.md.)
        """
        if self._mode_dependent:
            self.q_net.set_training_mode(False)
        with th.no_grad():
            online_next = self.q_net(next_observations)
        if self._mode_dependent:
            self.q_net.set_training_mode(True)
        return online_next

    def _step_loss(
        self, replay_data: Any, discounts: th.Tensor | float, weights: th.Tensor, exploration_rate: th.Tensor | float
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, dict[str, th.Tensor], th.Tensor]:
        """The blended target and DQN's Huber loss of one batch (compiled as one function with compile_train_step)."""
        need_next_actions = self._need_next_actions
        with th.no_grad():
            # every snapshot at s' (with K = 1, the target network itself, as in DQN)
            member_q = self.policy.target_ensemble(replay_data.next_observations)  # [K, batch, n_actions]
            online_next_q = self._online_next_q_values(replay_data.next_observations) if self._need_online_next else None
            target_q, values = blended_target(
                replay_data.rewards,
                replay_data.dones,
                discounts,
                member_q,
                weights,
                self.target_mix,
                online_next_q=online_next_q,
                next_actions=replay_data.next_actions if need_next_actions else None,
                next_action_valid=replay_data.next_action_valid if need_next_actions else None,
                exploration_rate=exploration_rate,
            )

        # Q-values of the actions taken, and the Huber loss as in DQN
        current_q = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
        if self._prioritized:  # each sample's loss weighted by its importance-sampling weight
            loss = (replay_data.weights * F.smooth_l1_loss(current_q, target_q, reduction="none")).mean()
        else:
            loss = F.smooth_l1_loss(current_q, target_q)
        return loss, current_q, target_q, values, member_q

    def _optimizer_step(self) -> None:
        """Gradient clipping and the optimizer step, as in DQN."""
        th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()

    def _checked_optimizer_step(self) -> None:
        """Gradient clipping and the optimizer step, as in DQN, with no step taken on a non-finite gradient."""
        norm = th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        if not math.isfinite(norm.item()):
            raise NonFiniteError(self._where(f"the gradient norm is {norm.item()} (the loss was finite)"))
        self.policy.optimizer.step()

    def _where(self, what: str) -> str:
        return (
            f"{type(self).__name__}: {what}, at gradient step {self._gradient_step} (env step {self.num_timesteps}); "
            "no parameter was updated with it. Resume from the last checkpoint after fixing the cause, or pass "
            "check_finite=False for SB3's behaviour."
        )

    def _diagnose_loss(self, loss: float, replay_data: Any, member_q: th.Tensor, target_q: th.Tensor) -> str:
        """What in the batch made the loss non-finite: the first non-finite input, in the order of the step."""

        def finite(tensor: Any) -> bool:
            if isinstance(tensor, dict):
                return all(finite(t) for t in tensor.values())
            return not th.is_floating_point(tensor) or bool(th.isfinite(tensor).all())

        for name, tensor in [
            ("an observation in the sampled batch", replay_data.observations),
            ("a next observation in the sampled batch", replay_data.next_observations),
            ("a reward in the sampled batch", replay_data.rewards),
            ("a target snapshot's Q-value at s'", member_q),
            ("the target", target_q),
        ]:
            if not finite(tensor):
                return f"the loss is {loss}: first non-finite: {name}"
        from sb3_tedqn.checkpoint import non_finite_parameters

        bad = non_finite_parameters(self)
        if bad:
            return f"the loss is {loss}: first non-finite: the parameters ({', '.join(bad[:3])})"
        return f"the loss is {loss}: first non-finite: the online Q-values (overflow)"

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self.check_finite:
            self._check_env_output(new_obs, reward)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _check_env_output(self, new_obs: np.ndarray | dict[str, np.ndarray], reward: np.ndarray) -> None:
        # One float64 sum per array (a NaN or an infinity anywhere makes it non-finite; float32 values cannot
        # overflow it), the element-wise search only once something is found
        if not math.isfinite(reward.sum(dtype=np.float64)):
            env = int(np.flatnonzero(~np.isfinite(reward))[0])
            raise NonFiniteError(
                f"{type(self).__name__}: the env returned a non-finite reward ({reward[env]}) from env {env}, at env "
                f"step {self.num_timesteps}; it was not stored. Pass check_finite=False for SB3's behaviour."
            )
        for key, obs in new_obs.items() if isinstance(new_obs, dict) else [(None, new_obs)]:
            if obs.dtype.kind == "f" and not math.isfinite(obs.sum(dtype=np.float64)):
                name = "an observation" if key is None else f"observation {key!r}"
                raise NonFiniteError(
                    f"{type(self).__name__}: the env returned {name} holding a NaN or infinity, at env step "
                    f"{self.num_timesteps}; it was not stored. Pass check_finite=False for SB3's behaviour."
                )

    def _train_step_functions(self) -> tuple[Any, Any]:
        """(step_loss, optimizer_step): the methods themselves, or their torch.compile'd versions (built once)."""
        if not self.compile_train_step:
            return self._step_loss, self._checked_optimizer_step if self.check_finite else self._optimizer_step
        if self._compiled_step is None:
            options = {} if self.compile_train_step is True else dict(self.compile_train_step)
            self._compiled_step = (th.compile(self._step_loss, **options), th.compile(self._optimizer_step, **options))
        return self._compiled_step

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        # K = 1 evaluates the target network itself and needs no weights
        weights = (
            self.policy.target_ensemble.weights(self.target_decay_schedule(self._current_progress_remaining))
            if self.n_targets > 1
            else self._one
        )
        step_loss, optimizer_step = self._train_step_functions()
        if self._prioritized:
            self.replay_buffer.anneal(self._current_progress_remaining)  # type: ignore[union-attr]
        # compiled: ε as a tensor, so that its changes do not recompile
        exploration_rate = (
            th.tensor(self.exploration_rate, device=self.device) if self.compile_train_step else self.exploration_rate
        )

        losses = []
        for step in range(gradient_steps):
            self._gradient_step = self._n_updates + step + 1  # named by a NonFiniteError
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            # For n-step replay, the discount factor is gamma**n_steps (when no early termination)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            loss, current_q, target_q, values, member_q = step_loss(replay_data, discounts, weights, exploration_rate)
            losses.append(loss.item())
            if self.check_finite and not math.isfinite(losses[-1]):
                raise NonFiniteError(self._where(self._diagnose_loss(losses[-1], replay_data, member_q, target_q)))

            self.policy.optimizer.zero_grad()
            loss.backward()
            optimizer_step()
            if self._prioritized:  # |y - Q(s, a)| of the target trained on, before this step
                self.replay_buffer.update_priorities(replay_data.leaves, target_q - current_q.detach())  # type: ignore[union-attr]

        if gradient_steps > 0:  # the diagnostics of the last gradient step, computed when the logs are written
            self._last_step = (replay_data, discounts, current_q.detach(), target_q, values, member_q, weights)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))

    def dump_logs(self) -> None:
        self._record_diagnostics()
        super().dump_logs()

    @th.no_grad()
    def _record_diagnostics(self) -> None:
        """Metrics of the last gradient step before the logs are written (README, "Logged metrics")."""
        if self._last_step is None:
            return
        replay_data, discounts, current_q, target_q, values, member_q, weights = self._last_step
        self._last_step = None
        present = self.policy.target_ensemble.ages() if self.n_targets > 1 else [0]
        members = member_q[present]  # [n_present, batch, n_actions], newest first
        bootstrap_action = temporal_ensemble(members, weights[present]).argmax(dim=1)  # the greedy action of Q_T at s'
        at_action = members[:, th.arange(members.shape[1]), bootstrap_action]  # [n_present, batch]
        names = list(values)
        estimator_targets = [td_target(replay_data.rewards, replay_data.dones, discounts, values[n]).mean() for n in names]
        spread = at_action.std(dim=0, unbiased=False).mean()
        means = th.stack([current_q.mean(), target_q.mean(), spread, *estimator_targets]).tolist()
        self.logger.record("train/q_online", means[0])
        self.logger.record("train/target", means[1])
        self.logger.record("train/member_spread", means[2])
        for name, value in zip(names, means[3:], strict=True):
            self.logger.record(f"train/target_{name}", value)
        self.logger.record("train/n_targets_held", len(present))

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        DQN's ``predict``, with the same random draws (one ``np.random.rand()`` per call unless deterministic,
        then the action space's samples) and the same greedy actions. A batch of Box or Discrete observations
        (what the rollout passes, one per env) goes straight to the Q-network: SB3's generic ``policy.predict``
        spends about half of the time of a rollout step on checks and conversions that such a batch does not need.
        """
        space = self.observation_space
        if (
            state is not None
            or not isinstance(observation, np.ndarray)
            or not isinstance(space, (spaces.Box, spaces.Discrete))
            or observation.shape == space.shape
            or observation.shape[1:] != space.shape
        ):
            return super().predict(observation, state, episode_start, deterministic)
        if not deterministic and np.random.rand() < self.exploration_rate:
            return np.array([self.action_space.sample() for _ in range(observation.shape[0])]), None
        if self.policy.training:
            self.policy.set_training_mode(False)
        with th.no_grad():
            actions = self.policy._predict(th.as_tensor(observation, device=self.device), deterministic=deterministic)
        return actions.cpu().numpy().reshape(-1), None

    def learn(
        self: SelfTEDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTEDQN:
        if total_timesteps <= 0:
            raise ValueError(f"`total_timesteps` must be a positive number of env steps, got {total_timesteps}")
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=self._tb_log_name if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def set_parameters(
        self,
        load_path_or_dict: str | TensorDict,
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """
        SB3's ``set_parameters``. Parameters saved by ``stable_baselines3.DQN`` (no target ensemble in the policy)
        load too: with K > 1 the ensemble starts from their target network, as a new model's starts from its own.
        """
        if isinstance(load_path_or_dict, dict):
            params: dict[str, Any] = dict(load_path_or_dict)
        else:
            _, params, _ = load_from_zip_file(load_path_or_dict, device=device, load_data=False)
        if "policy" in params:
            params["policy"] = self.policy.target_ensemble.state_from_target(params["policy"], prefix="target_ensemble.")
        super().set_parameters(params, exact_match=exact_match, device=device)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "target_decay_schedule",
            "_mode_dependent",
            "_last_step",
            "_one",
            "_compiled_step",
            "_need_online_next",
            "_need_next_actions",
            "_prioritized",
            "_gradient_step",
        ]

    # Checkpoints that resume exactly (see sb3_tedqn.checkpoint)
    def save_checkpoint(self, path: str, callback: BaseCallback | None = None) -> None:
        """Save the model, its replay buffer, every RNG state, the env's state and ``callback``'s, to resume exactly."""
        from sb3_tedqn.checkpoint import save_checkpoint

        save_checkpoint(self, path, callback=callback)

    @classmethod
    def load_checkpoint(
        cls: type[SelfTEDQN], path: str, env: GymEnv | None = None, device: th.device | str = "auto"
    ) -> SelfTEDQN:
        """Load a checkpoint (a checkpoint folder, or a folder of them: the newest); with ``env=None`` the saved
        env is rebuilt, else ``env`` (a fresh one of the same make) is put back into the saved state."""
        from sb3_tedqn.checkpoint import load_checkpoint

        return load_checkpoint(cls, path, env=env, device=device)

    def resume(
        self: SelfTEDQN, callback: MaybeCallback = None, log_interval: int = 4, progress_bar: bool = False
    ) -> SelfTEDQN:
        """Continue a run loaded by ``load_checkpoint`` to its original budget, with the same callbacks as it had."""
        from sb3_tedqn.checkpoint import resume_learning

        return resume_learning(self, callback=callback, log_interval=log_interval, progress_bar=progress_bar)
