"""The checkpoint methods of every sb3_tedqn algorithm: ``save_checkpoint``, ``load_checkpoint`` and ``resume``."""

from typing import Any, TypeVar, cast

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_tedqn.checkpoint.save_load import load_checkpoint, resume_learning, save_checkpoint

SelfResumable = TypeVar("SelfResumable", bound="ResumableMixin")


class ResumableMixin:
    """Checkpoints that resume exactly, as methods of an SB3 algorithm (see :mod:`sb3_tedqn.checkpoint`)."""

    def save_checkpoint(self, path: str, callback: BaseCallback | None = None) -> None:
        """Save the model, its replay buffer, every RNG state, the env's state and ``callback``'s, to resume exactly."""
        save_checkpoint(cast(BaseAlgorithm, self), path, callback=callback)

    @classmethod
    def load_checkpoint(
        cls: type[SelfResumable], path: str, env: GymEnv | None = None, device: th.device | str = "auto"
    ) -> SelfResumable:
        """Load a checkpoint (a checkpoint folder, or a folder of them: the newest); with ``env=None`` the saved
        env is rebuilt, else ``env`` (a fresh one of the same make) is put back into the saved state."""
        return cast(SelfResumable, load_checkpoint(cast(Any, cls), path, env=env, device=device))

    def resume(
        self: SelfResumable, callback: MaybeCallback = None, log_interval: int = 4, progress_bar: bool = False
    ) -> SelfResumable:
        """Continue a run loaded by ``load_checkpoint`` to its original budget, with the same callbacks as it had."""
        model = cast(BaseAlgorithm, self)
        return cast(
            SelfResumable, resume_learning(model, callback=callback, log_interval=log_interval, progress_bar=progress_bar)
        )
