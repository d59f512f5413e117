"""``ResumableCheckpointCallback``: a resumable checkpoint every ``save_freq`` env steps during ``learn()``."""

import glob
import os
import shutil
import warnings

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_tedqn.checkpoint.callback_state import flatten_callbacks
from sb3_tedqn.checkpoint.env_state import start_recording
from sb3_tedqn.checkpoint.manifest import list_checkpoints
from sb3_tedqn.checkpoint.save_load import NonFiniteParametersError, save_checkpoint


class ResumableCheckpointCallback(BaseCallback):
    """
    Save a resumable checkpoint every ``save_freq`` env steps (all envs counted, as ``num_timesteps``) into
    ``save_path/<name_prefix>_<steps>_steps``, keeping the newest ``keep``. Put it first among the callbacks.
    Resume with ``Algo.load_checkpoint(save_path, env=...)`` and ``resume_learning(model, callback=[...])``.
    """

    def __init__(self, save_freq: int, save_path: str, name_prefix: str = "checkpoint", keep: int = 2, verbose: int = 0):
        super().__init__(verbose)
        if save_freq <= 0 or keep < 1:
            raise ValueError(f"save_freq must be > 0 and keep >= 1, got {save_freq} and {keep}")
        self.save_freq, self.save_path, self.name_prefix, self.keep = save_freq, save_path, name_prefix, keep
        self.last_checkpoint_step: int | None = None

    def _init_callback(self) -> None:
        os.makedirs(self.save_path, exist_ok=True)
        for stale in glob.glob(os.path.join(glob.escape(self.save_path), ".checkpoint-*")):
            shutil.rmtree(stale, ignore_errors=True)  # a write that a kill interrupted

    def _on_training_start(self) -> None:
        if self.last_checkpoint_step is None:
            self.last_checkpoint_step = self.model.num_timesteps
        # envs that pickle as new ones are replayed on restore: their episodes are recorded from the start
        fresh = self.model.num_timesteps == 0  # just reset by learn(), seeded with the model's seed
        start_recording(self.training_env, self.model.seed if fresh else None)
        for callback in flatten_callbacks(self.locals.get("callback", self)):
            for value in vars(callback).values():
                if isinstance(value, VecEnv) and value is not self.training_env:
                    start_recording(value)  # an eval env: from its next reset

    def _on_rollout_start(self) -> None:
        assert self.last_checkpoint_step is not None
        steps = self.model.num_timesteps
        if steps - self.last_checkpoint_step >= self.save_freq and steps < self.model._total_timesteps:
            self.last_checkpoint_step = steps
            path = os.path.join(self.save_path, f"{self.name_prefix}_{steps}_steps")
            try:
                save_checkpoint(self.model, path, callback=self.locals.get("callback", self))
            except (OSError, NonFiniteParametersError) as error:
                # the previous checkpoints stay (none is pruned); the run goes on and tries again next time
                warnings.warn(f"Checkpoint at {steps} steps not written, the previous ones are kept: {error}", stacklevel=2)
                return
            for _, old in list_checkpoints(self.save_path)[: -self.keep]:
                shutil.rmtree(old, ignore_errors=True)
            if self.verbose >= 1:
                print(f"Saving checkpoint to {path}")

    def _on_step(self) -> bool:
        return True
