"""Loading the parameters that ``stable_baselines3.DQN`` saved into a TEDQN, whose policy holds a target ensemble."""

from typing import Any

import torch as th
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import TensorDict

from sb3_tedqn.policies import TEDQNPolicy


class SB3FilesMixin(SB3DQN):
    """``set_parameters`` that also reads SB3's DQN files."""

    policy: TEDQNPolicy

    def set_parameters(
        self,
        load_path_or_dict: str | TensorDict,
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """
        SB3's ``set_parameters``. Parameters saved by ``stable_baselines3.DQN`` (no target ensemble in the policy)
        load too: with K > 1 the ensemble starts from their target network, as a new model's starts from its own.
        """
        if isinstance(load_path_or_dict, dict):
            params: dict[str, Any] = dict(load_path_or_dict)
        else:
            _, params, _ = load_from_zip_file(load_path_or_dict, device=device, load_data=False)
        if "policy" in params:
            params["policy"] = self.policy.target_ensemble.state_from_target(params["policy"], prefix="target_ensemble.")
        super().set_parameters(params, exact_match=exact_match, device=device)
