"""The training diagnostics logged with each log dump (``train/q_online``, ``train/member_spread``, ...)."""

from typing import Any

import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.logger import Logger

from sb3_tedqn.ensemble import TargetEnsemble
from sb3_tedqn.policies import TEDQNPolicy
from sb3_tedqn.targets import td_target, temporal_ensemble


@th.no_grad()
def record_train_diagnostics(logger: Logger, last_step: tuple[Any, ...], ensemble: TargetEnsemble, n_targets: int) -> None:
    """
    Metrics of the last gradient step (``last_step``: its batch, discounts, Q(s, a), blended target, the estimators'
    values, every member's Q at s' and the recency weights), computed only when the logs are written.
    """
    replay_data, discounts, current_q, target_q, values, member_q, weights = last_step
    present = ensemble.ages() if n_targets > 1 else [0]
    members = member_q[present]  # [n_present, batch, n_actions], newest first
    bootstrap_action = temporal_ensemble(members, weights[present]).argmax(dim=1)  # the greedy action of Q_T at s'
    at_action = members[:, th.arange(members.shape[1]), bootstrap_action]  # [n_present, batch]
    names = list(values)
    estimator_targets = [td_target(replay_data.rewards, replay_data.dones, discounts, values[n]).mean() for n in names]
    spread = at_action.std(dim=0, unbiased=False).mean()
    means = th.stack([current_q.mean(), target_q.mean(), spread, *estimator_targets]).tolist()
    logger.record("train/q_online", means[0])
    logger.record("train/target", means[1])
    logger.record("train/member_spread", means[2])
    for name, value in zip(names, means[3:], strict=True):
        logger.record(f"train/target_{name}", value)
    logger.record("train/n_targets_held", len(present))


class DiagnosticsMixin(SB3DQN):
    """Writes the last gradient step's metrics (and whether ``engage`` engaged) with each log dump."""

    _last_step: tuple[Any, ...] | None
    policy: TEDQNPolicy
    engage: Any
    engage_state: dict[str, Any]

    def dump_logs(self) -> None:
        self._record_diagnostics()
        super().dump_logs()

    def _record_diagnostics(self) -> None:
        """Metrics of the last gradient step, before the logs are written (see "Logged metrics")."""
        if self._last_step is not None:
            n_targets = len(self._last_step[5])  # 1 where the step was DQN's (engage not engaged yet)
            record_train_diagnostics(self.logger, self._last_step, self.policy.target_ensemble, n_targets)
            self._last_step = None
        if self.engage is not None:
            self.logger.record("train/engaged", int(self.engage_state["engaged"]))
