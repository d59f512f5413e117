"""
The non-finite guard (``check_finite=True``): a NaN or an infinity from the env, in the loss or in the gradient
stops training with :class:`NonFiniteError`, saying what and when, before it reaches the parameters.
"""

import math
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm


class NonFiniteError(FloatingPointError):
    """
    Training met a NaN or an infinity (``check_finite=True``, the default): the message says what went
    non-finite first (a reward or observation from the env, the target, the loss, the gradient) and at which
    step. Raised before the optimizer step that would spread it into the parameters, so the model in memory and
    every checkpoint hold finite parameters, and the run can resume from its last checkpoint.
    """


def where(model: BaseAlgorithm, gradient_step: int, what: str) -> str:
    """The message of a non-finite loss or gradient: what, at which gradient and env step, and what to do."""
    return (
        f"{type(model).__name__}: {what}, at gradient step {gradient_step} (env step {model.num_timesteps}); "
        "no parameter was updated with it. Resume from the last checkpoint after fixing the cause, or pass "
        "check_finite=False for SB3's behaviour."
    )


def check_gradient_norm(norm: th.Tensor, model: BaseAlgorithm, gradient_step: int) -> None:
    """Raise before the optimizer step where the gradient norm that clipping returned is not finite."""
    if not math.isfinite(norm.item()):
        raise NonFiniteError(where(model, gradient_step, f"the gradient norm is {norm.item()} (the loss was finite)"))


def _finite(tensor: Any) -> bool:
    if isinstance(tensor, dict):
        return all(_finite(t) for t in tensor.values())
    return not th.is_floating_point(tensor) or bool(th.isfinite(tensor).all())


def diagnose_loss(model: BaseAlgorithm, loss: float, replay_data: Any, member_q: th.Tensor, target_q: th.Tensor) -> str:
    """What in the batch made the loss non-finite: the first non-finite input, in the order of the step."""
    for name, tensor in [
        ("an observation in the sampled batch", replay_data.observations),
        ("a next observation in the sampled batch", replay_data.next_observations),
        ("a reward in the sampled batch", replay_data.rewards),
        ("a target snapshot's Q-value at s'", member_q),
        ("the target", target_q),
    ]:
        if not _finite(tensor):
            return f"the loss is {loss}: first non-finite: {name}"
    from sb3_tedqn.checkpoint import non_finite_parameters

    bad = non_finite_parameters(model)
    if bad:
        return f"the loss is {loss}: first non-finite: the parameters ({', '.join(bad[:3])})"
    return f"the loss is {loss}: first non-finite: the online Q-values (overflow)"


def check_env_output(model: BaseAlgorithm, new_obs: np.ndarray | dict[str, np.ndarray], reward: np.ndarray) -> None:
    """Raise where the env returned a non-finite reward or a float observation holding a NaN or an infinity."""
    # One float64 sum per array (a NaN or an infinity anywhere makes it non-finite; float32 values cannot
    # overflow it), the element-wise search only once something is found
    if not math.isfinite(reward.sum(dtype=np.float64)):
        env = int(np.flatnonzero(~np.isfinite(reward))[0])
        raise NonFiniteError(
            f"{type(model).__name__}: the env returned a non-finite reward ({reward[env]}) from env {env}, at env "
            f"step {model.num_timesteps}; it was not stored. Pass check_finite=False for SB3's behaviour."
        )
    for key, obs in new_obs.items() if isinstance(new_obs, dict) else [(None, new_obs)]:
        if obs.dtype.kind == "f" and not math.isfinite(obs.sum(dtype=np.float64)):
            name = "an observation" if key is None else f"observation {key!r}"
            raise NonFiniteError(
                f"{type(model).__name__}: the env returned {name} holding a NaN or infinity, at env step "
                f"{model.num_timesteps}; it was not stored. Pass check_finite=False for SB3's behaviour."
            )
