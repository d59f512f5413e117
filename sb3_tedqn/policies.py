"""SB3's DQN policies plus the target ensemble, so that the policy's state dict carries every snapshot."""

import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
)
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from sb3_tedqn.dueling import DuelingQNetwork
from sb3_tedqn.ensemble import TargetEnsemble
from sb3_tedqn.layer_norm import with_layer_norm


class TEDQNPolicy(DQNPolicy):
    """
    DQN policy (online ``q_net`` and newest target ``q_net_target``) with a ``target_ensemble`` of
    ``n_targets`` snapshots. Arguments are those of ``stable_baselines3.dqn.policies.DQNPolicy``, plus:

    :param n_targets: K, the number of target snapshots (set by the algorithm from its ``n_targets``)
    :param dueling: a dueling head (``DuelingQNetwork``) for the online network and every target snapshot
    :param layer_norm: a LayerNorm after every hidden linear layer of the Q-network's head, before its activation
        (Linear -> LayerNorm -> activation, as in PQN), in the online network and every target snapshot, each with
        its own LayerNorm parameters. The features extractor (``NatureCNN``, ``CombinedExtractor``) is unchanged.
    """

    target_ensemble: TargetEnsemble

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_targets: int | None = None,
        dueling: bool = False,
        layer_norm: bool = False,
    ) -> None:
        for name, flag in (("dueling", dueling), ("layer_norm", layer_norm)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"`policy_kwargs['{name}']` must be a bool, got {flag!r}")
        self.dueling = bool(dueling)
        self.layer_norm = bool(layer_norm)
        if n_targets is None:
            raise ValueError(
                f"{type(self).__name__} needs `n_targets`. If you are loading a model saved by sb3_tedqn "
                "(TEDQN, DQN, DDQN, DSN, EDQN, ADQN), load it with that sb3_tedqn class, not stable_baselines3.DQN."
            )
        self.n_targets = n_targets
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def make_q_net(self) -> QNetwork:
        if self.dueling:
            net_args = self._update_features_extractor(self.net_args, features_extractor=None)
            q_net: QNetwork = DuelingQNetwork(**net_args).to(self.device)
        else:
            q_net = super().make_q_net()
        if self.layer_norm:
            q_net.q_net = with_layer_norm(q_net.q_net).to(self.device)
        return q_net

    def _build(self, lr_schedule: Schedule) -> None:
        if self.layer_norm and not self.net_arch:
            warnings.warn(
                f"`layer_norm=True` with net_arch={self.net_arch}: the Q-network's head has no hidden layer, so no "
                "LayerNorm is added (give net_arch a hidden layer, e.g. [512] after a CNN)",
                stacklevel=2,
            )
        super()._build(lr_schedule)
        self.target_ensemble = TargetEnsemble(self.q_net_target, self.n_targets)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_targets=self.n_targets, dueling=self.dueling, layer_norm=self.layer_norm)
        return data


MlpPolicy = TEDQNPolicy


class CnnPolicy(TEDQNPolicy):
    """``TEDQNPolicy`` with SB3's ``NatureCNN`` features extractor by default (images)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_targets: int | None = None,
        dueling: bool = False,
        layer_norm: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch,
            activation_fn,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            n_targets,
            dueling,
            layer_norm,
        )


class MultiInputPolicy(TEDQNPolicy):
    """``TEDQNPolicy`` with SB3's ``CombinedExtractor`` by default (Dict observations)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_targets: int | None = None,
        dueling: bool = False,
        layer_norm: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch,
            activation_fn,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            n_targets,
            dueling,
            layer_norm,
        )
