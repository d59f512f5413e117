"""The comparison grid (local processes and Ray), its resumability, failures, lock, and the report."""

import fcntl
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from stable_baselines3.common.logger import configure

from sb3_tedqn import TEDQN
from sb3_tedqn.callbacks import QDiagnosticCallback
from sb3_tedqn.compare import GridSpec, run_grid
from sb3_tedqn.compare.report import make_report
from sb3_tedqn.zoo import hyperparams_file

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(env="CartPole-v1", n_timesteps=1_000, eval_freq=500, eval_episodes=2, q_eval_freq=500,
            params=("learning_starts:200", "target_update_interval:50"))  # fmt: skip


def statuses_mtime(out: Path) -> dict[str, float]:
    return {str(p.relative_to(out)): p.stat().st_mtime for p in out.glob("runs/*/*/status.json")}


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_grid_report_and_resume(tmp_path):
    grid = GridSpec(algos=("dqn", "tedqn"), seeds=(0, 1), **TINY)
    statuses = run_grid(grid, tmp_path, workers=2, interval=1)
    assert [s["state"] for s in statuses] == ["done"] * 4
    assert sorted(p.name for p in (tmp_path / "tb").iterdir()) == ["dqn_seed0", "dqn_seed1", "tedqn_seed0", "tedqn_seed1"]
    assert list((tmp_path / "tb" / "tedqn_seed1" / "CartPole-v1" / "TEDQN_1").glob("events.out.tfevents*"))
    q = tmp_path / "runs" / "tedqn" / "seed0" / "q_diagnostic.npz"
    assert q.exists()

    report = make_report(tmp_path, reps=100)
    table = report["table"]
    assert table["dqn"]["seeds"] == 2 and table["tedqn"]["seeds"] == 2
    assert "tedqn_improvement_pct" in table["dqn"] and "probability_of_improvement" in report["intervals"]
    low, high = report["intervals"]["iqm"]["tedqn"]["ci95"]
    assert low <= report["intervals"]["iqm"]["tedqn"]["point"] <= high
    for name in ["report.md", "report.json", "learning_curves_CartPole-v1.png", "q_values_CartPole-v1.png"]:
        assert (tmp_path / name).exists(), name
    # the code behind the runs: the package version and the commit of this checkout, in each status and grid.json
    import sb3_tedqn

    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    codes = json.loads((tmp_path / "grid.json").read_text())["code"]
    assert len(codes) == 1 and codes[0]["version"] == sb3_tedqn.__version__
    if head:  # a git checkout (CI's clone is one)
        assert codes[0]["commit"].split("+")[0] == head
        assert f"sb3-tedqn {sb3_tedqn.__version__} at {head[:12]}" in (tmp_path / "report.md").read_text()
    status = json.loads((tmp_path / "runs" / "dqn" / "seed0" / "status.json").read_text())
    assert status["code"] == codes[0]

    # rerun: nothing is redone
    before = statuses_mtime(tmp_path)
    run_grid(grid, tmp_path, workers=2, interval=1)
    assert statuses_mtime(tmp_path) == before
    # a run that crashed (no status written) is redone, and only it
    crashed = tmp_path / "runs" / "dqn" / "seed1" / "status.json"
    crashed.unlink()
    run_grid(grid, tmp_path, workers=2, interval=1)
    after = statuses_mtime(tmp_path)
    assert {k: v for k, v in after.items() if "dqn/seed1" not in k} == {
        k: v for k, v in before.items() if "dqn/seed1" not in k
    }
    assert crashed.exists()

    # the report re-renders from the run files alone
    for name in ["report.md", "report.json"]:
        (tmp_path / name).unlink()
    out = subprocess.run([sys.executable, "-m", "sb3_tedqn", "report", str(tmp_path), "--bootstrap-reps", "100"],
                         capture_output=True, text=True, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))  # fmt: skip
    assert "tedqn" in out.stdout and json.loads((tmp_path / "report.json").read_text())["table"]["dqn"]["seeds"] == 2

    # ... and from the committable subset alone: grid.json, status.json and result.json of each run
    subset = tmp_path / "subset"
    for path in [tmp_path / "grid.json", *tmp_path.glob("runs/*/*/status.json"), *tmp_path.glob("runs/*/*/result.json")]:
        target = subset / path.relative_to(tmp_path)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(path.read_bytes())
    again = make_report(subset, reps=100)
    assert again["table"]["tedqn"]["finals"] == report["table"]["tedqn"]["finals"]


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_interrupted_grid_resumes(tmp_path):
    command = [sys.executable, "-m", "sb3_tedqn", "compare", "--env", "CartPole-v1", "--algos", "dqn", "--seeds", "3",
               "-n", "1500", "--eval-freq", "500", "--eval-episodes", "2", "--workers", "1", "--out", str(tmp_path),
               "--progress-interval", "1", "-params", "learning_starts:200"]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while not (tmp_path / "runs" / "dqn" / "seed0" / "status.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the grid and its running worker die
    process.wait()
    first = tmp_path / "runs" / "dqn" / "seed0" / "status.json"
    assert first.exists()
    finished_at = first.stat().st_mtime
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert first.stat().st_mtime == finished_at  # the finished run was not redone
    assert "2 of 3 runs to do" in result.stdout or "1 of 3 runs to do" in result.stdout
    assert all(json.loads(p.read_text())["state"] == "done" for p in tmp_path.glob("runs/dqn/*/status.json"))


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_killed_run_fails_alone(tmp_path):
    import threading

    import psutil

    grid = GridSpec(algos=("dqn",), seeds=(0, 1, 2), **{**TINY, "n_timesteps": 3_000})

    def kill_seed1() -> None:
        deadline = time.time() + 120
        while time.time() < deadline:
            for child in psutil.Process().children(recursive=True):
                try:
                    if "--seed" in child.cmdline() and child.cmdline()[child.cmdline().index("--seed") + 1] == "1":
                        time.sleep(1.0)
                        child.kill()
                        return
                except (psutil.NoSuchProcess, psutil.AccessDenied, ValueError):
                    pass
            time.sleep(0.1)

    killer = threading.Thread(target=kill_seed1)
    killer.start()
    statuses = run_grid(grid, tmp_path, workers=2, interval=1)
    killer.join()
    assert [s["state"] for s in statuses] == ["done", "failed", "done"]
    assert statuses[1]["log"].endswith("runs/dqn/seed1/train.log")
    # the rerun redoes only the failed run
    done_at = (tmp_path / "runs" / "dqn" / "seed0" / "status.json").stat().st_mtime
    assert [s["state"] for s in run_grid(grid, tmp_path, workers=2, interval=1)] == ["done"] * 3
    assert (tmp_path / "runs" / "dqn" / "seed0" / "status.json").stat().st_mtime == done_at


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_a_run_stopped_after_its_training_ended_is_exported_not_retrained(tmp_path, monkeypatch):
    """
    The grid is stopped in the window after a run's training ended (final model saved, checkpoints still there)
    and before its status was written. The rerun exports the run from its files, as the uninterrupted run's
    result; with its final model damaged, the rerun resumes it from its checkpoint instead. Control: a rerun that
    ignored the final model would fail, its zoo resume finding nothing unfinished.
    """
    import shutil

    from sb3_tedqn.compare import grid as grid_module
    from sb3_tedqn.compare.grid import RunSpec, execute_run

    spec = GridSpec(algos=("dqn",), seeds=(0,), checkpoint_freq=500, **TINY)
    stopped = tmp_path / "stopped" / "runs" / "dqn" / "seed0"
    real_run = subprocess.run

    def train_then_stop(*args, **kwargs):
        real_run(*args, **kwargs)
        raise KeyboardInterrupt  # the grid is stopped as the training process exits

    monkeypatch.setattr(grid_module.subprocess, "run", train_then_stop)
    with pytest.raises(KeyboardInterrupt):
        execute_run(RunSpec(spec, "dqn", 0, str(stopped)))
    monkeypatch.setattr(grid_module.subprocess, "run", real_run)
    model = "logs/dqn/CartPole-v1_1/CartPole-v1.zip"
    assert (stopped / model).exists() and not (stopped / "status.json").exists()
    assert list(stopped.glob("logs/*/*/checkpoints/checkpoint_*"))
    damaged = tmp_path / "damaged" / "runs" / "dqn" / "seed0"
    ignored = tmp_path / "ignored" / "runs" / "dqn" / "seed0"
    for copy in (damaged, ignored):
        shutil.copytree(stopped, copy)

    trained_at = (stopped / model).stat().st_mtime
    status = execute_run(RunSpec(spec, "dqn", 0, str(stopped)))
    assert status["state"] == "done" and status["exported_after_stop"], status
    assert (stopped / model).stat().st_mtime == trained_at  # not trained again
    assert not list(stopped.glob("logs/*/*/checkpoints"))

    (damaged / model).write_bytes((damaged / model).read_bytes()[:1000])  # stopped while saving it
    status = execute_run(RunSpec(spec, "dqn", 0, str(damaged)))
    assert status["state"] == "done" and status["resumed_from"].startswith("checkpoint_"), status
    assert grid_module.finished_model(damaged, "dqn", "CartPole-v1")  # saved again, whole
    # the resumed run ends as the uninterrupted one, whose result the stopped grid's rerun exported
    assert (damaged / "result.json").read_text() == (stopped / "result.json").read_text()

    monkeypatch.setattr(grid_module, "finished_model", lambda *args: None)
    status = execute_run(RunSpec(spec, "dqn", 0, str(ignored)))
    assert status["state"] == "failed"
    assert "Nothing to resume" in (ignored / "train.log").read_text()


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_failed_run_is_reported_and_others_finish(tmp_path):
    conf = tmp_path / "conf"
    conf.mkdir()
    for algo in ("dqn", "tedqn"):
        entries = yaml.safe_load(hyperparams_file(algo).read_text())
        if algo == "tedqn":
            entries["CartPole-v1"]["policy_kwargs"] = "dict(net_arch='not a list')"  # valid YAML, fails at run time
        (conf / f"{algo}.yml").write_text(yaml.safe_dump(entries))
    command = [sys.executable, "-m", "sb3_tedqn", "compare", "--env", "CartPole-v1", "--algos", "dqn", "tedqn",
               "--seeds", "1", "-n", "800", "--eval-freq", "400", "--eval-episodes", "1", "--conf-dir", str(conf),
               "--out", str(tmp_path / "out"), "-params", "learning_starts:200"]  # fmt: skip
    result = subprocess.run(command, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)
    assert result.returncode == 1
    log = tmp_path / "out" / "runs" / "tedqn" / "seed0" / "train.log"
    assert f"FAILED tedqn_seed0: see {log}" in result.stdout
    assert json.loads((tmp_path / "out" / "runs" / "dqn" / "seed0" / "status.json").read_text())["state"] == "done"
    assert (tmp_path / "out" / "report.md").exists()  # the report covers what finished


def test_variants_and_their_validation(tmp_path):
    from sb3_tedqn.compare.grid import parse_label, run_entry

    assert parse_label("tedqn@n_targets=6,target_decay=0.8") == ("tedqn", {"n_targets": 6, "target_decay": 0.8})
    assert parse_label("tedqn@target_mix={dqn: 0.5, ddqn: 0.5},n_targets=2") == (
        "tedqn", {"target_mix": {"dqn": 0.5, "ddqn": 0.5}, "n_targets": 2})  # fmt: skip
    assert parse_label("dqn") == ("dqn", {})
    grid = GridSpec(algos=("tedqn@n_targets=6",), seeds=(0,), **TINY)
    entry = run_entry(grid, "tedqn@n_targets=6", str(tmp_path))
    assert entry["n_targets"] == 6 and entry["n_timesteps"] == 1_000
    assert entry["callback"][-1]["sb3_tedqn.callbacks.QDiagnosticCallback"]["log_path"] == str(tmp_path)
    with pytest.raises(ValueError, match="n_targets"):
        run_grid(GridSpec(algos=("tedqn@n_targets=0",), seeds=(0,), **TINY), tmp_path / "bad")
    with pytest.raises(ValueError, match="unknown key 'n_targets' for DQN"):
        run_grid(GridSpec(algos=("dqn@n_targets=3",), seeds=(0,), **TINY), tmp_path / "bad2")


def test_an_entrys_own_q_diagnostic_is_kept_with_its_arguments(tmp_path):
    """The grid's diagnostic takes the place of one the entry names (its ``max_episode_steps`` kept), not a second."""
    from sb3_tedqn.compare.grid import run_entry

    diagnostic = "sb3_tedqn.callbacks.QDiagnosticCallback"
    conf = tmp_path / "conf"
    conf.mkdir()
    entry = yaml.safe_load(hyperparams_file("dqn").read_text())["CartPole-v1"]
    entry["callback"] = [{diagnostic: {"max_episode_steps": 300, "eval_freq": 7}}]
    (conf / "dqn.yml").write_text(yaml.safe_dump({"CartPole-v1": entry}))
    grid = GridSpec(algos=("dqn",), seeds=(0,), conf_dir=str(conf), **TINY)
    got = run_entry(grid, "dqn", str(tmp_path))["callback"]
    assert got == [{diagnostic: {"max_episode_steps": 300, "eval_freq": TINY["q_eval_freq"], "log_path": str(tmp_path)}}]
    # the control: without one of its own, the entry gets the grid's diagnostic alone, appended
    plain = run_entry(GridSpec(algos=("dqn",), seeds=(0,), **TINY), "dqn", str(tmp_path))["callback"]
    assert plain[-1] == {diagnostic: {"eval_freq": TINY["q_eval_freq"], "log_path": str(tmp_path)}}


def test_second_grid_on_the_same_out_is_refused(tmp_path):
    with open(tmp_path / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RuntimeError, match="Another grid is running"):
            run_grid(GridSpec(algos=("dqn",), seeds=(0,), **TINY), tmp_path)


def test_other_flags_on_the_same_out_are_refused(tmp_path):
    (tmp_path / "grid.json").write_text(
        json.dumps({**GridSpec(algos=("dqn",), seeds=(0,), **TINY).to_json(), "n_timesteps": 5})
    )
    with pytest.raises(ValueError, match="describes another grid"):
        run_grid(GridSpec(algos=("dqn",), seeds=(0,), **TINY), tmp_path)


@pytest.mark.xdist_group("ray")  # one local Ray instance at a time: a second ray.init may join the first
@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_ray_backend(tmp_path):
    import ray  # the tests extra installs it: no skip

    from sb3_tedqn.compare.grid import ray_executor

    try:
        statuses = run_grid(
            GridSpec(algos=("dqn", "tedqn"), seeds=(0,), **TINY), tmp_path, workers=2, executor=ray_executor(None)
        )
    finally:
        ray.shutdown()
    assert [s["state"] for s in statuses] == ["done", "done"]
    assert make_report(tmp_path, reps=50)["table"]["tedqn"]["seeds"] == 1


def test_q_diagnostic_in_plain_learn(tmp_path):
    callback = QDiagnosticCallback(eval_freq=300, n_heldout_states=64, n_eval_episodes=1, log_path=str(tmp_path))
    model = TEDQN("MlpPolicy", "CartPole-v1", learning_starts=100, target_update_interval=50, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(900, callback=callback)
    assert len(callback.history["heldout_q"]) == 3
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"eval/heldout_q", "eval/predicted_q", "eval/discounted_return", "eval/overestimation"} <= set(header)
    # the held-out Q is the online network's mean max-Q over the held-out states, recomputed here independently
    import torch as th

    with th.no_grad():
        expected = model.q_net(th.as_tensor(callback.heldout_states)).max(dim=1)[0].mean().item()
    assert abs(callback.evaluate()["heldout_q"] - expected) < 1e-5


def test_greedy_episodes_compute_the_values_a_chunk_at_a_time(monkeypatch):
    """A long greedy episode holds at most ``chunk`` observations; the values are those of one batch."""
    import gymnasium as gym

    import sb3_tedqn.callbacks as callbacks
    from sb3_tedqn import DQN

    model = DQN("MlpPolicy", "CartPole-v1", seed=0)  # untrained: its greedy episodes last a few dozen steps
    env = gym.make("CartPole-v1")
    whole = callbacks.greedy_episodes(model, env, 3, 7, 0.99)
    batches: list[int] = []
    plain_max_q = callbacks.max_q
    monkeypatch.setattr(callbacks, "max_q", lambda policy, obs: batches.append(len(obs)) or plain_max_q(policy, obs))
    chunked = callbacks.greedy_episodes(model, env, 3, 7, 0.99, chunk=4)
    assert max(batches) == 4 and sum(batches) == len(whole[0]) > 3 * 4  # chunked, and every state once
    np.testing.assert_allclose(chunked[0], whole[0], rtol=1e-6)
    assert chunked[1:] == whole[1:]


def test_q_diagnostic_ends_greedy_episodes_at_max_episode_steps(tmp_path):
    """On an env whose episodes never end, ``max_episode_steps`` truncates each greedy episode there."""
    import gymnasium as gym

    from sb3_tedqn import DQN
    from sb3_tedqn.callbacks import greedy_episodes

    from .envs import EndlessEnv

    env_id = "sb3_tedqn_tests/Endless-v0"
    if env_id not in gym.envs.registry:
        gym.register(env_id, entry_point=EndlessEnv)
    plain = gym.make(env_id)  # the control: no limit of its own, and 5,000 steps end nothing
    plain.reset(seed=0)
    assert plain.spec.max_episode_steps is None
    assert not any(any(plain.step(0)[2:4]) for _ in range(5_000))
    callback = QDiagnosticCallback(eval_freq=10**9, n_heldout_states=8, n_eval_episodes=2, max_episode_steps=50)
    model = DQN("MlpPolicy", env_id, seed=0)
    model.learn(1, callback=callback)  # initialises the callback
    predicted, actual, received = greedy_episodes(model, callback._eval_env, 2, 0, 0.9)
    assert len(predicted) == len(actual) == len(received) == 2 * 50
    # each episode's first discounted return, the 50 rewards of 1 summed plainly
    assert actual[0] == pytest.approx(sum(0.9**k for k in range(50)))
    assert actual[50] == pytest.approx(actual[0])
    assert np.isfinite(list(callback.evaluate().values())).all()


def test_interval_estimates_with_variant_labels():
    """Labels hold commas and braces; every baseline still gets its probability of improvement."""
    from sb3_tedqn.compare.report import interval_estimates

    table = {"tedqn": {"finals": [3.0, 4.0, 5.0]}, "tedqn@target_mix={dqn: 0.5, ddqn: 0.5}": {"finals": [1.0, 2.0, 3.0]},
             "dqn": {"finals": [0.0, 0.5, 1.0]}}  # fmt: skip
    result = interval_estimates(table, reps=50)
    assert set(result["probability_of_improvement"]) == {"tedqn@target_mix={dqn: 0.5, ddqn: 0.5}", "dqn"}
    assert result["probability_of_improvement"]["dqn"]["point"] == 1.0  # every TEDQN score beats every DQN score
    # P(X > Y) by counting pairs, written out: (3 > 1, 3 > 2, 3 = 3 counts 1/2, 4 > all, 5 > all) / 9
    assert abs(result["probability_of_improvement"]["tedqn@target_mix={dqn: 0.5, ddqn: 0.5}"]["point"] - 8.5 / 9) < 1e-9


def test_q_summary_gap_over_the_run():
    """The overestimation over a run: each seed's mean of predicted − actual over all diagnostics."""
    from sb3_tedqn.compare.report import q_summary

    def run(predicted, actual):
        n = len(predicted)
        return {"q": {"timesteps": list(range(n)), "heldout_q": [10.0] * n, "predicted_q": predicted,
                      "discounted_return": actual}}  # fmt: skip

    runs = {"dqn": [run([5.0, 9.0, 4.0], [1.0, 2.0, 3.0]), run([0.0, 0.0], [2.0, 4.0])], "tedqn": [{"no": "q"}]}
    summary = q_summary(runs)
    assert set(summary) == {"dqn"}  # a run without diagnostics contributes nothing
    # seed 0: (4 + 7 + 1) / 3 = 4; seed 1: (-2 - 4) / 2 = -3
    assert summary["dqn"]["gap_over_run"] == [4.0, -3.0]
    assert summary["dqn"]["predicted_q"] == [4.0, 0.0] and summary["dqn"]["discounted_return"] == [3.0, 4.0]


def test_the_highest_held_out_q_of_each_run_against_the_bound():
    """Each seed's highest held-out max Q over its diagnostics (a NaN, a diverged network, counts as infinite), and
    the report's count of seeds above the bound; control: the last diagnostic alone would count none."""
    from sb3_tedqn.compare.report import _peak_lines, q_summary

    def run(heldout):
        n = len(heldout)
        return {"q": {"timesteps": list(range(n)), "heldout_q": heldout, "predicted_q": [0.0] * n,
                      "discounted_return": [0.0] * n}}  # fmt: skip

    runs = {"dqn": [run([5.0, 150.0, 40.0]), run([1.0, 2.0]), run([3.0, float("nan"), 9.0])]}
    summary = q_summary(runs)
    assert summary["dqn"]["heldout_q_peak"] == [150.0, 2.0, float("inf")]
    assert max(summary["dqn"]["heldout_q"]) < 100  # the last diagnostics are all under the bound
    lines = _peak_lines(summary, value_bound=100.0)
    assert "| dqn | 150.0 [2.0, inf] | 2/3 |" in lines
    assert "| dqn | 150.0 [2.0, inf] |" in _peak_lines(summary, value_bound=None)


def test_sweep_report_over_a_hyperparameter(tmp_path):
    """Per line and value: IQM, share of seeds over the value bound, member spread; from the committable files."""
    from sb3_tedqn.compare.sweep import make_sweep_report

    # dqn at the entry's value (100) and at 400, tedqn at 400; finals and held-out values written out per seed
    finals = {"dqn": [10.0, 20.0, 30.0, 40.0], "dqn@target_update_interval=400": [400.0, 410.0, 420.0, 430.0],
              "tedqn@target_update_interval=400": [500.0, 500.0, 500.0, 500.0]}  # fmt: skip
    heldout = {"dqn": [150.0, 90.0, 1e4, 80.0], "dqn@target_update_interval=400": [99.0] * 4,
               "tedqn@target_update_interval=400": [50.0, 60.0, 70.0, 101.0]}  # fmt: skip
    (tmp_path / "grid.json").write_text(json.dumps({"env": "CartPole-v1", "algos": list(finals), "seeds": [0, 1, 2, 3]}))
    for label in finals:
        for seed in range(4):
            folder = tmp_path / "runs" / label / f"seed{seed}"
            folder.mkdir(parents=True)
            (folder / "status.json").write_text(json.dumps({"state": "done"}))
            result = {"timesteps": [1000, 2000], "episode_returns": [[1.0], [finals[label][seed]]],
                      "q": {"timesteps": [2000], "heldout_q": [heldout[label][seed]], "predicted_q": [1.0],
                            "discounted_return": [1.0]}}  # fmt: skip
            (folder / "result.json").write_text(json.dumps(result))
    (tmp_path / "member_spread.json").write_text(json.dumps({"tedqn@target_update_interval=400": {"0": 0.2, "1": 0.4}}))
    make_sweep_report(tmp_path, "target_update_interval", 100, value_bound=100.0, reps=50)
    rows = {
        (row["algo"], row["value"]): row for row in json.loads((tmp_path / "sweep_target_update_interval.json").read_text())
    }
    assert set(rows) == {("dqn", 100), ("dqn", 400), ("tedqn", 400)}
    # IQM of 4 scores: the mean of the middle two
    assert rows[("dqn", 100)]["iqm"] == 25.0 and rows[("dqn", 400)]["iqm"] == 415.0
    assert rows[("dqn", 100)]["diverged"] == 0.5 and rows[("dqn", 400)]["diverged"] == 0.0  # 150 and 1e4 exceed 100
    assert rows[("tedqn", 400)]["diverged"] == 0.25
    assert rows[("tedqn", 400)]["member_spread"] == pytest.approx(0.3) and rows[("tedqn", 400)]["spread_seeds"] == 2
    assert rows[("dqn", 100)]["member_spread"] is None
    # P(it > dqn at the same value): every tedqn@400 score (500) beats every dqn@400 score; none for dqn itself
    assert rows[("tedqn", 400)]["p_over_dqn"]["point"] == 1.0 and "p_over_dqn" not in rows[("dqn", 400)]
    assert (tmp_path / "sweep_target_update_interval.png").stat().st_size > 0


def test_member_spread_is_read_from_finished_runs_only(tmp_path):
    """A running run's tensorboard log holds part of its run: it is not cached as the run's spread."""
    from torch.utils.tensorboard import SummaryWriter

    from sb3_tedqn.compare.sweep import member_spreads

    grid = {"env": "MountainCar-v0", "algos": ["tedqn"], "seeds": [0, 1]}
    for seed, state in [(0, "done"), (1, "running")]:
        folder = tmp_path / "runs" / "tedqn" / f"seed{seed}"
        folder.mkdir(parents=True)
        (folder / "status.json").write_text(json.dumps({"state": state}))
        with SummaryWriter(str(tmp_path / "tb" / f"tedqn_seed{seed}" / "TEDQN_1")) as writer:
            for step, value in enumerate([0.1, 0.3]):
                writer.add_scalar("train/member_spread", value, step)
    assert member_spreads(tmp_path, grid) == {"tedqn": {"0": pytest.approx(0.2)}}
    assert json.loads((tmp_path / "member_spread.json").read_text()) == {"tedqn": {"0": pytest.approx(0.2)}}


def test_sweep_compares_with_a_reference_run_at_one_value(tmp_path):
    """A sweep of a key DQN does not have (λ): every row is compared with DQN's one run, at the entry's value."""
    from sb3_tedqn.compare.sweep import make_sweep_report

    finals = {"dqn": [-120.0, -110.0, -130.0], "tedqn": [-200.0, -200.0, -190.0],
              "tedqn@target_decay=0.5": [-100.0, -105.0, -140.0]}  # fmt: skip
    (tmp_path / "grid.json").write_text(json.dumps({"env": "MountainCar-v0", "algos": list(finals), "seeds": [0, 1, 2]}))
    for label in finals:
        for seed in range(3):
            folder = tmp_path / "runs" / label / f"seed{seed}"
            folder.mkdir(parents=True)
            (folder / "status.json").write_text(json.dumps({"state": "done"}))
            result = {"timesteps": [1000], "episode_returns": [[finals[label][seed]]]}
            (folder / "result.json").write_text(json.dumps(result))
    make_sweep_report(tmp_path, "target_decay", 1.0, value_bound=0.0, reps=50)
    rows = {(row["algo"], row["value"]): row for row in json.loads((tmp_path / "sweep_target_decay.json").read_text())}
    assert set(rows) == {("dqn", 1.0), ("tedqn", 1.0), ("tedqn", 0.5)}
    assert rows[("tedqn", 1.0)]["p_over_dqn"]["point"] == 0.0  # every tedqn score is below every dqn score
    # tedqn@0.5 against dqn, pairs counted: -100 beats all 3, -105 beats all 3, -140 beats none: 6 / 9
    assert rows[("tedqn", 0.5)]["p_over_dqn"]["point"] == pytest.approx(6 / 9)
    assert "p_over_dqn" not in rows[("dqn", 1.0)]


def test_summary_across_grids_is_rendered_from_their_reports(tmp_path):
    """The cross-task summary quotes each grid's committed report.json exactly and reads a win, a loss or a tie
    from the interval alone."""
    from sb3_tedqn.compare.summary import make_summary, verdict

    grids = [ROOT / "docs" / "results" / "CartPole-v1", ROOT / "docs" / "results" / "MountainCar-v0"]
    make_summary(grids, tmp_path)
    table = (tmp_path / "summary.md").read_text()
    for grid in grids:
        report = json.loads((grid / "report.json").read_text())
        poi = report["intervals"]["probability_of_improvement"]["dqn"]
        expected = f"| {report['env']} | dqn | {poi['point']:.2f} [{poi['ci95'][0]:.2f}, {poi['ci95'][1]:.2f}] |"
        assert expected in table
        area = report["intervals"]["probability_of_improvement_area"]["dqn"]
        speed = "TEDQN faster" if area["ci95"][0] > 0.5 else "TEDQN slower" if area["ci95"][1] < 0.5 else "tie"
        assert f" | {area['point']:.2f} [{area['ci95'][0]:.2f}, {area['ci95'][1]:.2f}] | {speed} |" in table
        first = report["table"]["dqn"]["reach_step_range"]
        reached = f"{report['table']['dqn']['reached']}/{report['table']['dqn']['seeds']}"
        assert f"/ {first['median']:,.0f} ({reached}) |" in table
    assert "| CartPole-v1 | dqn | 0.86 [0.74, 0.97] | TEDQN better |" in table
    assert "| MountainCar-v0 | dqn | 0.09 [0.00, 0.25] | TEDQN worse |" in table
    assert verdict([0.45, 0.9]) == "tie" and verdict([0.51, 0.9]) == "TEDQN better" and verdict([0.1, 0.49]) == "TEDQN worse"
    assert (tmp_path / "summary.png").stat().st_size > 10_000
    # a task in two grids (its confirmation on fresh seeds): each row is named after its grid
    confirm = ROOT / "docs" / "results" / "CartPole-v1-confirm"
    make_summary([grids[0], confirm], tmp_path / "two")
    table = (tmp_path / "two" / "summary.md").read_text()
    poi = json.loads((confirm / "report.json").read_text())["intervals"]["probability_of_improvement"]["dqn"]
    assert f"| CartPole-v1 (confirm) | dqn | {poi['point']:.2f} [{poi['ci95'][0]:.2f}, {poi['ci95'][1]:.2f}] |" in table
    assert "| CartPole-v1 | dqn | 0.86 [0.74, 0.97] | TEDQN better |" in table


def test_summary_of_another_candidate_quotes_each_grids_pairs(tmp_path):
    """With --candidate the summary's P(A > B) are each grid's pairs.json rows of that label, a grid whose arms all
    carry one override (target_update_interval=10) is matched by its arms without it and named by it, and a grid
    with no such pair is refused."""
    from sb3_tedqn.compare.summary import make_summary, shared_overrides

    rec, ln = "tedqn@layer_norm=true,target_decay=0.2", "dqn@layer_norm=true"
    results = ROOT / "docs" / "results"
    grids = [results / "CartPole-v1-adopt-confirm", results / "Acrobot-v1-adopt-p10-confirm"]
    make_summary(grids, tmp_path, candidate=rec, baselines=("dqn", ln), names={rec: "recommended", ln: "DQN + LN"})
    table = (tmp_path / "summary.md").read_text()
    assert "| task | vs | P(recommended > it) [95% CI] |" in table
    for grid, task, prefix in ((grids[0], "CartPole-v1", ""), (grids[1], "Acrobot-v1 (target_update_interval=10)",
                                                                 "@target_update_interval=10")):  # fmt: skip
        rows = json.loads((grid / "pairs.json").read_text())["pairs"]
        a = rec.replace("@", prefix + "," if prefix else "@")
        arms_ln = ln.replace("@", prefix + ",") if prefix else ln
        for b, shown in ((f"dqn{prefix}", "dqn"), (arms_ln, "DQN + LN")):  # dqn has no --name: shown by its label
            row = next(r for r in rows if r["a"] == a and r["b"] == b)
            reading = "recommended better" if row["ci95"][0] > 0.5 else "recommended worse" if row["ci95"][1] < 0.5 else "tie"
            assert (f"| {task} | {shown} | {row['point']:.2f} [{row['ci95'][0]:.2f}, {row['ci95'][1]:.2f}] | {reading} | "
                    f"{row['area_point']:.2f} [{row['area_ci95'][0]:.2f}, {row['area_ci95'][1]:.2f}] |") in table  # fmt: skip
    assert (tmp_path / "summary.png").stat().st_size > 10_000
    # the reduction removes only what every label shares
    assert shared_overrides(["dqn@x=1", "tedqn@x=1,y=2"]) == ({"dqn@x=1": "dqn", "tedqn@x=1,y=2": "tedqn@y=2"}, "x=1")
    assert shared_overrides(["dqn", "tedqn@x=1"]) == ({"dqn": "dqn", "tedqn@x=1": "tedqn@x=1"}, "")
    # controls: a grid without pairs.json, and a candidate no pair names
    with pytest.raises(ValueError, match=r"no pairs\.json"):
        make_summary([results / "CartPole-v1"], tmp_path / "none", candidate=rec, baselines=("dqn",))
    with pytest.raises(ValueError, match="holds no pair"):
        make_summary(grids[:1], tmp_path / "none", candidate="tedqn@n_targets=6", baselines=("dqn",))


def _area_by_hand(timesteps, scores):
    """The trapezoid-free area the report uses: each evaluation stands for the steps since the previous one."""
    total, previous = 0.0, 0
    for step, score in zip(timesteps, scores, strict=True):
        total += (step - previous) * score
        previous = step
    return total / timesteps[-1]


def test_pairs_report_the_probability_of_improvement_of_each_pair(tmp_path):
    """P(A > B) of the pairs report, on the final score and on the area, against the formula written out (the share
    of (a, b) run pairs with a > b, ties counted half) on a committed grid, with the areas computed by hand from the
    runs' evaluations; the reading follows the rule: the final score's interval first, then the area's."""
    import shutil

    from sb3_tedqn.compare.report import make_pairs

    grid = shutil.copytree(ROOT / "docs" / "results" / "CartPole-v1-select", tmp_path / "grid")
    result = make_pairs(grid, [("tedqn", "dqn"), ("adqn", "tedqn")], reps=200)
    finals = json.loads((grid / "report.json").read_text())["table"]

    def areas(label):
        out = []
        for seed in json.loads((grid / "grid.json").read_text())["seeds"]:
            saved = json.loads((grid / "runs" / label / f"seed{seed}" / "result.json").read_text())
            out.append(_area_by_hand(saved["timesteps"], np.mean(saved["episode_returns"], axis=1)))
        return out

    for row in result["pairs"]:
        a, b = finals[row["a"]]["finals"], finals[row["b"]]["finals"]
        expected = np.mean([(x > y) + 0.5 * (x == y) for x in a for y in b])
        assert row["point"] == pytest.approx(expected)
        area_a, area_b = areas(row["a"]), areas(row["b"])
        assert row["area_point"] == pytest.approx(np.mean([(x > y) + 0.5 * (x == y) for x in area_a for y in area_b]))
        low, high = row["ci95"]
        assert low <= row["point"] <= high
        a_low, a_high = row["area_ci95"]
        speed = "faster" if a_low > 0.5 else "slower" if a_high < 0.5 else None
        expected_reading = f"{row['a']} better" if low > 0.5 else f"{row['a']} worse" if high < 0.5 else None
        if expected_reading is None:
            expected_reading = f"{row['a']} {speed}" if speed else "tie"
        assert row["reading"].split(",")[0] == expected_reading
    assert "| tedqn | dqn |" in (grid / "pairs.md").read_text()
    with pytest.raises(ValueError, match="no finished run of 'nope'"):
        make_pairs(grid, [("nope", "dqn")])


def test_learning_speed_in_the_report_from_the_evaluations(tmp_path):
    """The report's area and first step at the threshold, against values computed here from each run's evaluations
    of a committed grid; its final-score figures are the committed report's, unchanged by the added measure (the
    area's bootstrap draws come after them). Control: the area is not the final score."""
    import shutil

    from sb3_tedqn.compare.report import make_report

    source = ROOT / "docs" / "results" / "CartPole-v1-confirm"  # two labels: the bootstrap's 2,000 draws are quick
    committed = json.loads((source / "report.json").read_text())
    grid = shutil.copytree(source, tmp_path / "grid")
    report = make_report(grid, reps=2000)
    assert report["intervals"]["iqm"] == committed["intervals"]["iqm"]
    assert report["intervals"]["probability_of_improvement"] == committed["intervals"]["probability_of_improvement"]
    seeds = json.loads((grid / "grid.json").read_text())["seeds"]
    for label, row in report["table"].items():
        areas, firsts = [], []
        for seed in seeds:
            saved = json.loads((grid / "runs" / label / f"seed{seed}" / "result.json").read_text())
            scores = np.mean(saved["episode_returns"], axis=1)
            areas.append(_area_by_hand(saved["timesteps"], scores))
            reached = [step for step, score in zip(saved["timesteps"], scores, strict=True) if score >= 475]
            if reached:
                firsts.append(reached[0])
        assert row["areas"] == pytest.approx(areas)
        assert row["area"]["mean"] == pytest.approx(np.mean(areas))
        assert row["finals"] != pytest.approx(areas)
        if firsts:
            assert row["reach_step_range"] == {"median": np.median(firsts), "min": min(firsts), "max": max(firsts)}
        else:
            assert row["reach_step_range"] is None
    iqm_area = report["intervals"]["iqm_area"]
    assert set(iqm_area) == set(report["table"])
    assert set(report["intervals"]["probability_of_improvement_area"]) == set(report["table"]) - {"tedqn"}
    markdown = (grid / "report.md").read_text()
    assert "| IQM area [95% CI] |" in markdown
    tedqn = iqm_area["tedqn"]
    assert f"| tedqn | {report['table']['tedqn']['area']['mean']:.1f} ± " in markdown
    assert f"{tedqn['point']:.1f} [{tedqn['ci95'][0]:.1f}, {tedqn['ci95'][1]:.1f}]" in markdown


@pytest.mark.parametrize(
    ("final", "area", "expected"),
    [
        ((0.6, 0.9), (0.1, 0.4), "A better, but slower"),
        ((0.6, 0.9), (0.4, 0.6), "A better"),
        ((0.1, 0.4), (0.6, 0.9), "A worse, but faster"),
        ((0.1, 0.4), (0.1, 0.4), "A worse, and slower"),
        ((0.4, 0.6), (0.6, 0.9), "A faster"),
        ((0.4, 0.6), (0.1, 0.4), "A slower"),
        ((0.4, 0.6), (0.45, 0.7), "tie"),
        ((0.5, 0.9), (0.6, 0.9), "A faster"),  # an interval that reaches 0.5 is not above it
    ],
)
def test_the_reading_rule(final, area, expected):
    from sb3_tedqn.compare.report import reading

    assert reading("A", "B", list(final), list(area)) == expected


def test_a_grid_on_a_namespaced_env_id_exports_and_reports(tmp_path, monkeypatch):
    """MinAtar/Breakout-v1: RL Zoo saves the run as MinAtar-Breakout-v1_1/MinAtar-Breakout-v1.zip; the grid finds it,
    exports the run and draws its figures under one file name. Control: looked up under the id itself, as before,
    the finished run has no log folder."""
    from sb3_tedqn.compare import grid as grid_module

    spec = GridSpec(env="MinAtar/Breakout-v1", algos=("dqn",), seeds=(0,), n_timesteps=600, eval_freq=300,
                    eval_episodes=1, q_eval_freq=300, params=("learning_starts:200", "buffer_size:1000"))  # fmt: skip
    [status] = run_grid(spec, tmp_path, workers=1, interval=1)
    assert status["state"] == "done", status
    folder = tmp_path / "runs" / "dqn" / "seed0"
    assert json.loads((folder / "result.json").read_text())["timesteps"] == [300, 600]
    make_report(tmp_path, reps=50)
    assert (tmp_path / "learning_curves_MinAtar-Breakout-v1.png").exists()
    monkeypatch.setattr(grid_module, "zoo_name", lambda env: env)
    with pytest.raises(ValueError, match="no zoo log folder"):
        grid_module.export_result(folder, "dqn", "MinAtar/Breakout-v1")


def test_the_aggregate_over_tasks_is_the_mean_of_each_tasks_probability(tmp_path):
    """P(A > B) over four committed grids as tasks: its point is the mean over the tasks of each task's share of
    (A run, B run) pairs that A wins (ties counting a half), computed here by hand from the runs' result.json; its
    interval holds it. Control: a grid short of seeds is refused, since the matrix needs the same runs a task."""
    import shutil

    from sb3_tedqn.compare.aggregate import make_aggregate

    a, b = "tedqn@layer_norm=true,target_decay=0.2", "dqn"
    names = ["CartPole-v1-adopt-confirm", "Acrobot-v1-adopt-confirm", "MountainCar-v0-adopt-confirm",
             "LunarLander-v3-adopt-confirm"]  # fmt: skip
    grids = [ROOT / "docs" / "results" / name for name in names]

    def finals(grid: Path, label: str) -> list[float]:
        seeds = json.loads((grid / "grid.json").read_text())["seeds"]
        return [float(np.mean(json.loads((grid / "runs" / label / f"seed{s}" / "result.json").read_text())
                              ["episode_returns"][-1])) for s in seeds]  # fmt: skip

    def areas(grid: Path, label: str) -> list[float]:  # the mean of the evaluations (equally spaced from 0)
        seeds = json.loads((grid / "grid.json").read_text())["seeds"]
        return [float(np.mean([np.mean(e) for e in json.loads((grid / "runs" / label / f"seed{s}" / "result.json")
                               .read_text())["episode_returns"]])) for s in seeds]  # fmt: skip

    def share(xs: list[float], ys: list[float]) -> float:
        return float(np.mean([1.0 if x > y else 0.5 if x == y else 0.0 for x in xs for y in ys]))

    shares = [share(finals(grid, a), finals(grid, b)) for grid in grids]
    area_shares = [share(areas(grid, a), areas(grid, b)) for grid in grids]
    result = make_aggregate(grids, [(a, b)], tmp_path, reps=200)
    [row] = result["pairs"]
    assert row["point"] == pytest.approx(np.mean(shares))
    assert row["area_point"] == pytest.approx(np.mean(area_shares)) and row["area_point"] != pytest.approx(row["point"])
    assert row["area_ci95"][0] <= row["area_point"] <= row["area_ci95"][1]
    assert row["ci95"][0] <= row["point"] <= row["ci95"][1] and row["seeds"] == 10
    assert (tmp_path / "aggregate.md").read_text().count(f"| {a} | {b} |") == 1
    assert (tmp_path / "learning_curves.png").stat().st_size > 20_000  # a panel a task: curves, held-out max Q
    # with names, the table and its reading show them; the json keeps the labels (control: the run above, unnamed)
    named = make_aggregate(grids, [(a, b)], tmp_path / "named", reps=200, names={a: "recommended", b: "DQN"})
    table = (tmp_path / "named" / "aggregate.md").read_text()
    assert table.count("| recommended | DQN |") == 1 and a not in table.split("| A | B |")[1]
    assert (named["pairs"][0]["a"], named["pairs"][0]["b"]) == (a, b)
    assert named["pairs"][0]["reading"].startswith("recommended") and row["reading"].startswith(a)
    # control: one grid with a seed's run missing
    short = shutil.copytree(grids[0], tmp_path / "short")
    (short / "runs" / b / "seed39" / "status.json").unlink()
    with pytest.raises(ValueError, match="same number in every task"):
        make_aggregate([grids[1], short], [(a, b)], tmp_path / "refused", reps=50)


def test_value_axes_are_linear_unless_a_run_diverges():
    """A value axis stays linear while every drawn value is within 100 (MinAtar's values, a few units), and turns
    symlog once one line passes it (a diverging run); the control is the same axis with the large line added."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_tedqn.compare.report import value_scale

    fig, (small, large) = plt.subplots(1, 2)
    for axis in (small, large):
        axis.plot([0, 1, 2], [0.05, 1.2, 2.4])
        axis.plot([0, 1, 2], [-3.0, 9.0, 13.0])
    large.plot([0, 1, 2], [5.0, 400.0, 2.0e4])
    value_scale(small)
    value_scale(large)
    assert (small.get_yscale(), large.get_yscale()) == ("linear", "symlog")
    plt.close(fig)


def test_the_aggregate_figure_names_labels_as_asked(tmp_path):
    """`report --aggregate ... --name LABEL NAME`: the figure's legend shows the name given and, for a label without
    one, the label itself (read back from aggregate.json's record of the legend). Control: the same command without
    `--name` shows every label as it is."""
    a, b = "tedqn@layer_norm=true,target_decay=0.2", "dqn"
    grid = ROOT / "docs" / "results" / "MinAtar-Breakout-v1"
    shown = {}
    for case, extra in [("named", ["--name", a, "recommended"]), ("plain", [])]:
        out = tmp_path / case
        command = [sys.executable, "-m", "sb3_tedqn", "report", str(out), "--aggregate", str(grid), "--pair", a, b,
                   "--bootstrap-reps", "20", *extra]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert done.returncode == 0, done.stderr[-2000:]
        shown[case] = json.loads((out / "aggregate.json").read_text())["names"]
        assert (out / "learning_curves.png").stat().st_size > 10_000
    assert shown["named"] == {a: "recommended", b: "dqn"}
    assert shown["plain"] == {a: a, b: b}


def test_a_report_with_a_threshold_of_its_own(tmp_path):
    """`report --threshold X`: the first step at X, for an env with no reward_threshold of its own (MinAtar) or to
    read another score; checked by hand against each run's evaluations (control: the env's own 475 reads another)."""
    import shutil

    grid = shutil.copytree(ROOT / "docs" / "results" / "CartPole-v1-confirm", tmp_path / "grid")
    command = [sys.executable, "-m", "sb3_tedqn", "report", str(grid), "--threshold", "200", "--bootstrap-reps", "50"]
    out = subprocess.run(command, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads((grid / "report.json").read_text())
    seeds = json.loads((grid / "grid.json").read_text())["seeds"]
    for label, row in report["table"].items():
        firsts = []
        for seed in seeds:
            saved = json.loads((grid / "runs" / label / f"seed{seed}" / "result.json").read_text())
            hits = [t for t, s in zip(saved["timesteps"], np.mean(saved["episode_returns"], axis=1), strict=True) if s >= 200]
            firsts += hits[:1]
        assert row["threshold"] == 200 and row["reached"] == len(firsts) and sorted(row["reach_steps"]) == sorted(firsts)
    committed = json.loads((ROOT / "docs" / "results" / "CartPole-v1-confirm" / "report.json").read_text())
    assert all(row["threshold"] == 475 for row in committed["table"].values())
    assert any(committed["table"][k]["reach_steps"] != report["table"][k]["reach_steps"] for k in report["table"])


def test_pairs_of_a_minatar_grid_in_a_process_that_never_registered_minatar(tmp_path, monkeypatch):
    """The pairs and the aggregate of a MinAtar grid read its env's threshold without MinAtar registered first (they
    raised gymnasium's NamespaceNotFound); an env this Python does not know has no threshold rather than an error."""
    import shutil

    import gymnasium as gym

    from sb3_tedqn.compare.report import env_threshold, make_pairs

    pytest.importorskip("minatar")
    for key in [k for k in gym.envs.registry if k.startswith("MinAtar/")]:
        monkeypatch.delitem(gym.envs.registry, key)
    grid = shutil.copytree(ROOT / "docs" / "results" / "MinAtar-Breakout-v1", tmp_path / "grid")
    rec = "tedqn@layer_norm=true,target_decay=0.2"
    row = make_pairs(grid, [(rec, "dqn")], reps=50)["pairs"][0]
    finals = []
    for status in sorted((grid / "runs" / "dqn").glob("seed*/result.json")):
        finals.append(np.mean(json.loads(status.read_text())["episode_returns"][-1]))
    assert row["final_b"]["mean"] == pytest.approx(np.mean(finals)) and row["seeds_b"] == len(finals)
    assert env_threshold("MinAtar/Breakout-v1") is None  # registered now; MinAtar's games have no threshold
    assert env_threshold("CartPole-v1") == 475.0
    assert env_threshold("NoSuchNamespace/NoSuchEnv-v0") is None


def test_the_report_commands_new_options_reach_their_functions(tmp_path):
    """`report --summary ... --candidate --baselines --name` and `report GRID --value-bound` through the command line:
    the summary names the candidate and reads its pairs; the report counts the seeds past the bound (a bound under
    every value: all of them; control, one above every value: none)."""
    import shutil

    from sb3_tedqn.compare.cli import main as compare_main

    rec = "tedqn@layer_norm=true,target_decay=0.2"
    grid = ROOT / "docs" / "results" / "CartPole-v1-adopt-confirm"
    compare_main(["report", str(tmp_path / "summary"), "--summary", str(grid), "--candidate", rec,
                  "--baselines", "dqn", "--name", rec, "recommended"])  # fmt: skip
    summary = json.loads((tmp_path / "summary" / "summary.json").read_text())
    assert summary["candidate"] == rec and summary["names"][rec] == "recommended"
    row = next(r for r in json.loads((grid / "pairs.json").read_text())["pairs"] if r["a"] == rec and r["b"] == "dqn")
    assert summary["tasks"][0]["poi"]["dqn"] == {"point": row["point"], "ci95": row["ci95"]}
    copy = shutil.copytree(ROOT / "docs" / "results" / "MinAtar-Breakout-v1", tmp_path / "grid")
    seeds = len(list((copy / "runs" / "dqn").glob("seed*/result.json")))
    for bound, over in ((-1.0, seeds), (1e6, 0)):
        compare_main(["report", str(copy), "--threshold", "9", "--value-bound", str(bound), "--bootstrap-reps", "50"])
        assert json.loads((copy / "report.json").read_text())["value_bound"] == bound
        text = (copy / "report.md").read_text()
        assert re.search(rf"^\| dqn \| [^|]+ \| {over}/{seeds} \|$", text, re.M), text


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_a_run_stopped_on_a_non_finite_value_keeps_its_evaluations_and_is_not_rerun(tmp_path):
    # a learning rate of 1e30: the first gradient steps after learning_starts overflow the Q-values
    spec = dict(TINY, params=("learning_starts:600", "target_update_interval:50", "learning_rate:1e30"))
    grid = GridSpec(algos=("dqn",), seeds=(0,), **spec)
    [status] = run_grid(grid, tmp_path, workers=1, interval=1)
    assert status["state"] == "non-finite"
    assert "the loss is" in status["reason"] and "gradient step" in status["reason"]
    result = json.loads((tmp_path / "runs" / "dqn" / "seed0" / "result.json").read_text())
    assert result["timesteps"] == [500]  # the evaluation before the stop (eval_freq 500), none after
    assert len(result["episode_returns"][0]) == 2 and result["stopped"] == status["reason"]
    before = statuses_mtime(tmp_path)
    [again] = run_grid(grid, tmp_path, workers=1, interval=1)
    assert again["state"] == "non-finite" and statuses_mtime(tmp_path) == before  # settled: not run again
    # control: the same grid at a finite learning rate finishes, with evaluations to its end
    [finite] = run_grid(GridSpec(algos=("dqn",), seeds=(0,), **TINY), tmp_path / "finite", workers=1, interval=1)
    assert finite["state"] == "done" and "stopped" not in json.loads(
        (tmp_path / "finite" / "runs" / "dqn" / "seed0" / "result.json").read_text()
    )


def test_a_grid_with_no_threshold_says_so_instead_of_no_seed_reached(tmp_path):
    """MinAtar's games have no reward_threshold: the report says "no threshold", not "0/2 reached", and the summary
    draws no "no seed reached it" cross; control: with a threshold, the seeds that reach it are counted."""
    from sb3_tedqn.compare.summary import _first, _first_step

    spec = {"env": "MinAtar/Breakout-v1", "algos": ["dqn"], "seeds": [0, 1], "n_timesteps": None,
            "setting": None, "conf_dir": None, "eval_freq": 500, "eval_episodes": 1, "q_eval_freq": 500,
            "params": [], "checkpoint_freq": None, "code": []}  # fmt: skip
    (tmp_path / "grid.json").write_text(json.dumps(spec))
    for seed, scores in ((0, [1.0, 3.0]), (1, [2.0, 12.0])):
        run = tmp_path / "runs" / "dqn" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "result.json").write_text(json.dumps({"timesteps": [500, 1000], "episode_returns": [[s] for s in scores]}))
        (run / "status.json").write_text(json.dumps({"state": "done"}))
    make_report(tmp_path, reps=50)
    text = (tmp_path / "report.md").read_text()
    assert "no reward threshold" in text and "| no threshold |" in text and "0/2" not in text
    row = json.loads((tmp_path / "report.json").read_text())["table"]["dqn"]
    assert _first(_first_step(row)) == "no threshold"
    make_report(tmp_path, reps=50, threshold=9)  # control
    text = (tmp_path / "report.md").read_text()
    assert "reward threshold 9.0" in text and "| 1/2 |" in text
    row = json.loads((tmp_path / "report.json").read_text())["table"]["dqn"]
    assert _first(_first_step(row)) == "1,000 (1/2)"


@pytest.mark.parametrize("n_tasks", [10, 20, 40])
def test_the_summary_figures_rows_line_up_a_task_a_block(n_tasks, tmp_path):
    """Each task gets a block of rows, one per pair, on the y axis the three panels share; its arms' marks in the
    other panels lie inside its own block, in order. Control: the old layout's row per task (task i at y = i) puts
    a later task's marks inside an earlier task's block."""
    from sb3_tedqn.compare.summary import _blocks, _spread

    tasks = [{"poi": {"dqn": {}, "dqn@layer_norm=true": {}} if i % 3 else {"dqn": {}}} for i in range(n_tasks)]
    blocks = _blocks(tasks)
    starts = list(np.cumsum([0] + [len(task["poi"]) for task in tasks])[:-1])
    assert [start for start, _ in blocks] == starts and [rows for _, rows in blocks] == [len(t["poi"]) for t in tasks]
    for start, rows in blocks:
        marks = _spread(start, rows, 3)
        assert all(start - 0.5 < y < start + rows - 0.5 for y in marks) and marks == sorted(marks)
    old = list(range(n_tasks))  # the old layout: task i's marks around y = i
    assert any(not (start - 0.5 < y < start + rows - 0.5) for y, (start, rows) in zip(old, blocks, strict=True))
