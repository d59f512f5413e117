"""
The lean path: SB3's DQN computation, in the same order and with the same numbers, without the bookkeeping whose
result is not used. Each piece below does what SB3 (or torch, called the way SB3 calls it) does, bit for bit, and
falls back to SB3's own call wherever the shortcut's precondition does not hold:

- **mode switches** (``policy.set_training_mode``, twice per rollout and once per ``train()``): SB3's walk of
  the online network's module tree sets each module's ``training`` flag; where no module overrides ``train()``
  the same flags are set from a list made once;
- **gradient clipping** (``clip_grad_norm_``): torch's foreach computation for one device and dtype, without
  regrouping the gradients at each step;
- **zeroing the gradients** and **the loss's mean for the log** (one value, one gradient step per call);
- **Adam's step**: torch's multi-tensor (foreach) Adam, which on CPU gives the same numbers as the per-parameter
  loop that torch picks there by default, in a few calls instead of a Python loop over the parameters. Only for
  ``torch.optim.Adam`` with its default options on CPU tensors; the optimizer's saved state is unchanged.

:func:`lean_paths` says which of these a model takes.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn

#: the options of ``torch.optim.Adam`` under which its foreach step equals its default CPU step
_ADAM_DEFAULTS = {"foreach": None, "fused": None, "capturable": False, "differentiable": False}


def flat_training_modules(network: nn.Module) -> list[nn.Module] | None:
    """Every module of ``network``, where none overrides ``nn.Module.train`` (so ``network.train(mode)`` only sets
    each one's ``training`` flag); None otherwise."""
    modules = list(network.modules())
    if any(type(module).train is not nn.Module.train for module in modules):
        return None
    return modules


def set_flags(modules: list[nn.Module], mode: bool) -> None:
    """What ``nn.Module.train(mode)`` does on each module of a tree without an overridden ``train``."""
    if not isinstance(mode, bool):
        raise ValueError("training mode is expected to be boolean")
    for module in modules:  # Module.__setattr__ ends in this write for a name that is no parameter, buffer or module
        module.__dict__["training"] = mode


def lean_optimizer(optimizer: th.optim.Optimizer) -> bool:
    """Whether the optimizer's step can take torch's foreach Adam: ``torch.optim.Adam`` itself, default options,
    every parameter a dense floating-point CPU tensor."""
    if type(optimizer) is not th.optim.Adam:
        return False
    for group in optimizer.param_groups:
        if any(group.get(key, default) != default for key, default in _ADAM_DEFAULTS.items()):
            return False
        if any(p.device.type != "cpu" or p.is_sparse or not p.is_floating_point() for p in group["params"]):
            return False
    return True


def adam_step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()`` through torch's foreach Adam (see :func:`lean_optimizer`); ``foreach`` is put back to
    None after the step, so the optimizer's state and saved state are what SB3's step leaves."""
    groups = optimizer.param_groups
    for group in groups:
        group["foreach"] = True
    try:
        optimizer.step()
    finally:
        for group in groups:
            group["foreach"] = None


def zero_grad(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.zero_grad()`` (``set_to_none=True``, torch's default): every parameter's gradient set to None,
    without the profiler label around it; the optimizer's own ``zero_grad`` where its class overrides it."""
    if type(optimizer).zero_grad is not th.optim.Optimizer.zero_grad:
        optimizer.zero_grad()
        return
    for group in optimizer.param_groups:
        for p in group["params"]:
            p.grad = None


def mean(values: list[float]) -> np.floating:
    """``np.mean(values)``, the same number of the same type; for one value without numpy's reduction."""
    return np.float64(values[0]) if len(values) == 1 else np.mean(values)


def clip_grad_norm(parameters: Sequence[th.Tensor], max_norm: float) -> th.Tensor:
    """``torch.nn.utils.clip_grad_norm_(parameters, max_norm)`` for parameters of one device and dtype: the foreach
    norms, their norm, and the gradients scaled by min(max_norm / (norm + 1e-6), 1), as torch computes them."""
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return th.tensor(0.0)
    total_norm = th.linalg.vector_norm(th.stack(th._foreach_norm(grads, 2.0)), 2.0)
    th._foreach_mul_(grads, th.clamp(float(max_norm) / (total_norm + 1e-6), max=1.0))
    return total_norm


def one_device_and_dtype(parameters: Sequence[th.Tensor]) -> bool:
    """Whether :func:`clip_grad_norm` applies: every parameter a dense tensor of the first one's device and dtype."""
    if not parameters:
        return False
    device, dtype = parameters[0].device, parameters[0].dtype
    return all(not p.is_sparse and p.device == device and p.dtype == dtype for p in parameters)


def lean_paths(model: Any) -> dict[str, bool]:
    """Which lean pieces ``model`` (an sb3_tedqn algorithm) takes: ``modes``, ``clip``, ``adam``."""
    return {
        "modes": model.policy._flat_modes is not None,
        "clip": model._clip_parameters is not None,
        "adam": lean_optimizer(model.policy.optimizer),
    }
