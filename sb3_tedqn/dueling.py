"""Dueling heads (Wang et al. 2016, "Dueling Network Architectures for Deep Reinforcement Learning")."""

from typing import Any

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.dqn.policies import QNetwork
from torch import nn


class DuelingAggregation(nn.Module):
    """
    The last step of a dueling head (Wang et al. 2016, eq. 9): its input holds V(s) then the advantages A(s, ·) along
    the last dimension, its output Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a'). No parameters; any leading shape.
    """

    def forward(self, x: th.Tensor) -> th.Tensor:
        value, advantages = x[..., :1], x[..., 1:]
        return value + advantages - advantages.mean(dim=-1, keepdim=True)


class DuelingQNetwork(QNetwork):
    """
    SB3's ``QNetwork`` with a dueling head: the MLP of ``net_arch`` is shared by the two streams, and its last
    linear layer has 1 + n_actions outputs, V(s) and A(s, ·) (one linear layer per stream, stored as one), followed
    by ``DuelingAggregation``. ``q_net`` stays an ``nn.Sequential`` of linear and parameter-free layers, so the
    target ensemble evaluates every snapshot in its hand-batched path.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        n_actions = int(self.action_space.n)  # type: ignore[attr-defined]
        layers = create_mlp(self.features_dim, n_actions + 1, self.net_arch, self.activation_fn)
        self.q_net = nn.Sequential(*layers, DuelingAggregation())
