"""
K frozen target snapshots, stored stacked along a leading member axis, evaluated in one batched call.

The snapshots are buffers of a ``TargetEnsemble`` module that is a submodule of the policy, so
``policy.state_dict()`` carries them (and their ring order) and they follow ``.to(device)``.
"""

from typing import Any, cast

import torch as th
from stable_baselines3.dqn.policies import QNetwork
from torch import nn
from torch.func import functional_call, vmap

from sb3_tedqn import lean
from sb3_tedqn.dueling import DuelingAggregation
from sb3_tedqn.targets import recency_weights

# Parameter-free modules that act elementwise (or, as the dueling head's last step, along the last dimension),
# so they can be applied to a [K, batch, features] tensor.
_ELEMENTWISE = (
    nn.ReLU, nn.ReLU6, nn.LeakyReLU, nn.ELU, nn.SELU, nn.CELU, nn.GELU, nn.SiLU, nn.Mish, nn.Tanh,
    nn.Sigmoid, nn.Softplus, nn.Hardtanh, nn.Hardswish, nn.Hardsigmoid, nn.Identity,
)  # fmt: skip


def _mlp_layers(template: nn.Module) -> list[nn.Module] | None:
    """The layers of an SB3 ``QNetwork`` whose features extractor has no parameters and whose head is a plain MLP."""
    q_net = getattr(template, "q_net", None)
    extractor = getattr(template, "features_extractor", None)
    if not isinstance(q_net, nn.Sequential) or extractor is None:
        return None
    if any(True for _ in extractor.parameters()) or any(True for _ in extractor.buffers()):
        return None
    layers = list(q_net)
    if not all(isinstance(layer, (nn.Linear, nn.LayerNorm, *_ELEMENTWISE, DuelingAggregation)) for layer in layers):
        return None
    if any(isinstance(layer, nn.LayerNorm) and len(layer.normalized_shape) != 1 for layer in layers):
        return None
    return layers


class TargetEnsemble(nn.Module):
    """
    A ring of ``n_members`` snapshots of a Q-network (the policy's ``q_net_target``, used as the template).
    With one member, the template (the DQN target network) is the only snapshot and no copy is kept.

    Start: every slot holds a copy of the initial network, but only one counts as present; each ``push``
    adds one member until ``n_members`` are held, then replaces the oldest. The recency weights are
    renormalised over the members present, so the ensemble grows from plain DQN into the full ensemble.

    :param template: the network whose parameters and buffers are snapshotted (not registered here)
    :param n_members: K, the number of snapshots kept
    """

    def __init__(self, template: QNetwork, n_members: int) -> None:
        super().__init__()
        self.n_members = n_members
        self._template = [template]  # a list, so that the template is not registered as a submodule twice
        self._names: list[str] = []
        for name, tensor in [*template.named_parameters(), *template.named_buffers()]:
            self._names.append(name)
            if n_members > 1:  # with one member, the template itself is the ensemble: no copy is kept
                self.register_buffer(self._key(name), tensor.detach().unsqueeze(0).repeat_interleave(n_members, dim=0).clone())
        # The order of the members: the slots held, newest first. Kept as a Python list (read at every gradient
        # step) and mirrored in the buffer ``member_ages`` (the age of each slot, 0 the newest, -1 empty), so that
        # the state dict carries it as a float tensor, as any other network state.
        self._order = [0]
        if n_members > 1:
            self.register_buffer("member_ages", self._ages_tensor(self._order))
        self._mlp = _mlp_layers(template)
        # per layer of a batchable MLP: its elementwise module, or a linear / LayerNorm layer's kind and the keys of
        # its stacked weight and bias (None where it has none)
        self._mlp_plan: list[tuple[nn.Module, str | None, str | None] | nn.Module] | None = None
        if self._mlp is not None:
            self._mlp_plan = [
                (
                    layer,
                    self._key(f"q_net.{i}.weight") if getattr(layer, "weight", None) is not None else None,
                    self._key(f"q_net.{i}.bias") if getattr(layer, "bias", None) is not None else None,
                )
                if isinstance(layer, (nn.Linear, nn.LayerNorm))
                else layer
                for i, layer in enumerate(self._mlp)
            ]
        self._use_vmap = True
        self._weights_cache: dict[tuple[float, tuple[int, ...], str], th.Tensor] = {}

    @staticmethod
    def _key(name: str) -> str:
        return "member_" + name.replace(".", "__")

    @property
    def template(self) -> QNetwork:
        return self._template[0]

    def stacked(self) -> dict[str, th.Tensor]:
        """Parameter / buffer name of the template -> [K, ...] stacked tensor (with K = 1, views of the template)."""
        if self.n_members == 1:
            state = dict([*self.template.named_parameters(), *self.template.named_buffers()])
            return {name: state[name].detach().unsqueeze(0) for name in self._names}
        return {name: getattr(self, self._key(name)) for name in self._names}

    def member_state(self, slot: int) -> dict[str, th.Tensor]:
        """The parameters and buffers of one slot, as views."""
        return {name: tensor[slot] for name, tensor in self.stacked().items()}

    @property
    def newest(self) -> int:
        """The slot of the newest member."""
        return self._order[0]

    @property
    def n_present(self) -> int:
        """How many members are held (grows from 1 to ``n_members``)."""
        return len(self._order)

    def ages(self) -> list[int]:
        """The slots ordered from newest (i = 1) to oldest present member."""
        return list(self._order)

    def _ages_tensor(self, order: list[int]) -> th.Tensor:
        ages = th.full((self.n_members,), -1.0)
        for age, slot in enumerate(order):
            ages[slot] = float(age)
        return ages

    @th.no_grad()
    def push(self, source: nn.Module) -> None:
        """Copy ``source`` (same architecture as the template) into the ring as the newest member."""
        if self.n_members == 1:
            assert source is self.template, "with one member, the ensemble is the template network itself"
            return
        # the first empty slot while the ensemble grows, then the oldest member's (a ring, from slot 0 on)
        empty = [slot for slot in range(self.n_members) if slot not in self._order]
        slot = empty[0] if empty else self._order[-1]
        current = dict([*source.named_parameters(), *source.named_buffers()])
        for name, tensor in self.stacked().items():
            tensor[slot].copy_(current[name])
        self._set_order([slot, *[held for held in self._order if held != slot]][: self.n_members])

    def _set_order(self, order: list[int]) -> None:
        self._order = order
        if self.n_members > 1:
            cast(th.Tensor, self.member_ages).copy_(self._ages_tensor(order))

    def weights(self, decay: float) -> th.Tensor:
        """[K] recency weights per ring slot: λ^(age) normalised over the members present, 0 for empty slots."""
        first = next(iter(self.stacked().values()))
        key = (float(decay), tuple(self._order), str(first.device))
        cached = self._weights_cache.get(key)
        if cached is None:
            per_age = recency_weights(decay, self.n_present)
            weights = th.zeros(self.n_members, dtype=th.float64)
            for age, slot in enumerate(self.ages()):
                weights[slot] = per_age[age]
            if len(self._weights_cache) > 64:
                self._weights_cache.clear()
            cached = self._weights_cache[key] = weights.to(device=first.device, dtype=th.float32)
        return cached

    @th.no_grad()
    def forward(self, obs: Any) -> th.Tensor:
        """Q-values of every slot at ``obs``: [K, batch, n_actions], in one batched call."""
        if self.n_members == 1:
            return lean.forward(self.template, obs).unsqueeze(0)
        if self._mlp is not None:
            return self._forward_mlp(obs)
        if self._use_vmap:
            try:
                return vmap(self._call_member, in_dims=(0, None), randomness="different")(self.stacked(), obs)
            except Exception:  # a module vmap cannot batch: fall back to a loop over the members (correct, slower)
                self._use_vmap = False
        return th.stack([self._call_member(self.member_state(slot), obs) for slot in range(self.n_members)])

    def _call_member(self, state: dict[str, th.Tensor], obs: Any) -> th.Tensor:
        return functional_call(self.template, state, (obs,))

    def _forward_mlp(self, obs: Any) -> th.Tensor:
        template = self.template
        features = template.extract_features(obs, template.features_extractor)  # [batch, features]
        assert self._mlp_plan is not None
        buffers = cast(dict[str, th.Tensor], self._buffers)
        hidden = features
        for step in self._mlp_plan:
            if isinstance(step, nn.Module):
                hidden = step(hidden)
                continue
            layer, weight_key, bias_key = step
            bias = buffers[bias_key].unsqueeze(1) if bias_key is not None else None  # [K, 1, out]
            if isinstance(layer, nn.LayerNorm):  # normalise each member's rows, then its own affine map
                hidden = th.nn.functional.layer_norm(hidden, layer.normalized_shape, eps=layer.eps)
                if weight_key is not None:
                    hidden = hidden * buffers[weight_key].unsqueeze(1)
                if bias is not None:
                    hidden = hidden + bias
                continue
            assert weight_key is not None
            weight = buffers[weight_key].transpose(1, 2)  # [K, in, out]
            if hidden.dim() == 2:  # first layer: the features are shared by every member
                hidden = th.matmul(hidden, weight)  # [K, batch, out]
                if bias is not None:
                    hidden = hidden + bias
            elif bias is not None:
                hidden = th.baddbmm(bias, hidden, weight)
            else:
                hidden = th.bmm(hidden, weight)
        return hidden

    def state_from_target(self, policy_state: dict[str, Any], prefix: str) -> dict[str, Any]:
        """
        A policy state dict without any ensemble entry (saved by SB3's DQN) -> the same with the ensemble entries
        a new ensemble would have: every slot a copy of ``q_net_target``, one member held. Other state dicts are
        returned as they are.
        """
        if self.n_members == 1 or any(key.startswith(prefix) for key in policy_state):
            return policy_state
        state = dict(policy_state)
        for name in self._names:
            target = state.get("q_net_target." + name)
            if target is None:  # not a DQN policy's state dict: leave the mismatch to load_state_dict
                return policy_state
            state[prefix + self._key(name)] = target.detach().unsqueeze(0).repeat_interleave(self.n_members, dim=0).clone()
        state[prefix + "member_ages"] = self._ages_tensor([0])
        return state

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        # Files written before the ring state became buffers hold it as a dict under "_extra_state"
        legacy = state_dict.pop(prefix + "_extra_state", None)
        if legacy is not None:
            if legacy["n_members"] != self.n_members:
                raise ValueError(f"Saved ensemble has {legacy['n_members']} members, this one {self.n_members}")
            if self.n_members > 1:
                newest, n_members = int(legacy["newest"]), self.n_members
                order = [(newest - age) % n_members for age in range(int(legacy["n_present"]))]
                state_dict[prefix + "member_ages"] = self._ages_tensor(order)
        super()._load_from_state_dict(state_dict, prefix, *args)
        if self.n_members > 1:
            ages = cast(th.Tensor, self.member_ages).tolist()
            held = sorted((age, slot) for slot, age in enumerate(ages) if age >= 0)
            if not held:
                raise ValueError(f"`member_ages` holds no member: {ages}")
            self._order = [slot for _, slot in held]
        self._weights_cache.clear()
