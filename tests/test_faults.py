"""
Faults that must not destroy a run: damaged checkpoints, a NaN from the env or in training, a failed write.

Each fault is checked with a control that shows it is real: the damaged file does break (or silently corrupt)
a load that skips the manifest; the NaN does spread into the parameters with the guard off.
"""

import errno
import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_tedqn import DQN, TEDQN, ResumableCheckpointCallback
from sb3_tedqn import checkpoint as ckpt
from sb3_tedqn.checkpoint import callback as ckpt_callback
from sb3_tedqn.checkpoint import save_load as ckpt_save
from sb3_tedqn.checkpoint import CheckpointError, latest_checkpoint, list_checkpoints, verify_checkpoint
from sb3_tedqn.tedqn import NonFiniteError

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(learning_starts=100, target_update_interval=100, buffer_size=5_000, seed=0,
             policy_kwargs=dict(net_arch=[32]))  # fmt: skip


class Poisoned(gym.Wrapper):
    """CartPole that returns a NaN reward (or observation) once, at env step ``at``."""

    def __init__(self, env: gym.Env, at: int, what: str = "reward") -> None:
        super().__init__(env)
        self.at, self.what, self.t = at, what, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t == self.at:
            if self.what == "reward":
                reward = float("nan")
            else:
                obs = np.full_like(obs, np.inf)
        return obs, reward, terminated, truncated, info


def finite(model) -> bool:
    return all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


def checkpointed_run(folder: Path, steps: int = 700, every: int = 200, keep: int = 3) -> None:
    model = TEDQN("MlpPolicy", "CartPole-v1", **SMALL)
    model.learn(steps, callback=ResumableCheckpointCallback(every, str(folder), keep=keep))


@pytest.fixture(scope="module")
def three_checkpoints(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("ckpts")
    checkpointed_run(folder)
    assert [step for step, _ in list_checkpoints(str(folder))] == [200, 400, 600]
    return folder


@pytest.fixture
def checkpoints(three_checkpoints, tmp_path) -> Path:
    """A fresh copy of the three checkpoints, to damage."""
    import shutil

    copy = tmp_path / "ckpts"
    shutil.copytree(three_checkpoints, copy)
    return copy


def newest(folder: Path) -> Path:
    return Path(list_checkpoints(str(folder))[-1][1])


# --- verified checkpoints ------------------------------------------------------------------------------------------


def test_whole_checkpoints_verify_and_carry_a_manifest(three_checkpoints):
    for _, folder in list_checkpoints(str(three_checkpoints)):
        assert (Path(folder) / "manifest.json").exists()
        assert verify_checkpoint(folder) is None


def test_truncated_newest_falls_back_to_the_previous(checkpoints):
    buffer = newest(checkpoints) / "replay_buffer.pkl"
    buffer.write_bytes(buffer.read_bytes()[:1000])
    # control: loading the damaged checkpoint without the manifest fails
    with pytest.raises((pickle.UnpicklingError, EOFError, ValueError)):
        with open(buffer, "rb") as file:
            pickle.load(file)
    with pytest.warns(UserWarning, match=r"replay_buffer\.pkl has 1000 bytes"):
        model = TEDQN.load_checkpoint(str(checkpoints))
    assert model.num_timesteps == 400
    assert buffer.exists()  # nothing deleted


def test_bit_flip_is_caught_where_unpickling_would_not_notice(checkpoints):
    buffer = newest(checkpoints) / "replay_buffer.pkl"
    original = pickle.loads(buffer.read_bytes())
    data = bytearray(buffer.read_bytes())
    data[len(data) // 2] ^= 0x10  # inside the stored observations
    buffer.write_bytes(bytes(data))
    # control: without the manifest the damage loads silently, as different data
    damaged = pickle.loads(bytes(data))
    assert not np.array_equal(damaged.observations, original.observations) or not np.array_equal(
        damaged.next_observations, original.next_observations
    )
    assert "does not match its checksum" in verify_checkpoint(str(newest(checkpoints)))
    with pytest.warns(UserWarning, match="does not match its checksum"):
        assert latest_checkpoint(str(checkpoints)).endswith("checkpoint_400_steps")


def test_missing_file_falls_back(checkpoints):
    (newest(checkpoints) / "model.zip").unlink()
    with pytest.warns(UserWarning, match=r"model\.zip is missing"):
        assert TEDQN.load_checkpoint(str(checkpoints)).num_timesteps == 400


def test_missing_manifest_is_an_incomplete_checkpoint(checkpoints):
    (newest(checkpoints) / "manifest.json").unlink()
    with pytest.warns(UserWarning, match="incomplete"):
        assert latest_checkpoint(str(checkpoints)).endswith("checkpoint_400_steps")


def test_none_valid_stops_and_deletes_nothing(checkpoints):
    for _, folder in list_checkpoints(str(checkpoints)):
        (Path(folder) / "state.pkl").write_bytes(b"")
    before = sorted(p.relative_to(checkpoints) for p in checkpoints.rglob("*"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(CheckpointError, match="No valid checkpoint"):
            TEDQN.load_checkpoint(str(checkpoints))
    assert sorted(p.relative_to(checkpoints) for p in checkpoints.rglob("*")) == before


def test_checkpoints_without_a_manifest_from_earlier_versions_still_load(checkpoints):
    """Format 2 (before manifests): nothing to verify against; it loads as before."""
    folder = newest(checkpoints)
    (folder / "manifest.json").unlink()
    state = pickle.loads((folder / "state.pkl").read_bytes())
    state["version"] = 2
    (folder / "state.pkl").write_bytes(pickle.dumps(state))
    assert verify_checkpoint(str(folder)) is None


def test_grid_run_with_damaged_checkpoints(checkpoints, tmp_path):
    """A grid run resumes from the newest valid checkpoint; with none valid it fails, deleting nothing."""
    from sb3_tedqn.compare.grid import GridSpec, RunSpec, execute_run, run_checkpoint

    run_folder = tmp_path / "runs" / "tedqn" / "seed0"
    target = run_folder / "logs" / "tedqn" / "CartPole-v1_1" / "checkpoints"
    target.parent.mkdir(parents=True)
    checkpoints.rename(target)
    (newest(target) / "replay_buffer.pkl").write_bytes(b"cut")
    with pytest.warns(UserWarning, match="replay_buffer"):
        assert run_checkpoint(run_folder).name == "checkpoint_400_steps"
    for _, folder in list_checkpoints(str(target)):
        (Path(folder) / "replay_buffer.pkl").write_bytes(b"cut")
    before = sorted(run_folder.rglob("*"))
    grid = GridSpec(env="CartPole-v1", algos=("tedqn",), seeds=(0,), n_timesteps=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status = execute_run(RunSpec(grid, "tedqn", 0, str(run_folder)))
    assert status["state"] == "failed" and "No valid checkpoint" in status["reason"]
    assert sorted(p for p in run_folder.rglob("*") if p.name != "status.json") == before


def zoo_train(folder: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "sb3_tedqn", "train", "--algo", "tedqn", "--env", "CartPole-v1", "-f", str(folder),
               "--seed", "0", "--eval-freq", "-1", "--log-interval", "-1", *extra]  # fmt: skip
    return subprocess.run(command, capture_output=True, text=True, timeout=600, env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.slow  # two zoo runs: minutes (the in-process tests above damage checkpoints the same ways, in CI)
def test_zoo_resume_skips_a_damaged_checkpoint_and_stops_cleanly_when_none_is_valid(tmp_path):
    done = zoo_train(tmp_path, "-n", "3000", "--checkpoint-freq", "1000", "-params", "learning_starts:500")
    assert done.returncode == 0, done.stderr[-2000:]
    run = tmp_path / "tedqn" / "CartPole-v1_1"
    (run / "CartPole-v1.zip").unlink()  # as if killed before the end: an unfinished run with two checkpoints
    (newest(run / "checkpoints") / "replay_buffer.pkl").write_bytes(b"cut")
    resumed = zoo_train(tmp_path, "-n", "3000", "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "replay_buffer.pkl has 3 bytes" in resumed.stderr and "checkpoint_1000_steps" in resumed.stdout
    assert (run / "CartPole-v1.zip").exists()

    (run / "CartPole-v1.zip").unlink()
    for _, folder in list_checkpoints(str(run / "checkpoints")):
        (Path(folder) / "model.zip").write_bytes(b"cut")
    before = sorted(run.rglob("*"))
    failed = zoo_train(tmp_path, "-n", "3000", "--resume")
    assert failed.returncode != 0
    assert "Traceback" not in failed.stderr
    errors = [line for line in failed.stderr.splitlines() if line.startswith("error:")]
    assert errors and errors[0].startswith("error: No valid checkpoint")
    assert sorted(run.rglob("*")) == before


# --- the non-finite guard ------------------------------------------------------------------------------------------


def test_nan_reward_stops_training_before_it_spreads(tmp_path):
    model = TEDQN("MlpPolicy", Poisoned(gym.make("CartPole-v1"), at=800), **SMALL)
    with pytest.raises(NonFiniteError, match=r"non-finite reward \(nan\).*env step 800"):
        model.learn(3000, callback=ResumableCheckpointCallback(200, str(tmp_path), keep=2))
    assert finite(model)
    assert not np.isnan(model.replay_buffer.rewards).any()  # not stored
    resumed = TEDQN.load_checkpoint(str(tmp_path))  # the last good checkpoint survives, and loads
    assert resumed.num_timesteps == 600 and finite(resumed)


def test_control_without_the_guard_the_nan_spreads_but_no_nan_checkpoint_is_written(tmp_path):
    """Control (SB3's behaviour, check_finite=False): the same NaN ends with NaN parameters; the checkpoint
    callback still refuses to write them, so the good checkpoints are not pruned."""
    model = TEDQN("MlpPolicy", Poisoned(gym.make("CartPole-v1"), at=800), check_finite=False, **SMALL)
    with pytest.warns(UserWarning, match="parameters are not finite"):
        model.learn(3000, callback=ResumableCheckpointCallback(200, str(tmp_path), keep=2))
    assert not finite(model)
    kept = list_checkpoints(str(tmp_path))
    assert kept and all(finite(TEDQN.load(Path(folder) / "model.zip")) for _, folder in kept)
    assert kept[-1][0] <= 1000


def test_infinite_observation_is_named():
    model = DQN("MlpPolicy", Poisoned(gym.make("CartPole-v1"), at=300, what="obs"), **SMALL)
    with pytest.raises(NonFiniteError, match="observation holding a NaN or infinity, at env step 300"):
        model.learn(1000)


def test_non_finite_target_is_named():
    model = DQN("MlpPolicy", "CartPole-v1", **SMALL)  # K = 1: the target network is the one snapshot
    with th.no_grad():
        next(model.q_net_target.parameters()).fill_(float("inf"))  # a corrupted target network
    before = [p.clone() for p in model.q_net.parameters()]
    with pytest.raises(NonFiniteError, match=r"first non-finite: a target snapshot's Q-value at s'.*gradient step 1 "):
        model.learn(300)
    # the online network was not updated by the step that met it
    assert all(th.equal(a, b) for a, b in zip(before, model.q_net.parameters(), strict=True))


def test_check_finite_must_be_a_bool():
    with pytest.raises(ValueError, match="check_finite"):
        TEDQN("MlpPolicy", "CartPole-v1", check_finite="yes")


# --- a failed checkpoint write (a full disk) -----------------------------------------------------------------------

WRITE_STEPS = ["model.zip", "replay_buffer.pkl", "state.pkl", "manifest", "rename"]


@pytest.mark.parametrize("step", WRITE_STEPS)
def test_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch, step):
    model = TEDQN("MlpPolicy", "CartPole-v1", **SMALL)
    model.learn(300)
    path = tmp_path / "checkpoint_300_steps"
    ckpt.save_checkpoint(model, str(path))
    model.learn(200, reset_num_timesteps=False)

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    if step == "model.zip":
        monkeypatch.setattr(model, "save", no_space)
    elif step == "replay_buffer.pkl":
        monkeypatch.setattr(model, "save_replay_buffer", no_space)
    elif step == "state.pkl":
        monkeypatch.setattr(ckpt_save.pickle, "dump", no_space)
    elif step == "manifest":
        monkeypatch.setattr(ckpt_save, "write_manifest", no_space)
    else:
        real = os.replace

        def replace(src, dst):
            if ".checkpoint-" in str(src):
                no_space()
            real(src, dst)

        monkeypatch.setattr(ckpt_save.os, "replace", replace)
    with pytest.raises(OSError, match="No space"):
        ckpt.save_checkpoint(model, str(path))  # the same folder: the older checkpoint must survive the failure
    monkeypatch.undo()
    assert not list(tmp_path.glob(".checkpoint-*")) and not list(tmp_path.glob("*.old"))
    assert verify_checkpoint(str(path)) is None
    assert TEDQN.load_checkpoint(str(path)).num_timesteps == 300


def test_run_goes_on_with_a_warning_when_a_checkpoint_cannot_be_written(tmp_path, monkeypatch):
    real = ckpt.save_checkpoint
    calls = []

    def full_disk_once(model, path, callback=None):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(model, path, callback)

    monkeypatch.setattr(ckpt_callback, "save_checkpoint", full_disk_once)
    model = TEDQN("MlpPolicy", "CartPole-v1", **SMALL)
    with pytest.warns(UserWarning, match="Checkpoint at 400 steps not written"):
        model.learn(700, callback=ResumableCheckpointCallback(200, str(tmp_path), keep=3))
    assert model.num_timesteps == 700
    assert [step for step, _ in list_checkpoints(str(tmp_path))] == [200, 600]
    assert not list(tmp_path.glob(".checkpoint-*"))
