"""
The lean path: SB3's DQN computation, in the same order and with the same numbers, without the bookkeeping whose
result is not used. Each piece below does what SB3 (or torch, called the way SB3 calls it) does, bit for bit, and
falls back to SB3's own call wherever the shortcut's precondition does not hold:

- **mode switches** (``policy.set_training_mode``, twice per rollout and once per ``train()``): SB3's walk of
  the online network's module tree sets each module's ``training`` flag; where no module overrides ``train()``
  the same flags are set from a list made once;
- **gradient clipping** (``clip_grad_norm_``): torch's foreach computation for one device and dtype, without
  regrouping the gradients at each step;
- **the Q-network's forward pass** (at each env step's action and in each gradient step): for SB3's plain
  ``QNetwork`` (a ``FlattenExtractor`` on a non-image Box space, or :class:`~sb3_tedqn.minatar.MinAtarCNN` on a
  Box space whose observations only need a float cast; then linear layers, ReLU or Tanh activations and
  LayerNorms) with no hook registered anywhere, the same torch functions that its modules' ``forward`` methods
  call, without the module calls around them;
- **zeroing the gradients** and **the loss's mean for the log** (one value, one gradient step per call);
- **the optimizer's step**: torch's multi-tensor (foreach) Adam or RMSprop (centered or not, with or without
  momentum, as the MinAtar baseline uses it), which on CPU give the same numbers as the per-parameter loop that
  torch picks there by default, in a few calls instead of a Python loop over the parameters. Only for
  ``torch.optim.Adam`` and ``torch.optim.RMSprop`` with their default implementation options on CPU tensors; the
  optimizer's saved state is unchanged.

:func:`lean_paths` says which of these a model takes.
"""

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn
from torch.nn import functional as F
from torch.nn.modules import module as torch_module

from sb3_tedqn.minatar import MinAtarCNN

#: the options of ``torch.optim.Adam`` and ``torch.optim.RMSprop`` under which their foreach step equals their
#: default CPU step (a missing option counts as its default)
_FOREACH_DEFAULTS = {"foreach": None, "fused": None, "capturable": False, "differentiable": False}
_FOREACH_OPTIMIZERS = (th.optim.Adam, th.optim.RMSprop)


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


_LAYERS = (nn.Linear, nn.ReLU, nn.Tanh, nn.LayerNorm)
_HOOKS = ("_forward_hooks", "_forward_pre_hooks", "_backward_hooks", "_backward_pre_hooks")
_GLOBAL_HOOKS = ("_global_forward_hooks", "_global_forward_pre_hooks", "_global_backward_hooks", "_global_backward_pre_hooks")


class _Plan(NamedTuple):
    network: QNetwork
    extractor: nn.Module
    flatten: nn.Flatten
    head: nn.Sequential
    layers: tuple[nn.Module, ...]
    conv: tuple[nn.Conv2d, nn.ReLU] | None  # MinAtarCNN's convolution and its activation; None for FlattenExtractor
    container: nn.Module | None  # the Sequential that holds them (MinAtarCNN's ``conv``); None for FlattenExtractor


def _conv_layers(extractor: nn.Module) -> tuple[nn.Conv2d, nn.ReLU, nn.Flatten] | None:
    """The modules of a ``MinAtarCNN`` that :func:`forward` reads: its Sequential of a zero-padded Conv2d, a ReLU and
    a Flatten, exactly; None for any other extractor."""
    if type(extractor) is not MinAtarCNN or type(extractor.conv) is not nn.Sequential or len(extractor.conv) != 3:
        return None
    conv, relu, flatten = tuple(extractor.conv)
    if type(conv) is not nn.Conv2d or type(relu) is not nn.ReLU or type(flatten) is not nn.Flatten:
        return None
    if conv.padding_mode != "zeros" or isinstance(conv.padding, str):
        return None
    return conv, relu, flatten


def _mlp_plan(network: nn.Module) -> _Plan | None:
    """The modules that :func:`forward` reads, where ``network`` is SB3's ``QNetwork`` exactly, with a head of plain
    layers (linear, ReLU, Tanh, LayerNorm) after a ``FlattenExtractor`` on a non-image Box space, or after a
    ``MinAtarCNN`` on a Box space whose observations SB3 only casts to float (no division by 255)."""
    if type(network) is not QNetwork or not isinstance(network.observation_space, spaces.Box):
        return None
    space, head, extractor = network.observation_space, network.q_net, network.features_extractor
    if type(head) is not nn.Sequential or not all(type(layer) in _LAYERS for layer in head):
        return None
    conv: tuple[nn.Conv2d, nn.ReLU] | None = None
    container: nn.Module | None = None
    if type(extractor) is FlattenExtractor and not is_image_space(space):
        flatten = extractor.flatten
    elif (conv_layers := _conv_layers(extractor)) is not None and not (network.normalize_images and is_image_space(space)):
        conv2d, relu, flatten = conv_layers
        conv, container = (conv2d, relu), extractor.conv  # type: ignore[assignment]
    else:
        return None
    if type(flatten) is not nn.Flatten:
        return None
    return _Plan(network, extractor, flatten, head, tuple(head), conv, container)


def _plan_holds(plan: _Plan) -> bool:
    """Whether the network still is the plan's modules, with no hook on any of them nor a global one."""
    network = plan.network
    conv = plan.conv or ()
    containers = () if plan.container is None else (plan.container,)
    modules = (network, plan.extractor, plan.flatten, plan.head, *plan.layers, *conv, *containers)
    if conv and (
        plan.extractor.conv is not plan.container  # replaced, even by a Sequential of the same modules
        or tuple(plan.container._modules.values()) != (*conv, plan.flatten)  # type: ignore[union-attr]
    ):
        return False
    return not (
        th.compiler.is_compiling()
        or th._C._get_tracing_state()
        or any(getattr(torch_module, name) for name in _GLOBAL_HOOKS)
        or any(getattr(module, name) for module in modules for name in _HOOKS)
        or network.q_net is not plan.head
        or network.features_extractor is not plan.extractor
        or (not conv and plan.extractor.flatten is not plan.flatten)
        or tuple(plan.head._modules.values()) != plan.layers
    )


def forward(network: nn.Module, obs: th.Tensor) -> th.Tensor:
    """``network(obs)``, computed by the functions its modules call, where it is SB3's plain ``QNetwork`` (see
    :func:`_mlp_plan`) and no hook is registered on it or globally; ``network(obs)`` itself otherwise."""
    plan = network.__dict__.get("_lean_plan", False)
    if plan is False:
        plan = network.__dict__["_lean_plan"] = _mlp_plan(network)
    if plan is None or not _plan_holds(plan):
        return network(obs)
    # BaseModel.extract_features: preprocess_obs (a float cast), then the extractor: nn.Flatten, or MinAtarCNN's
    # channels-last to channels-first permutation, nn.Conv2d (its _conv_forward with zero padding), ReLU and nn.Flatten
    x = obs.float()
    if plan.conv is not None:
        conv, relu = plan.conv
        x = F.conv2d(x.permute(0, 3, 1, 2), conv.weight, conv.bias, conv.stride, conv.padding, conv.dilation, conv.groups)
        x = F.relu(x, inplace=relu.inplace)
    x = x.flatten(plan.flatten.start_dim, plan.flatten.end_dim)
    for layer in plan.layers:  # nn.Sequential: each layer's forward, in order
        if type(layer) is nn.Linear:
            x = F.linear(x, layer.weight, layer.bias)
        elif type(layer) is nn.ReLU:
            x = F.relu(x, inplace=layer.inplace)
        elif type(layer) is nn.Tanh:
            x = th.tanh(x)
        else:
            x = F.layer_norm(x, layer.normalized_shape, layer.weight, layer.bias, layer.eps)
    return x


def predict(policy: nn.Module, obs: th.Tensor, deterministic: bool) -> th.Tensor:
    """``policy._predict(obs, deterministic)`` of a DQN policy: the greedy actions, through :func:`forward`."""
    if type(policy)._predict is not DQNPolicy._predict:  # type: ignore[attr-defined]
        return policy._predict(obs, deterministic=deterministic)  # type: ignore[operator]
    return forward(policy.q_net, obs).argmax(dim=1).reshape(-1)  # type: ignore[arg-type]


def lean_optimizer(optimizer: th.optim.Optimizer) -> bool:
    """Whether the optimizer's step can take torch's foreach implementation: ``torch.optim.Adam`` or
    ``torch.optim.RMSprop`` itself, default implementation options, every parameter a dense floating-point CPU
    tensor."""
    if type(optimizer) not in _FOREACH_OPTIMIZERS:
        return False
    for group in optimizer.param_groups:
        if any(group.get(key, default) != default for key, default in _FOREACH_DEFAULTS.items()):
            return False
        if any(p.device.type != "cpu" or p.is_sparse or not p.is_floating_point() for p in group["params"]):
            return False
    return True


def foreach_step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()`` through torch's foreach Adam or RMSprop (see :func:`lean_optimizer`); ``foreach`` is put
    back to None after the step, so the optimizer's state and saved state are what SB3's step leaves."""
    groups = optimizer.param_groups
    for group in groups:
        group["foreach"] = True
    try:
        optimizer.step()
    finally:
        for group in groups:
            group["foreach"] = None


#: the earlier name of :func:`foreach_step`, when it took Adam only
adam_step = foreach_step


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


def forward_taken(network: nn.Module) -> bool:
    """Whether :func:`forward` computes ``network`` itself now: the plan it runs (the one it cached, or the one it
    would make) exists and holds (no hook, no module replaced)."""
    plan = network.__dict__.get("_lean_plan", False)
    plan = _mlp_plan(network) if plan is False else plan
    return plan is not None and _plan_holds(plan)


def lean_paths(model: Any) -> dict[str, bool]:
    """Which lean pieces ``model`` (an sb3_tedqn algorithm) takes: ``forward`` (the plan that runs, holding),
    ``modes``, ``clip``, ``optimizer`` (the foreach step of Adam or RMSprop)."""
    return {
        "forward": forward_taken(model.q_net),
        "modes": model.policy._flat_modes is not None,
        "clip": model._clip_parameters is not None,
        "optimizer": lean_optimizer(model.policy.optimizer),
    }
