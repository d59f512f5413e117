"""sb3-tedqn: the ensemble DQN of Chen et al. (2018) for Stable-Baselines3, with its baselines."""

from sb3_tedqn.baselines import ADQN, ALGOS, DDQN, DQN, DSN, EDQN
from sb3_tedqn.buffers import DictNextActionReplayBuffer, NextActionReplayBuffer
from sb3_tedqn.checkpoint import ResumableCheckpointCallback
from sb3_tedqn.prioritized import PrioritizedReplayBuffer
from sb3_tedqn.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, TEDQNPolicy
from sb3_tedqn.tedqn import TEDQN

__version__ = "0.2.0"

__all__ = [
    "ADQN",
    "ALGOS",
    "DDQN",
    "DQN",
    "DSN",
    "EDQN",
    "TEDQN",
    "CnnPolicy",
    "DictNextActionReplayBuffer",
    "MlpPolicy",
    "MultiInputPolicy",
    "NextActionReplayBuffer",
    "PrioritizedReplayBuffer",
    "ResumableCheckpointCallback",
    "TEDQNPolicy",
]
