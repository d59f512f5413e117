"""
MinAtar (Young & Tian 2019): five small-pixel games (10 × 10 × n channels of 0/1) that DQN-family papers use on
modest hardware. ``pip install "sb3-tedqn[minatar]"``; the games are ``MinAtar/<Game>-v1`` (minimal action set)
and ``-v0`` (all 6 actions), for Asterix, Breakout, Freeway, Seaquest and SpaceInvaders.

``MinAtarCNN`` is the network of the MinAtar DQN baseline as a features extractor: one 3 × 3 convolution with 16
filters (stride 1) and a ReLU; the Q-head adds the hidden layer of 128 units (``net_arch=[128]``).
"""

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


class MinAtarCNN(BaseFeaturesExtractor):
    """
    One 3 × 3 convolution (16 filters, stride 1) and a ReLU over a channels-last MinAtar state, flattened.

    :param observation_space: a Box of shape (height, width, channels), as MinAtar's gymnasium envs give it
    :param n_filters: filters of the convolution (16 in the MinAtar baseline)
    """

    def __init__(self, observation_space: spaces.Box, n_filters: int = 16) -> None:
        height, width, channels = observation_space.shape
        super().__init__(observation_space, features_dim=n_filters * (height - 2) * (width - 2))
        self.conv = nn.Sequential(nn.Conv2d(channels, n_filters, kernel_size=3, stride=1), nn.ReLU(), nn.Flatten())

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.conv(observations.permute(0, 3, 1, 2))  # channels last -> first


def register_minatar_envs() -> bool:
    """Register MinAtar's gymnasium envs (its package declares them as a plugin that gymnasium does not load).
    Returns whether MinAtar is installed."""
    try:
        from minatar.gym import register_envs
    except ImportError:
        return False
    import gymnasium as gym

    if "MinAtar/Breakout-v1" not in gym.envs.registry:
        register_envs()
    return True
