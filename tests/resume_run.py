"""
A run that a test kills and resumes: ``python -m tests.resume_run MODE FOLDER [ALGO]``.

MODE ``full``: the whole run, never interrupted. ``run``: the same run, checkpointing every CHECKPOINT_FREQ
steps into FOLDER/checkpoints. ``resume``: continue FOLDER's newest checkpoint to the end. Every mode ends by
saving FOLDER/final.zip; the evaluations are in FOLDER/evaluations.npz, the episodes in FOLDER/train.monitor.csv.
The default linear ε schedule and a linear learning-rate schedule, an EvalCallback with its own env and the
Q-diagnostic callback: the state a resume has to bring back.
"""

import os
import sys

import torch as th
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule

from sb3_tedqn import ALGOS
from sb3_tedqn.callbacks import QDiagnosticCallback
from sb3_tedqn.checkpoint import ResumableCheckpointCallback

TOTAL_TIMESTEPS = 8_000
CHECKPOINT_FREQ = 400


def make_run(folder: str, algo: str, resume: bool):
    th.set_num_threads(1)
    env = make_vec_env("CartPole-v1", n_envs=2, seed=0, monitor_dir=folder, monitor_kwargs={"override_existing": True})
    eval_env = make_vec_env("CartPole-v1", n_envs=1, seed=100)
    callbacks = [
        ResumableCheckpointCallback(CHECKPOINT_FREQ, os.path.join(folder, "checkpoints")),
        EvalCallback(eval_env, eval_freq=250, n_eval_episodes=3, log_path=folder, verbose=0),
        QDiagnosticCallback(eval_freq=500, n_heldout_states=64, n_eval_episodes=1, log_path=folder),
    ]
    cls = ALGOS[algo]
    if resume:
        model = cls.load_checkpoint(os.path.join(folder, "checkpoints"), env=env)
        return model, callbacks
    kwargs = dict(n_targets=3) if algo == "tedqn" else {}
    model = cls(
        "MlpPolicy", env, learning_rate=LinearSchedule(1e-3, 1e-4, 1.0), learning_starts=200, buffer_size=5_000,
        batch_size=32, train_freq=4, target_update_interval=100, exploration_fraction=0.5,
        policy_kwargs=dict(net_arch=[32, 32]), seed=0, tensorboard_log=os.path.join(folder, "tb"), **kwargs,
    )  # fmt: skip
    return model, callbacks


def main() -> None:
    mode, folder = sys.argv[1], sys.argv[2]
    algo = sys.argv[3] if len(sys.argv) > 3 else "tedqn"
    model, callbacks = make_run(folder, algo, resume=mode == "resume")
    if mode == "full":
        model.learn(TOTAL_TIMESTEPS, callback=callbacks[1:])
    elif mode == "run":
        model.learn(TOTAL_TIMESTEPS, callback=callbacks)
    else:
        model.resume(callback=callbacks)
    model.save(os.path.join(folder, "final.zip"))


if __name__ == "__main__":
    main()
