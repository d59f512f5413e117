"""
Runs that are SIGKILLed at random moments and resumed from their checkpoints end exactly as uninterrupted runs:
in Python (tests/resume_run.py), through ``sb3-tedqn train --resume`` and through a ``sb3-tedqn compare`` grid.
Controls: the same check fails when a piece of the checkpointed state is left out.
"""

import glob
import os
import pickle
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_tedqn.checkpoint import list_checkpoints

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def _start(args: list[str], log: Path) -> subprocess.Popen:
    with open(log, "a") as handle:
        return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=ENV, stdout=handle, stderr=subprocess.STDOUT)


def _newest_step(pattern: str) -> int:
    steps = [step for folder in glob.glob(pattern) for step, _ in list_checkpoints(folder)]
    return max(steps, default=-1)


def _kill_after_a_new_checkpoint(process: subprocess.Popen, pattern: str, rng: random.Random, timeout=120) -> bool:
    """Wait for a checkpoint newer than the ones there now, then SIGKILL at a random moment after it.
    False: the process ended first."""
    before, deadline = _newest_step(pattern), time.time() + timeout
    while _newest_step(pattern) <= before:
        if process.poll() is not None:
            return False
        assert time.time() < deadline, "no checkpoint was written"
        time.sleep(0.05)
    time.sleep(rng.uniform(0.0, 1.0))
    process.send_signal(signal.SIGKILL)
    process.wait()
    return process.returncode == -signal.SIGKILL


def _policy(path: Path) -> dict[str, th.Tensor]:
    _, params, _ = load_from_zip_file(str(path))
    return params["policy"]


def _different_tensors(a: Path, b: Path) -> list[str]:
    first, second = _policy(a), _policy(b)
    assert first.keys() == second.keys()
    return [name for name in first if not th.equal(first[name], second[name])]


def _monitor_rows(path: Path) -> list[str]:  # the wall-clock column aside
    return [line.rsplit(",", 1)[0] for line in path.read_text().splitlines()[2:]]


def _same_evaluations(a: Path, b: Path) -> bool:
    first, second = np.load(a), np.load(b)
    return first.files == second.files and all(np.array_equal(first[key], second[key]) for key in first.files)


# Python API
def _python_run(mode: str, folder: Path) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    return _start(["-m", "tests.resume_run", mode, str(folder)], folder / "log.txt")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("uninterrupted")
    assert _python_run("full", folder).wait() == 0, (folder / "log.txt").read_text()
    return folder


def test_a_run_killed_three_times_ends_as_the_uninterrupted_run(uninterrupted, tmp_path):
    rng = random.Random(2026)
    pattern = str(tmp_path / "checkpoints")
    process, kills = _python_run("run", tmp_path), 0
    while kills < 3 and _kill_after_a_new_checkpoint(process, pattern, rng):
        kills += 1
        process = _python_run("resume", tmp_path)
    assert process.wait() == 0, (tmp_path / "log.txt").read_text()
    assert kills == 3, "the run ended before it could be killed three times: make it longer"
    assert _different_tensors(uninterrupted / "final.zip", tmp_path / "final.zip") == []
    assert _same_evaluations(uninterrupted / "evaluations.npz", tmp_path / "evaluations.npz")
    assert _same_evaluations(uninterrupted / "q_diagnostic.npz", tmp_path / "q_diagnostic.npz")
    for monitor in ("0.monitor.csv", "1.monitor.csv"):  # continued, with no row twice
        assert _monitor_rows(tmp_path / monitor) == _monitor_rows(uninterrupted / monitor)
    assert len(list_checkpoints(pattern)) <= 2  # pruned to the newest two


def _killed_once(folder: Path, rng: random.Random) -> Path:
    """A run killed after a checkpoint; returns its newest checkpoint's state.pkl."""
    assert _kill_after_a_new_checkpoint(_python_run("run", folder), str(folder / "checkpoints"), rng)
    return Path(list_checkpoints(str(folder / "checkpoints"))[-1][1]) / "state.pkl"


def _edit_state(path: Path, edit) -> None:
    state = pickle.loads(path.read_bytes())
    edit(state)
    path.write_bytes(pickle.dumps(state))


def test_control_the_check_fails_without_the_eval_envs_state(uninterrupted, tmp_path):
    state_file = _killed_once(tmp_path, random.Random(1))

    def drop_eval_env(state):
        (eval_state,) = [entry for name, entry in state["callbacks"] if name == "EvalCallback"]
        del eval_state["eval_env"]  # its episodes then start from the fresh env's RNG

    _edit_state(state_file, drop_eval_env)
    assert _python_run("resume", tmp_path).wait() == 0
    assert not _same_evaluations(uninterrupted / "evaluations.npz", tmp_path / "evaluations.npz")


def test_control_the_check_fails_without_the_training_envs_state(uninterrupted, tmp_path):
    state_file = _killed_once(tmp_path, random.Random(2))
    _edit_state(state_file, lambda state: state.update(env=None))  # the resumed run starts from reset envs
    assert _python_run("resume", tmp_path).wait() == 0
    assert _different_tensors(uninterrupted / "final.zip", tmp_path / "final.zip") != []


def test_resume_refuses_other_callbacks(tmp_path):
    from stable_baselines3.common.callbacks import CheckpointCallback

    from tests.resume_run import make_run

    model, callbacks = make_run(str(tmp_path), "dqn", resume=False)
    model.learn(1_000, callback=callbacks)
    resumed, callbacks = make_run(str(tmp_path), "dqn", resume=True)
    with pytest.raises(ValueError, match="not those of the checkpointed run"):
        resumed.resume(callback=[*callbacks, CheckpointCallback(100, str(tmp_path / "sb3"))])


# The zoo path
ZOO_ARGS = ["-m", "sb3_tedqn", "train", "--algo", "tedqn", "--env", "CartPole-v1", "--seed", "0", "-n", "5000",
            "--eval-freq", "500", "--eval-episodes", "3", "--num-threads", "1", "--n-eval-envs", "1",
            "--checkpoint-freq", "500"]  # fmt: skip


def _zoo(folder: Path, *extra: str) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    return _start([*ZOO_ARGS, "-f", str(folder / "logs"), "-tb", str(folder / "tb"), *extra], folder / "log.txt")


def test_zoo_train_resume_continues_the_killed_run_into_its_folder(tmp_path):
    assert _zoo(tmp_path / "full").wait() == 0, (tmp_path / "full" / "log.txt").read_text()
    killed = tmp_path / "killed"
    pattern = str(killed / "logs" / "tedqn" / "CartPole-v1_*" / "checkpoints")
    process, kills, rng = _zoo(killed), 0, random.Random(7)
    while kills < 2 and _kill_after_a_new_checkpoint(process, pattern, rng):
        kills += 1
        process = _zoo(killed, "--resume")
    assert process.wait() == 0, (killed / "log.txt").read_text()
    assert kills == 2
    log = (killed / "log.txt").read_text()
    assert "Resuming" in log and "CartPole-v1_1 from" in log
    assert sorted(os.listdir(killed / "logs" / "tedqn")) == ["CartPole-v1_1"]  # the same folder, no new run
    full, run = tmp_path / "full" / "logs" / "tedqn" / "CartPole-v1_1", killed / "logs" / "tedqn" / "CartPole-v1_1"
    assert _different_tensors(full / "CartPole-v1.zip", run / "CartPole-v1.zip") == []
    assert _same_evaluations(full / "evaluations.npz", run / "evaluations.npz")
    assert len(np.load(run / "evaluations.npz")["timesteps"]) == 10  # every evaluation, before and after the kills
    assert _monitor_rows(run / "0.monitor.csv") == _monitor_rows(full / "0.monitor.csv")
    # tensorboard: one run folder, continued; what the killed processes wrote after their checkpoint is purged
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (tb_run,) = glob.glob(str(killed / "tb" / "CartPole-v1" / "*"))
    events = EventAccumulator(tb_run)
    events.Reload()
    steps = [event.step for event in events.Scalars("rollout/exploration_rate")]
    assert steps == sorted(set(steps)) and steps[-1] >= 4_500


def test_zoo_resume_with_nothing_to_resume_fails(tmp_path):
    process = _zoo(tmp_path, "--resume")
    assert process.wait() != 0
    assert "Nothing to resume" in (tmp_path / "log.txt").read_text()


# A grid
GRID_ARGS = ["-m", "sb3_tedqn", "compare", "--env", "CartPole-v1", "--algos", "tedqn", "dqn", "--seeds", "1",
             "-n", "5000", "--eval-freq", "500", "--checkpoint-freq", "500", "--workers", "2"]  # fmt: skip


def test_a_killed_grid_resumes_its_unfinished_runs_from_their_checkpoints(tmp_path):
    assert _start([*GRID_ARGS, "--out", str(tmp_path / "full")], tmp_path / "full.txt").wait() == 0
    out = tmp_path / "killed"
    grid = _start([*GRID_ARGS, "--out", str(out)], tmp_path / "killed.txt")
    assert _kill_after_a_new_checkpoint(grid, str(out / "runs" / "*" / "seed0" / "logs" / "*" / "*" / "checkpoints"),
                                        random.Random(3))  # fmt: skip
    time.sleep(1.0)  # the training processes die with the grid
    assert _start([*GRID_ARGS, "--out", str(out)], tmp_path / "killed.txt").wait() == 0
    statuses = [__import__("json").loads(p.read_text()) for p in sorted(out.glob("runs/*/seed0/status.json"))]
    assert all(status["state"] == "done" for status in statuses) and len(statuses) == 2
    assert any("resumed_from" in status for status in statuses), (tmp_path / "killed.txt").read_text()
    for algo in ("tedqn", "dqn"):
        full, run = (tmp_path / "full" / "runs" / algo / "seed0"), (out / "runs" / algo / "seed0")
        model = f"logs/{algo}/CartPole-v1_1/CartPole-v1.zip"
        assert _different_tensors(full / model, run / model) == []
        assert (full / "result.json").read_text() == (run / "result.json").read_text()
        assert not list(run.glob("logs/*/*/checkpoints"))  # a finished run's checkpoints are deleted
