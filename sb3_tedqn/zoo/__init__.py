"""
RL Zoo bridge: registers this package's algorithms, their hyperparameter files and optuna samplers in rl_zoo3.

Names in ``rl_zoo3.ALGOS`` after ``register()``:

- ``tedqn``, ``ddqn``, ``dsn``, ``edqn``, ``adqn``: this package's classes;
- ``dqn``: **sb3_tedqn.DQN** (TEDQN with K = 1 and the max estimator; trains bit-identically to SB3's DQN), so
  that every algorithm of a comparison runs one code path. This replaces the zoo's ``dqn`` in the process that
  calls ``register()`` (the ``sb3-tedqn`` command does);
- ``sb3_dqn``: stable_baselines3.DQN itself, with the same hyperparameters as ``dqn``, for a reference run.
"""

from sb3_tedqn.zoo.hyperparams import HyperparameterError, hyperparams_file, validate_hyperparams
from sb3_tedqn.zoo.registry import ZOO_ALGOS, register

__all__ = ["ZOO_ALGOS", "HyperparameterError", "hyperparams_file", "register", "validate_hyperparams"]
