"""Registration into rl_zoo3's shared dictionaries (``ALGOS``, optuna's samplers and converters)."""

from typing import Any

from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_tedqn.baselines import ALGOS


class ReferenceDQN(SB3DQN):
    """stable_baselines3.DQN, unchanged but for its tensorboard run name (``SB3_DQN``, not sb3_tedqn.DQN's ``DQN``)."""

    def learn(self, total_timesteps: int, tb_log_name: str = "SB3_DQN", **kwargs: Any) -> "ReferenceDQN":  # type: ignore[override]
        return super().learn(total_timesteps, tb_log_name=tb_log_name, **kwargs)


#: The zoo keys this package adds, and the class each runs.
ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {**ALGOS, "sb3_dqn": ReferenceDQN}


def register() -> None:
    """Add this package's algorithms to rl_zoo3 (in place: every zoo module shares these dicts)."""
    from rl_zoo3 import hyperparams_opt
    from rl_zoo3.utils import ALGOS as ZOO

    from sb3_tedqn.zoo import samplers

    ZOO.update(ZOO_ALGOS)
    # MinAtar: its envs, and its network's name for the policy_kwargs strings rl_zoo3 evaluates in exp_manager
    from rl_zoo3 import exp_manager

    from sb3_tedqn.minatar import MinAtarCNN, register_minatar_envs

    register_minatar_envs()
    exp_manager.MinAtarCNN = MinAtarCNN  # type: ignore[attr-defined]
    # and prioritized replay's, for `replay_buffer_class: PrioritizedReplayBuffer` (what the `per` key sets)
    from sb3_tedqn.prioritized import PrioritizedReplayBuffer

    exp_manager.PrioritizedReplayBuffer = PrioritizedReplayBuffer  # type: ignore[attr-defined]
    for key in ZOO_ALGOS:
        hyperparams_opt.HYPERPARAMS_SAMPLER[key] = samplers.SAMPLERS[key]
        hyperparams_opt.HYPERPARAMS_CONVERTER[key] = samplers.CONVERTERS[key]
