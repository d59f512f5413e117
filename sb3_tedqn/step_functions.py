"""
The functions one gradient step runs after its loss: gradient clipping and the optimizer step, on the lean path
where it applies (:mod:`sb3_tedqn.lean`), with no step on a non-finite gradient; or both functions compiled
(``compile_train_step``).
"""

from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3 import DQN as SB3DQN

from sb3_tedqn import finite, lean


class StepFunctionsMixin(SB3DQN):
    """The optimizer side of TEDQN's train step (the loss is the algorithm's own ``_step_loss``)."""

    compile_train_step: Any
    check_finite: bool
    _compiled_step: tuple[Any, Any] | None
    _clip_policy: Any
    _clip_parameters: list[th.nn.Parameter] | None
    _gradient_step: int
    _step_loss: Callable[..., Any]

    def _optimizer_step(self) -> None:
        """Gradient clipping and the optimizer step, as in DQN (the function compiled with compile_train_step)."""
        th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()

    def _eager_optimizer_step(self) -> None:
        """DQN's gradient clipping and optimizer step, on the lean path where it applies (:mod:`sb3_tedqn.lean`), with
        no step taken on a non-finite gradient (``check_finite``)."""
        if self._clip_parameters is not None and self._clip_policy is self.policy:
            norm = lean.clip_grad_norm(self._clip_parameters, self.max_grad_norm)
        else:
            norm = th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        if self.check_finite:
            finite.check_gradient_norm(norm, self, self._gradient_step)
        if lean.lean_optimizer(self.policy.optimizer):
            lean.foreach_step(self.policy.optimizer)
        else:
            self.policy.optimizer.step()

    def _train_step_functions(self) -> tuple[Any, Any]:
        """(step_loss, optimizer_step): the methods themselves, or their torch.compile'd versions (built once)."""
        if not self.compile_train_step:
            return self._step_loss, self._eager_optimizer_step
        if self._compiled_step is None:
            options = {} if self.compile_train_step is True else dict(self.compile_train_step)
            self._compiled_step = (th.compile(self._step_loss, **options), th.compile(self._optimizer_step, **options))
        return self._compiled_step
