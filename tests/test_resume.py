"""
Runs that are SIGKILLed at random moments and resumed from their checkpoints end exactly as uninterrupted runs:
in Python (tests/resume_run.py), through ``sb3-tedqn train --resume`` and through a ``sb3-tedqn compare`` grid.
Controls: the same check fails when a piece of the checkpointed state is left out.
"""

import glob
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_tedqn.checkpoint import list_checkpoints, write_manifest

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def _start(args: list[str], log: Path) -> subprocess.Popen:
    with open(log, "a") as handle:
        return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=ENV, stdout=handle, stderr=subprocess.STDOUT)


def _newest_step(pattern: str) -> int:
    steps = [step for folder in glob.glob(pattern) for step, _ in list_checkpoints(folder)]
    return max(steps, default=-1)


def _kill_after_a_new_checkpoint(
    process: subprocess.Popen, pattern: str, rng: random.Random, timeout: float = 120, min_step: int = 0
) -> bool:
    """Wait for a checkpoint newer than the ones there now (and at ``min_step`` or later), then SIGKILL at a
    random moment after it. False: the process ended first."""
    before, deadline = _newest_step(pattern), time.time() + timeout
    while _newest_step(pattern) <= before or _newest_step(pattern) < min_step:
        if process.poll() is not None:
            return False
        assert time.time() < deadline, "no checkpoint was written"
        time.sleep(0.05)
    time.sleep(rng.uniform(0.0, 0.3))  # short: a fast machine must not finish the run before the kill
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


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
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
    """A run killed after a checkpoint taken after the first evaluations; returns that checkpoint's state.pkl."""
    assert _kill_after_a_new_checkpoint(_python_run("run", folder), str(folder / "checkpoints"), rng, min_step=1_600)
    return Path(list_checkpoints(str(folder / "checkpoints"))[-1][1]) / "state.pkl"


def _edit_state(path: Path, edit) -> None:
    """Change a checkpoint's state.pkl as if it had been written so (its manifest written again to match)."""
    state = pickle.loads(path.read_bytes())
    edit(state)
    path.write_bytes(pickle.dumps(state))
    write_manifest(str(path.parent))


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


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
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
    assert steps == sorted(set(steps)) and steps[-1] >= 2_500  # continued past the kills


@pytest.mark.slow  # two zoo runs of 2 subprocess envs: minutes (the in-process subproc resume tests below run in CI)
def test_zoo_subproc_run_resumes_bit_for_bit(tmp_path):
    """``--vec-env subproc`` with 2 envs: a run resumed from its last checkpoint (the final model deleted, as if
    killed after it) ends as the uninterrupted run, monitor files included."""
    subproc = ("--vec-env", "subproc", "-params", "n_envs:2", "learning_starts:500")
    assert _zoo(tmp_path / "full", *subproc).wait() == 0, (tmp_path / "full" / "log.txt").read_text()
    assert _zoo(tmp_path / "run", *subproc, "--checkpoint-freq", "1000").wait() == 0
    run, full = tmp_path / "run" / "logs" / "tedqn" / "CartPole-v1_1", tmp_path / "full" / "logs" / "tedqn" / "CartPole-v1_1"
    assert list_checkpoints(str(run / "checkpoints"))
    (run / "CartPole-v1.zip").unlink()
    assert _zoo(tmp_path / "run", *subproc, "--resume").wait() == 0, (tmp_path / "run" / "log.txt").read_text()
    log = (tmp_path / "run" / "log.txt").read_text()
    assert "Resuming" in log and "not restored" not in log
    assert _different_tensors(full / "CartPole-v1.zip", run / "CartPole-v1.zip") == []
    assert _same_evaluations(full / "evaluations.npz", run / "evaluations.npz")
    for monitor in ("0.monitor.csv", "1.monitor.csv"):
        assert _monitor_rows(run / monitor) == _monitor_rows(full / monitor), monitor


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_zoo_resume_of_a_run_killed_before_its_first_checkpoint_starts_over(tmp_path):
    process = _zoo(tmp_path)
    run = tmp_path / "logs" / "tedqn" / "CartPole-v1_1"
    deadline = time.time() + 120
    while not run.exists():
        assert process.poll() is None and time.time() < deadline, (tmp_path / "log.txt").read_text()
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not list(run.glob("checkpoints/*_steps"))
    assert _zoo(tmp_path, "--resume").wait() == 0, (tmp_path / "log.txt").read_text()
    assert "the run starts over" in (tmp_path / "log.txt").read_text()
    assert sorted(os.listdir(tmp_path / "logs" / "tedqn")) == ["CartPole-v1_1"] and (run / "CartPole-v1.zip").exists()


def test_zoo_resume_with_nothing_to_resume_fails(tmp_path):
    process = _zoo(tmp_path, "--resume")
    assert process.wait() != 0
    assert "Nothing to resume" in (tmp_path / "log.txt").read_text()


# A grid
GRID_ARGS = ["-m", "sb3_tedqn", "compare", "--env", "CartPole-v1", "--algos", "tedqn", "dqn", "--seeds", "1",
             "-n", "5000", "--eval-freq", "500", "--checkpoint-freq", "500", "--workers", "2"]  # fmt: skip


@pytest.mark.slow  # four 5,000-step runs: minutes (test_compare's interrupted-grid tests resume a grid in CI)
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
    assert "(resuming from checkpoint_" in (tmp_path / "killed.txt").read_text()  # the grid's progress says so
    for algo in ("tedqn", "dqn"):
        full, run = (tmp_path / "full" / "runs" / algo / "seed0"), (out / "runs" / algo / "seed0")
        model = f"logs/{algo}/CartPole-v1_1/CartPole-v1.zip"
        assert _different_tensors(full / model, run / model) == []
        assert (full / "result.json").read_text() == (run / "result.json").read_text()
        assert not list(run.glob("logs/*/*/checkpoints"))  # a finished run's checkpoints are deleted


@pytest.mark.xdist_group("ray")  # one local Ray instance at a time: a second ray.init may join the first
@pytest.mark.slow  # minutes (test_compare's Ray backend test runs a Ray grid in CI)
def test_ray_retries_a_run_whose_worker_died_and_the_retry_resumes(tmp_path):
    """The Ray worker that runs a grid task is SIGKILLed (a preempted node): Ray retries the task, and the retry
    resumes the run from its checkpoint, ending as the same run on the local backend."""
    import threading

    import psutil
    import ray

    from sb3_tedqn.compare.grid import GridSpec, ray_executor, run_grid

    grid = GridSpec(env="CartPole-v1", algos=("tedqn",), seeds=(0,), n_timesteps=5_000, eval_freq=500,
                    q_eval_freq=500, checkpoint_freq=500)  # fmt: skip
    run_grid(grid, tmp_path / "local", workers=1, interval=1e9)
    killed: list[int] = []

    def kill_the_worker() -> None:
        pattern = str(tmp_path / "ray" / "runs" / "tedqn" / "seed0" / "logs" / "*" / "*" / "checkpoints")
        deadline = time.time() + 300
        while _newest_step(pattern) < 0 and time.time() < deadline:
            time.sleep(0.05)
        for process in psutil.process_iter(["cmdline"]):
            if "train" in (process.info["cmdline"] or []) and str(tmp_path / "ray") in " ".join(process.info["cmdline"]):
                worker = process.parent()
                killed.append(worker.pid)
                worker.send_signal(signal.SIGKILL)
                return

    killer = threading.Thread(target=kill_the_worker)
    killer.start()
    try:
        statuses = run_grid(grid, tmp_path / "ray", workers=1, executor=ray_executor(None), interval=1e9)
    finally:
        killer.join()
        ray.shutdown()
    assert killed, "no training process was found to kill"
    assert statuses[0]["state"] == "done" and "resumed_from" in statuses[0], statuses
    model = "runs/tedqn/seed0/logs/tedqn/CartPole-v1_1/CartPole-v1.zip"
    assert _different_tensors(tmp_path / "local" / model, tmp_path / "ray" / model) == []


@pytest.mark.xdist_group("ray")  # one local Ray instance at a time: a second ray.init may join the first
@pytest.mark.slow  # two Ray nodes and three runs: minutes, more on a loaded machine (make test-all runs it)
def test_a_ray_grid_survives_the_loss_of_a_node(tmp_path):
    """A two-node Ray cluster (``ray.cluster_utils.Cluster``, one CPU each, one shared folder) runs a grid of two
    runs, one per node; the second node is removed once both runs have checkpointed. Its run is retried on the
    head node and resumes from its checkpoint; every run ends equal to the same grid run locally."""
    import threading

    import ray
    from ray.cluster_utils import Cluster

    from sb3_tedqn.compare.grid import GridSpec, ray_executor, run_grid

    grid = GridSpec(env="CartPole-v1", algos=("tedqn", "dqn"), seeds=(0,), n_timesteps=2_000, eval_freq=500,
                    q_eval_freq=500, checkpoint_freq=500)  # fmt: skip
    run_grid(grid, tmp_path / "local", workers=2, interval=1e9)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    node = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    removed: list[bool] = []

    def remove_the_node() -> None:
        runs = tmp_path / "ray" / "runs"
        patterns = [str(runs / algo / "seed0" / "logs" / "*" / "*" / "checkpoints") for algo in grid.algos]
        deadline = time.time() + 1_200
        while min(_newest_step(p) for p in patterns) < 0:
            if time.time() > deadline:
                return  # the assertion below reports it: no node was removed
            time.sleep(0.05)
        cluster.remove_node(node)  # its raylet and workers die, and with them the training process it ran
        removed.append(True)

    remover = threading.Thread(target=remove_the_node)
    remover.start()
    try:
        statuses = run_grid(grid, tmp_path / "ray", workers=2, executor=ray_executor(cluster.address), interval=1e9)
    finally:
        remover.join()
        ray.shutdown()
        cluster.shutdown()
    assert removed, "both runs did not checkpoint within the deadline: the node was not removed"
    assert [status["state"] for status in statuses] == ["done", "done"], statuses
    assert any("resumed_from" in status for status in statuses), statuses  # the lost node's run resumed
    for algo in grid.algos:
        local, remote = tmp_path / "local" / "runs" / algo / "seed0", tmp_path / "ray" / "runs" / algo / "seed0"
        model = f"logs/{algo}/CartPole-v1_1/CartPole-v1.zip"
        assert _different_tensors(local / model, remote / model) == []
        assert (local / "result.json").read_text() == (remote / "result.json").read_text()


def _bit_flipping_env():
    from stable_baselines3.common.envs import BitFlippingEnv

    return BitFlippingEnv(n_bits=4, continuous=False, max_steps=4)


@pytest.mark.parametrize(
    "case",
    ["n_steps", "vec_normalize", "her", "subproc", "subproc_without_env_state", "per_dueling", "per_reset_priorities",
     "minatar"],
)  # fmt: skip
def test_resume_in_process_equals_the_uninterrupted_run(tmp_path, case):
    """Other buffers and env wrappers: an in-process resume from a mid-run checkpoint ends as the whole run. A
    SubprocVecEnv's sub-envs are saved and restored through its workers; prioritized replay's priorities travel
    in the checkpoint. Controls: the same checkpoint with its env state removed resumes with reset envs, says so,
    and differs; so does a prioritized run whose priorities are reset to uniform after loading. MinAtar: the MinAtar
    study's recommended arm (CnnPolicy, MinAtarCNN, LayerNorm, centered RMSprop, K = 3, λ = 0.2, a gradient step
    every 4 frames) on Breakout with its sticky actions, as the study's stopped runs resumed."""
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from sb3_tedqn import TEDQN, PrioritizedReplayBuffer, ResumableCheckpointCallback

    th.set_num_threads(1)

    def make_env():
        if case == "minatar":
            from sb3_tedqn.minatar import register_minatar_envs

            register_minatar_envs()
            return make_vec_env("MinAtar/Breakout-v1", n_envs=1, seed=0)
        if case == "her":
            return DummyVecEnv([_bit_flipping_env])
        if case.startswith("subproc"):
            return make_vec_env("CartPole-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
        env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
        return VecNormalize(env, norm_reward=True) if case == "vec_normalize" else env

    kwargs: dict = dict(learning_starts=100, buffer_size=2_000, batch_size=32, target_update_interval=50,
                        policy_kwargs=dict(net_arch=[16]), seed=0)  # fmt: skip
    if case == "n_steps":
        kwargs["n_steps"] = 3
    if case == "her":
        kwargs.update(replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=dict(n_sampled_goal=2))
    if case.startswith("per"):
        kwargs.update(replay_buffer_class=PrioritizedReplayBuffer, policy_kwargs=dict(net_arch=[16], dueling=True))
    if case == "minatar":
        from sb3_tedqn.minatar import MinAtarCNN

        rmsprop = dict(alpha=0.95, momentum=0.95, eps=0.01, centered=True)
        kwargs.update(train_freq=4, target_decay=0.2, policy_kwargs=dict(
            net_arch=[32], features_extractor_class=MinAtarCNN, normalize_images=False, layer_norm=True,
            optimizer_class=th.optim.RMSprop, optimizer_kwargs=rmsprop))  # fmt: skip
    policy = {"her": "MultiInputPolicy", "minatar": "CnnPolicy"}.get(case, "MlpPolicy")
    env = make_env()
    full = TEDQN(policy, env, **kwargs)
    full.learn(1_200)
    env.close()
    env = make_env()
    run = TEDQN(policy, env, **kwargs)
    run.learn(1_200, callback=ResumableCheckpointCallback(400, str(tmp_path)))
    env.close()
    env = make_env()
    if case == "subproc_without_env_state":
        newest = sorted(tmp_path.glob("checkpoint_*_steps"), key=lambda p: int(p.name.split("_")[1]))[-1]
        _edit_state(newest / "state.pkl", lambda state: state.update(env=None))
        with pytest.warns(UserWarning, match="not restored"):
            resumed = TEDQN.load_checkpoint(str(tmp_path), env=env)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # nothing is reset
            resumed = TEDQN.load_checkpoint(str(tmp_path), env=env)
    assert 400 <= resumed.num_timesteps < 1_200
    if case == "per_reset_priorities":
        tree = resumed.replay_buffer.tree
        tree.update(np.flatnonzero(tree.leaves > 0), np.ones(np.count_nonzero(tree.leaves > 0)))
    resumed.resume(callback=ResumableCheckpointCallback(400, str(tmp_path)))
    env.close()
    same = [
        th.equal(a, b) for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values(), strict=True)
    ]
    assert all(same) == (case not in ("subproc_without_env_state", "per_reset_priorities"))
    if case == "per_dueling":
        assert np.array_equal(full.replay_buffer.tree.leaves, resumed.replay_buffer.tree.leaves)
    if case == "minatar":  # control: the run trained (its parameters left their initial values)
        fresh = TEDQN(policy, make_env(), **kwargs).policy.state_dict().values()
        assert not all(th.equal(a, b) for a, b in zip(full.policy.state_dict().values(), fresh, strict=True))


def test_an_atari_env_is_restored_mid_episode():
    """ALE pickles as a new emulator: the checkpoint carries its state (RNG included). Control: without it, the
    restored env's frames differ."""
    import ale_py
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_tedqn.checkpoint import restore_vec_env_state, vec_env_state

    gym.register_envs(ale_py)

    def make():
        env = VecFrameStack(make_atari_env("PongNoFrameskip-v4", n_envs=1, seed=0), 4)
        env.reset()
        return env

    def frames(env):
        return [env.step(np.array([step % 6]))[0].copy() for step in range(200)]

    env = make()
    for step in range(60):
        env.step(np.array([step % 4]))
    state = vec_env_state(env)
    assert state is not None
    expected = frames(env)
    restored = make()
    assert restore_vec_env_state(restored, state)
    assert all(np.array_equal(a, b) for a, b in zip(expected, frames(restored), strict=True))
    for sub_env in state["sub_envs"]:
        sub_env["emulator"] = None
    control = make()
    assert restore_vec_env_state(control, state)
    assert not all(np.array_equal(a, b) for a, b in zip(expected, frames(control), strict=True))


def _bare_lunar_lander():
    from gymnasium.envs.box2d.lunar_lander import LunarLander

    return LunarLander()


@pytest.mark.parametrize(("vec_env", "wrapped"), [("dummy", True), ("dummy", False), ("subproc", False)])
def test_an_ezpickle_vec_env_is_restored_mid_episode(vec_env, wrapped):
    """A LunarLander-v3 VecEnv (through make_vec_env's Monitor and gymnasium's wrappers, or bare), saved mid-episode
    after a recorded reset, steps on after its restore exactly as the original; a SubprocVecEnv's bare env is
    replayed in place in its worker (a copy put in its place would leave Box2D's contact listener updating the
    copy). A wrapped SubprocVecEnv goes the way of the other subproc tests. Control: without the recorded
    episodes the restored env has no lander."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from sb3_tedqn.checkpoint import restore_vec_env_state, vec_env_state

    cls = SubprocVecEnv if vec_env == "subproc" else DummyVecEnv

    def make():
        env = make_vec_env("LunarLander-v3", n_envs=2, seed=0, vec_env_cls=cls) if wrapped else cls([_bare_lunar_lander] * 2)
        env.seed(0)
        env.reset()
        return env

    rng = np.random.default_rng(0)
    env = make()
    with pytest.warns(UserWarning, match="recorded from now on"):
        assert vec_env_state(env) is None  # the episodes under way began unrecorded
    for _ in range(400):  # random actions end LunarLander's episodes within about 100 steps
        env.step(rng.integers(0, 4, 2))
    state = vec_env_state(env)
    assert state is not None
    actions = rng.integers(0, 4, (300, 2))
    expected = [env.step(action)[0].copy() for action in actions]
    restored = make()
    assert restore_vec_env_state(restored, state)
    assert all(np.array_equal(a, restored.step(action)[0]) for a, action in zip(expected, actions, strict=True))
    env.close()
    restored.close()
    if vec_env == "dummy":
        for sub_env in state["sub_envs"]:
            sub_env["episode"] = None
        control = make()
        assert restore_vec_env_state(control, state)
        with pytest.raises(AssertionError):
            control.step(actions[0])


def test_a_checkpoint_before_any_learn_loads(tmp_path):
    from sb3_tedqn import TEDQN

    model = TEDQN("MlpPolicy", "CartPole-v1", learning_starts=10, buffer_size=100)
    model.save_checkpoint(str(tmp_path / "checkpoint_0_steps"))  # no logger exists yet
    loaded = TEDQN.load_checkpoint(str(tmp_path))
    assert loaded.num_timesteps == 0 and loaded.resume() is loaded  # nothing left of a budget of 0
    with pytest.raises(FileNotFoundError, match="No checkpoint"):
        TEDQN.load_checkpoint(str(tmp_path / "none"))


@pytest.mark.parametrize("reset_before_learn", [False, True])
def test_an_ezpickle_env_resumes_by_replaying_its_episode(tmp_path, reset_before_learn):
    """Box2D envs pickle as new envs that were never reset (EzPickle keeps the constructor's arguments only): the
    checkpoint records each episode's start and actions from the start of learn(), and a restore replays them,
    so a LunarLander-v3 run with its eval env resumed from any checkpoint ends as the run without checkpoints.
    Where learn()'s first reset is not the seeded one (the env was reset before), the episodes under way cannot
    be replayed: the first checkpoint says so, a run resumed from it differs, and the next checkpoint is exact.
    Controls: the pickled copy itself has no lander (stepping it fails), and a checkpoint whose episodes are
    removed fails to step."""
    import cloudpickle
    import gymnasium as gym
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_tedqn import TEDQN, ResumableCheckpointCallback

    th.set_num_threads(1)
    env = gym.make("LunarLander-v3")
    env.reset(seed=0)
    with pytest.raises(AssertionError):
        cloudpickle.loads(cloudpickle.dumps(env)).step(0)  # the control: what a plain restore would step

    def make_env(seed: int = 0):
        return make_vec_env("LunarLander-v3", n_envs=2, seed=seed, env_kwargs=dict(max_episode_steps=150))

    def callbacks(folder: Path, checkpoints: bool = True):
        evaluation = EvalCallback(make_env(1), n_eval_episodes=2, eval_freq=50, log_path=str(folder), verbose=0)
        return [evaluation, *([ResumableCheckpointCallback(200, str(folder), keep=5)] if checkpoints else [])]

    kwargs: dict = dict(learning_starts=100, buffer_size=2_000, batch_size=32, target_update_interval=50,
                        policy_kwargs=dict(net_arch=[16]), seed=0)  # fmt: skip

    def model() -> TEDQN:
        algo = TEDQN("MlpPolicy", make_env(), **kwargs)
        if reset_before_learn:
            algo.get_env().reset()  # takes the seeded reset: learn()'s own continues the envs' RNGs
        return algo

    full = model()
    full.learn(600, callback=callbacks(tmp_path / "full", checkpoints=False))  # nothing recorded: the same run
    run = model()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run.learn(600, callback=callbacks(tmp_path / "run"))  # checkpoints at 200 and 400 steps
    messages = [str(warning.message) for warning in caught]
    assert any("began unrecorded" in m for m in messages) == reset_before_learn, messages
    assert any("could not be" in m for m in messages) == reset_before_learn, messages  # nothing else unsaved
    if not reset_before_learn:  # the first checkpoint holds an episode begun by learn()'s seeded reset
        first_state = pickle.loads((tmp_path / "run" / "checkpoint_200_steps" / "state.pkl").read_bytes())
        assert any(sub_env["episode"]["kwargs"].get("seed") is not None for sub_env in first_state["env"]["sub_envs"])

    def resumed_from(steps: int, folder: Path, edit=None) -> TEDQN:
        for checkpoint in (tmp_path / "run").glob("checkpoint_*_steps"):
            if int(checkpoint.name.split("_")[1]) <= steps:
                shutil.copytree(checkpoint, folder / checkpoint.name)
        if edit is not None:
            _edit_state(folder / f"checkpoint_{steps}_steps" / "state.pkl", edit)
        resumed = TEDQN.load_checkpoint(str(folder), env=make_env())
        assert resumed.num_timesteps == steps
        resumed.resume(callback=callbacks(folder))
        return resumed

    def same(resumed: TEDQN, folder: Path) -> bool:  # the weights and every evaluation
        weights = zip(full.policy.state_dict().values(), resumed.policy.state_dict().values(), strict=True)
        evaluations = "evaluations.npz"
        return all(th.equal(a, b) for a, b in weights) and _same_evaluations(
            tmp_path / "full" / evaluations, folder / evaluations
        )

    for steps in (400,) if reset_before_learn else (200, 400):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # nothing is reset
            exact = resumed_from(steps, tmp_path / f"exact{steps}")
        assert same(exact, tmp_path / f"exact{steps}")
    if reset_before_learn:
        with pytest.warns(UserWarning, match="not restored"):
            first = resumed_from(200, tmp_path / "first")
        assert first.num_timesteps == 600 and not same(first, tmp_path / "first")
        return

    def without_episodes(state):
        for sub_env in state["env"]["sub_envs"]:
            sub_env["episode"] = None

    with pytest.raises(AssertionError):  # the control: a new env stepped without its episode has no lander
        resumed_from(400, tmp_path / "control", without_episodes)
