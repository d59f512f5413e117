"""
Checkpoints that resume bit for bit, taken during ``learn()`` or between two calls.

SB3's ``model.save`` keeps the networks, the optimizer and the counters, but not the replay buffer, the RNG
states, the env nor the callbacks, so a resumed run drifts from an uninterrupted one. A checkpoint is a folder:

    model.zip           model.save(...): networks, ensemble, optimizer, counters, the run's total budget
    replay_buffer.pkl   model.save_replay_buffer(...)
    state.pkl           the RNG states (numpy, Python, torch, the action space's), the training env's state
                        (every sub-env mid-episode, the VecEnv wrappers, the monitor file written so far), the
                        callbacks' state (EvalCallback's evaluations and best score, its eval env, ...) and the
                        tensorboard folder of the run

    manifest.json       written last: the size and SHA-256 of each file above

It is written into a temporary folder and renamed into place, so a kill during the write leaves the previous
checkpoint whole. Loading verifies the manifest: a damaged or incomplete newest checkpoint (a truncated copy, a
bit flipped on disk, a missing file) is reported by a warning that names the file, and the newest valid one is
loaded instead; if none is valid, :class:`CheckpointError` is raised and nothing is deleted. A checkpoint is
never written while a parameter of the model is not finite, and a write that fails (a full disk: ENOSPC, EIO)
removes its temporary folder and leaves the previous checkpoint in place; during ``learn()`` the run then goes
on, with a warning, and tries again at the next checkpoint.

Taken by :class:`ResumableCheckpointCallback` at the start of a rollout, after the previous rollout's gradient
steps, the one point of SB3's loop where nothing is half done: :func:`resume_learning`
continues from there to the original budget, so every schedule (ε, learning rate) continues as it would have.

Restoring the env needs a ``DummyVecEnv`` or a ``SubprocVecEnv`` whose sub-envs can be pickled (a
``SubprocVecEnv``'s are pickled in their worker processes, through SB3's ``set_attr`` / ``env_method``); an env
holding C handles is reset instead, with a warning: the run continues, but not bit for bit. An env that pickles
as a new one through gymnasium's ``EzPickle`` (Box2D, MuJoCo: the constructor's arguments only) is restored by
replaying its episode: its resets (the RNG state before each, their arguments) and the actions since are
recorded, and a restore resets a new env the same way and steps it through them. :class:`ResumableCheckpointCallback`
starts the recording when training starts (the episodes that ``learn()``'s seeded reset began included; an eval
env's from its first reset); a checkpoint written without it starts it. Each write checks that the replay ends
where the live env is (its RNG state and last observation); where it does not, or where the episode began
before the recording, the env is reset on resume with a warning.

One module per concern: ``manifest`` (the files, their manifest, finding the newest whole checkpoint), ``rng``,
``episodes`` (recording and replaying EzPickle envs' episodes), ``sub_env`` and ``workers`` (one sub-env's state,
in-process or in a ``SubprocVecEnv`` worker), ``env_state`` (the VecEnv), ``callback_state``, ``save_load``
(writing, loading, resuming) and ``callback`` (``ResumableCheckpointCallback``). Every public name is importable
from ``sb3_tedqn.checkpoint`` itself.
"""

from sb3_tedqn.checkpoint.callback import ResumableCheckpointCallback
from sb3_tedqn.checkpoint.callback_state import callback_states, flatten_callbacks, restore_callback_states
from sb3_tedqn.checkpoint.env_state import restore_vec_env_state, start_recording, vec_env_state
from sb3_tedqn.checkpoint.manifest import (
    CHECKPOINT_FILES,
    CHECKPOINT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    CheckpointError,
    latest_checkpoint,
    list_checkpoints,
    verify_checkpoint,
    write_manifest,
)
from sb3_tedqn.checkpoint.save_load import (
    NonFiniteParametersError,
    load_checkpoint,
    non_finite_parameters,
    resume_learning,
    save_checkpoint,
)

# Checkpoints written before this module became a package pickled these classes (set on recorded envs) under
# ``sb3_tedqn.checkpoint``: they load through these names.
from sb3_tedqn.checkpoint.episodes import _EpisodeRecorder  # noqa: F401
from sb3_tedqn.checkpoint.workers import _InWorker  # noqa: F401

__all__ = [
    "CHECKPOINT_FILES",
    "CHECKPOINT_NAME",
    "FORMAT_VERSION",
    "MANIFEST",
    "CheckpointError",
    "NonFiniteParametersError",
    "ResumableCheckpointCallback",
    "callback_states",
    "flatten_callbacks",
    "latest_checkpoint",
    "list_checkpoints",
    "load_checkpoint",
    "non_finite_parameters",
    "restore_callback_states",
    "restore_vec_env_state",
    "resume_learning",
    "save_checkpoint",
    "start_recording",
    "vec_env_state",
    "verify_checkpoint",
    "write_manifest",
]
