"""
``sb3-tedqn train --checkpoint-freq N`` and ``--resume``: rl_zoo3's ExperimentManager, with resumable checkpoints.

A run's checkpoints go to ``<run folder>/checkpoints/``. ``--resume`` picks the newest unfinished run of the
algorithm and env under ``-f`` (a run folder without its final ``<env>.zip``) and continues it from its newest
checkpoint, into the same folder: the same final model, ``evaluations.npz`` with every evaluation,
``monitor.csv`` and the tensorboard run continued. An unfinished run without a checkpoint starts over.
"""

import os
import re
import shutil
from typing import Any

from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_tedqn.checkpoint import ResumableCheckpointCallback, latest_checkpoint, load_checkpoint, resume_learning

CHECKPOINT_FOLDER = "checkpoints"


class NothingToResume(RuntimeError):
    pass


def unfinished_runs(log_path: str, env_name: str) -> list[str]:
    """The run folders ``<log_path>/<env>_<N>`` without a final model, newest (highest N) last."""
    if not os.path.isdir(log_path):
        return []
    runs = []
    for name in os.listdir(log_path):
        match = re.fullmatch(re.escape(env_name) + r"_(\d+)", name)
        folder = os.path.join(log_path, name)
        if match and os.path.isdir(folder) and not os.path.exists(os.path.join(folder, f"{env_name}.zip")):
            runs.append((int(match[1]), folder))
    return [folder for _, folder in sorted(runs)]


def resumable_manager(checkpoint_freq: int, resume: bool) -> type[ExperimentManager]:
    """An ExperimentManager class that checkpoints every ``checkpoint_freq`` env steps and, with ``resume``,
    continues the newest unfinished run."""

    class ResumableExperimentManager(ExperimentManager):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.checkpoint: str | None = None
            if not resume:
                return
            runs = unfinished_runs(self.log_path, str(self.env_name))
            if not runs:
                raise NothingToResume(
                    f"Nothing to resume: no unfinished {self.algo} run of {self.env_name} under {self.log_path}"
                )
            self.save_path = runs[-1]
            self.params_path = f"{self.save_path}/{self.env_name}"
            self.checkpoint = latest_checkpoint(os.path.join(self.save_path, CHECKPOINT_FOLDER))
            if self.checkpoint is None:  # killed before its first checkpoint: start over in the same folder
                print(f"No checkpoint in {self.save_path}: the run starts over")
                shutil.rmtree(self.save_path)
            else:
                print(f"Resuming {self.save_path} from {self.checkpoint}")

        def create_callbacks(self) -> None:
            super().create_callbacks()
            if checkpoint_freq > 0 or self.checkpoint is not None:  # on resume, the saved frequency is restored
                folder = os.path.join(self.save_path, CHECKPOINT_FOLDER)
                self.callbacks.insert(0, ResumableCheckpointCallback(max(checkpoint_freq, 1), folder, verbose=self.verbose))

        def setup_experiment(self) -> tuple[BaseAlgorithm, dict[str, Any]] | None:
            results = super().setup_experiment()
            if results is None or self.checkpoint is None:
                return results
            fresh, saved_hyperparams = results
            model = load_checkpoint(type(fresh), self.checkpoint, env=fresh.get_env(), device=self.device)
            return model, saved_hyperparams

        def learn(self, model: BaseAlgorithm) -> None:
            super().learn(model if self.checkpoint is None else _Resuming(model))  # type: ignore[arg-type]

    return ResumableExperimentManager


class _Resuming:
    """The model as the zoo's ``learn`` sees it: its ``learn(n_timesteps, ...)`` continues the checkpointed run."""

    def __init__(self, model: BaseAlgorithm) -> None:
        self._model = model

    def learn(self, total_timesteps: int, **kwargs: Any) -> BaseAlgorithm:
        return resume_learning(self._model, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._model, name)
