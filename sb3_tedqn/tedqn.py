"""TEDQN (Chen et al. 2018): DQN with a temporal ensemble of K target snapshots and a blend of target estimators."""

import math
import warnings
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule
from torch.nn import functional as F

from sb3_tedqn import engage as engage_rule
from sb3_tedqn import finite, lean
from sb3_tedqn.arguments import (
    DEFAULT_TARGET_MIX,
    UnsupportedSpaceError,
    check_bool,
    check_compile_train_step,
    check_fixed_arguments,
    check_n_targets,
    check_target_decay,
    check_target_mix,
)
from sb3_tedqn.buffer_choice import choose_replay_buffer
from sb3_tedqn.checkpoint.methods import ResumableMixin
from sb3_tedqn.sb3_files import SB3FilesMixin
from sb3_tedqn.step_functions import StepFunctionsMixin
from sb3_tedqn.train_metrics import DiagnosticsMixin
from sb3_tedqn.finite import NonFiniteError
from sb3_tedqn.member_copies import warn_if_members_are_copies
from sb3_tedqn.policies import SB3_POLICIES, CnnPolicy, MlpPolicy, MultiInputPolicy, TEDQNPolicy, has_mode_dependent_module
from sb3_tedqn.prioritized import _PrioritizedMixin
from sb3_tedqn.rollout import RolloutMixin
from sb3_tedqn.targets import NEEDS_NEXT_ACTION, NEEDS_ONLINE_NEXT, blended_target

#: the target of DQN, which a TEDQN with ``engage`` trains on until it engages
_DQN_MIX = {"dqn": 1.0}
#: attributes rebuilt by ``_setup_model`` (or by each step), not saved
_NOT_SAVED = ("target_decay_schedule", "_mode_dependent", "_last_step", "_one", "_compiled_step", "_need_online_next",
              "_need_next_actions", "_prioritized", "_gradient_step", "_clip_policy", "_clip_parameters", "_ensemble_on",
              "_mix")  # fmt: skip


SelfTEDQN = TypeVar("SelfTEDQN", bound="TEDQN")


class TEDQN(ResumableMixin, DiagnosticsMixin, SB3FilesMixin, StepFunctionsMixin, RolloutMixin):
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
    :param engage: off by default (``None``: the ensemble and the blend from the first step). ``"q_bound"``,
        ``"score_drop"``, ``"either"`` or ``"q_near_bound"`` train as DQN (the target network and the max
        estimator, bit for bit ``stable_baselines3.DQN``) until the run itself shows the need, then switch on the
        ensemble and the blend set by the other arguments for the rest of the run: when the values pass (or near)
        what the rewards allow, or when the training score falls back after it was learned (see
        :mod:`sb3_tedqn.engage`).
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
        engage: str | None = None,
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
        self.check_finite = check_bool("check_finite", check_finite)
        self.engage = engage_rule.check_engage(engage)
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

    def _setup_model(self) -> None:
        check_fixed_arguments(self)
        # SB3's own DQN policies (given by name of class, or found in a file saved by stable_baselines3.DQN)
        self.policy_class = SB3_POLICIES.get(self.policy_class, self.policy_class)  # type: ignore[arg-type]
        if isinstance(self.policy_class, type) and not issubclass(self.policy_class, TEDQNPolicy):
            raise ValueError(
                f"{type(self).__name__} needs a TEDQNPolicy (MlpPolicy, CnnPolicy, MultiInputPolicy of sb3_tedqn, "
                f"or SB3's DQN policies, which are mapped to them), got {self.policy_class.__name__}."
            )
        n_step_setup = choose_replay_buffer(self)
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
        warn_if_members_are_copies(self)
        self.target_decay_schedule = FloatSchedule(self.target_decay)
        self._mode_dependent = has_mode_dependent_module(self.q_net)
        self._last_step: tuple[Any, ...] | None = None
        self._one = th.ones(1, device=self.device)
        self._compiled_step: tuple[Any, Any] | None = None
        if self.engage is not None and getattr(self, "engage_state", None) is None:  # a loaded model keeps its own
            self.engage_state = engage_rule.new_state()
        self._engage_batch: th.Tensor | None = getattr(self, "_engage_batch", None)  # the batch a check reads next
        self._set_target()  # what the step computes, decided once (read at every gradient step)
        self._prioritized = isinstance(self.replay_buffer, _PrioritizedMixin)
        # the parameters that gradient clipping reads, listed once where the lean clipping applies
        parameters = list(self.policy.parameters())
        self._clip_policy = self.policy
        self._clip_parameters = parameters if lean.one_device_and_dtype(parameters) else None

    def _set_target(self) -> None:
        """What the train step computes: the ensemble and the blend, or DQN's target until ``engage`` engages."""
        self._ensemble_on = self.engage is None or self.engage_state["engaged"]
        self._mix = self.target_mix if self._ensemble_on else _DQN_MIX
        self._need_online_next = not NEEDS_ONLINE_NEXT.isdisjoint(self._mix)
        self._need_next_actions = any(name in NEEDS_NEXT_ACTION for name in self._mix)

    def _on_step(self) -> None:
        super()._on_step()
        # The same condition as DQN's target update, which has just run
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            self.policy.target_ensemble.push(self.q_net_target)
            if not self._ensemble_on and self.num_timesteps > self.learning_starts and engage_rule.check(self):
                self._set_target()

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
            online_next = lean.forward(self.q_net, next_observations)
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
            if self._ensemble_on:
                member_q = self.policy.target_ensemble(replay_data.next_observations)  # [K, batch, n_actions]
            else:  # DQN's target network, until engage engages
                member_q = lean.forward(self.q_net_target, replay_data.next_observations).unsqueeze(0)
            online_next_q = self._online_next_q_values(replay_data.next_observations) if self._need_online_next else None
            target_q, values = blended_target(
                replay_data.rewards,
                replay_data.dones,
                discounts,
                member_q,
                weights,
                self._mix,
                online_next_q=online_next_q,
                next_actions=replay_data.next_actions if need_next_actions else None,
                next_action_valid=replay_data.next_action_valid if need_next_actions else None,
                exploration_rate=exploration_rate,
            )

        # Q-values of the actions taken, and the Huber loss as in DQN
        current_q = th.gather(lean.forward(self.q_net, replay_data.observations), dim=1, index=replay_data.actions.long())
        if self._prioritized:  # each sample's loss weighted by its importance-sampling weight
            loss = (replay_data.weights * F.smooth_l1_loss(current_q, target_q, reduction="none")).mean()
        else:
            loss = F.smooth_l1_loss(current_q, target_q)
        return loss, current_q, target_q, values, member_q

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        # K = 1 evaluates the target network itself and needs no weights
        weights = (
            self.policy.target_ensemble.weights(self.target_decay_schedule(self._current_progress_remaining))
            if self.n_targets > 1 and self._ensemble_on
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
                what = finite.diagnose_loss(self, losses[-1], replay_data, member_q, target_q)
                raise NonFiniteError(finite.where(self, self._gradient_step, what))

            lean.zero_grad(self.policy.optimizer)
            loss.backward()
            optimizer_step()
            if self._prioritized:  # |y - Q(s, a)| of the target trained on, before this step
                self.replay_buffer.update_priorities(replay_data.leaves, target_q - current_q.detach())  # type: ignore[union-attr]

        if gradient_steps > 0:  # the diagnostics of the last gradient step, computed when the logs are written
            self._last_step = (replay_data, discounts, current_q.detach(), target_q, values, member_q, weights)
            self._engage_batch = member_q  # what the next engage check reads (saved: a resumed run checks the same)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", lean.mean(losses))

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

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *_NOT_SAVED]
