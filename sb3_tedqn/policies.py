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
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.dqn import policies as sb3_policies
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from sb3_tedqn.dueling import DuelingQNetwork
from sb3_tedqn.ensemble import TargetEnsemble
from sb3_tedqn.layer_norm import with_layer_norm
from sb3_tedqn.lean import flat_training_modules, set_flags


# Modules that behave differently in train and eval mode: with one of them in the online network, its pass
# at s' switches to eval mode (see ``TEDQN._online_next_q_values``).
_MODE_DEPENDENT = (
    nn.modules.batchnorm._BatchNorm,
    nn.modules.dropout._DropoutNd,
    nn.modules.instancenorm._InstanceNorm,
    nn.RReLU,
)


def has_mode_dependent_module(network: nn.Module) -> bool:
    """Whether ``network`` holds a module that behaves differently in train and eval mode (BatchNorm, dropout, ...)."""
    return any(isinstance(module, _MODE_DEPENDENT) for module in network.modules())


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
        self._flat_modes = flat_training_modules(self.q_net)

    def set_training_mode(self, mode: bool) -> None:
        """DQN's: the online network and the policy in train or eval mode. The same flags as SB3 sets, from a list
        of the online network's modules made once, where none overrides ``train()`` (see :mod:`sb3_tedqn.lean`)."""
        modules = self.__dict__.get("_flat_modes")
        if modules is None or modules[0] is not self.q_net:  # SB3's walk (also where q_net was replaced)
            super().set_training_mode(mode)
            return
        set_flags([*modules, self], mode)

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


#: SB3's DQN policies -> this package's (the same networks plus the target ensemble): models saved by SB3's DQN
#: load into every sb3_tedqn class
SB3_POLICIES: dict[type[BasePolicy], type[TEDQNPolicy]] = {
    sb3_policies.DQNPolicy: MlpPolicy,
    sb3_policies.CnnPolicy: CnnPolicy,
    sb3_policies.MultiInputPolicy: MultiInputPolicy,
}
