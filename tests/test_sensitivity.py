"""The sensitivity report of a sweep (``sb3-tedqn report --sensitivity``), on a grid's files written here."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sb3_tedqn.compare.sensitivity import make_sensitivity, make_sensitivity_aggregate

LR4 = "learning_rate=0.0092"  # four times the CartPole-v1 entry's 0.0023
SEEDS = (0, 1, 2, 3, 4)


def write_grid(out, finals, stopped=()):
    """A CartPole-v1 grid of labels -> five seeds' final scores (the first evaluation is half the final)."""
    spec = {"env": "CartPole-v1", "algos": list(finals), "seeds": list(SEEDS), "n_timesteps": None, "setting": None,
            "conf_dir": None, "eval_freq": 5000, "eval_episodes": 2, "q_eval_freq": 5000, "params": [],
            "checkpoint_freq": None, "code": []}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "grid.json").write_text(json.dumps(spec))
    for label, scores in finals.items():
        for seed, final in zip(SEEDS, scores, strict=True):
            run = out / "runs" / label / f"seed{seed}"
            run.mkdir(parents=True)
            result = {"timesteps": [5000, 10000], "episode_returns": [[final / 2, final / 2], [final, final]]}
            state = "done"
            if (label, seed) in stopped:
                result = {"timesteps": [5000], "episode_returns": [[final / 2, final / 2]], "stopped": "the loss is nan"}
                state = "non-finite"
            (run / "result.json").write_text(json.dumps(result))
            (run / "status.json").write_text(json.dumps({"state": state}))


def p_improvement(a, b):
    """P(A > B) written plainly: the share of (a, b) pairs with a > b, ties counting a half."""
    return float(np.mean([[1.0 if x > y else 0.5 if x == y else 0.0 for y in b] for x in a]))


FINALS = {
    "dqn": [500, 480, 490, 500, 470],
    "tedqn": [500, 500, 490, 495, 500],
    f"dqn@{LR4}": [480, 490, 500, 476, 300],
    f"tedqn@{LR4}": [100, 120, 480, 90, 500],  # made to fail here: median 120
}


def test_an_arm_that_fails_on_one_configuration_works_on_the_others_only(tmp_path):
    write_grid(tmp_path, FINALS)
    report = make_sensitivity(tmp_path, ("learning_rate",), [("tedqn", "dqn")], names={}, reps=200)
    works = {(row["config"], row["arm"]): row["works"] for row in report["rows"]}
    assert works == {("entry", "dqn"): True, ("entry", "tedqn"): True,
                     ("learning_rate x4", "dqn"): True, ("learning_rate x4", "tedqn"): False}  # fmt: skip
    assert report["works"] == {"dqn": 2, "tedqn": 1}
    medians = {(row["config"], row["arm"]): row["median_final"] for row in report["rows"]}
    assert medians[("learning_rate x4", "tedqn")] == 120
    cell = report["per_cell"]["tedqn > dqn"]
    assert cell["entry"]["finals"]["point"] == pytest.approx(p_improvement(FINALS["tedqn"], FINALS["dqn"]))
    lr4 = p_improvement(FINALS[f"tedqn@{LR4}"], FINALS[f"dqn@{LR4}"])
    assert cell["learning_rate x4"]["finals"]["point"] == pytest.approx(lr4)
    over = report["over_cells"]["tedqn > dqn"]["finals"]
    assert over["point"] == pytest.approx((p_improvement(FINALS["tedqn"], FINALS["dqn"]) + lr4) / 2)
    assert over["ci95"][0] <= over["point"] <= over["ci95"][1] and over["cells"] == 2
    # the area (each evaluation's mean over the run: (final / 2 + final) / 2) is not the final score
    areas = [0.75 * f for f in FINALS[f"tedqn@{LR4}"]], [0.75 * f for f in FINALS[f"dqn@{LR4}"]]
    assert cell["learning_rate x4"]["areas"]["point"] == pytest.approx(p_improvement(*areas))
    text = (tmp_path / "sensitivity.md").read_text()
    assert "| learning_rate x4 | tedqn | 5 | 120.0 |" in text and "tedqn 1 of 2" in text
    assert (tmp_path / "sensitivity.png").stat().st_size > 0


def test_a_run_stopped_on_a_non_finite_value_scores_the_floor_after_its_stop(tmp_path):
    finals = {**FINALS, f"tedqn@{LR4}": [480, 490, 500, 480, 500]}
    write_grid(tmp_path, finals, stopped={(f"tedqn@{LR4}", 0), (f"tedqn@{LR4}", 1), (f"tedqn@{LR4}", 3)})
    report = make_sensitivity(tmp_path, ("learning_rate",), [("tedqn", "dqn")], names={}, reps=200)
    floor = min(min(f) / 2 for f in finals.values())  # the lowest evaluation mean of the grid: 150
    assert report["floor"] == floor
    row = next(r for r in report["rows"] if r["arm"] == "tedqn" and r["config"] == "learning_rate x4")
    assert row["stopped"] == 3 and row["median_final"] == floor and not row["works"]
    scored = [floor, floor, 500, floor, 500]
    cell = report["per_cell"]["tedqn > dqn"]["learning_rate x4"]
    assert cell["finals"]["point"] == pytest.approx(p_improvement(scored, finals[f"dqn@{LR4}"]))
    # control: with the runs not stopped, the same scores work
    write_grid(tmp_path / "control", finals)
    control = make_sensitivity(tmp_path / "control", ("learning_rate",), [("tedqn", "dqn")], names={}, reps=200)
    assert control["works"]["tedqn"] == 2


def test_the_aggregate_is_over_every_grids_configurations(tmp_path):
    write_grid(tmp_path / "a", FINALS)
    other = {label: [f - 10 * i for i, f in enumerate(scores)] for label, scores in FINALS.items()}
    write_grid(tmp_path / "b", {**other, "tedqn": [400, 400, 400, 400, 400]})
    for grid in ("a", "b"):
        make_sensitivity(tmp_path / grid, ("learning_rate",), [("tedqn", "dqn")], names={}, reps=200)
    summary = make_sensitivity_aggregate([str(tmp_path / "a"), str(tmp_path / "b")], tmp_path / "all",
                                         [("tedqn", "dqn")], names={"tedqn": "TEDQN"}, reps=200)  # fmt: skip
    cells = [(FINALS["tedqn"], FINALS["dqn"]), (FINALS[f"tedqn@{LR4}"], FINALS[f"dqn@{LR4}"]),
             ([400] * 5, other["dqn"]), (other[f"tedqn@{LR4}"], other[f"dqn@{LR4}"])]  # fmt: skip
    expected = np.mean([p_improvement(a, b) for a, b in cells])
    assert summary["over_cells"]["tedqn > dqn"]["finals"]["point"] == pytest.approx(expected)
    assert summary["over_cells"]["tedqn > dqn"]["finals"]["cells"] == 4
    areas = np.mean([p_improvement([0.75 * x for x in a], [0.75 * y for y in b]) for a, b in cells])
    assert summary["over_cells"]["tedqn > dqn"]["areas"]["point"] == pytest.approx(areas)
    assert [task["p"]["tedqn > dqn"]["cells"] for task in summary["tasks"]] == [2, 2]
    assert "P(TEDQN > dqn)" in (tmp_path / "all" / "sensitivity.md").read_text()


def test_the_command_and_its_errors(tmp_path):
    write_grid(tmp_path, FINALS)
    command = [sys.executable, "-m", "sb3_tedqn", "report", str(tmp_path), "--sensitivity", "learning_rate",
               "--bootstrap-reps", "100"]  # fmt: skip
    missing = subprocess.run(command, capture_output=True, text=True)
    assert missing.returncode == 2 and "needs at least one --pair" in missing.stderr
    wrong = subprocess.run([*command, "--pair", "ddqn", "dqn"], capture_output=True, text=True)
    assert wrong.returncode == 2 and "the grid's arms are dqn, tedqn" in wrong.stderr
    done = subprocess.run([*command, "--pair", "tedqn", "dqn"], capture_output=True, text=True)
    assert done.returncode == 0 and "Configurations that work: dqn 2 of 2, tedqn 1 of 2" in done.stdout


def test_the_aggregate_weighs_each_configuration_alike_where_grids_have_different_numbers(tmp_path):
    """As the off-tune study's MinAtar grids (3 configurations) beside the low-dimensional ones (6): the aggregate's
    P is the mean over every cell, not the mean of each task's P (control: the two differ on these grids)."""
    lr16 = "learning_rate=0.0368"
    dqn16, tedqn16 = [200, 220, 240, 260, 280], [300] * 5  # grid a's third configuration
    b = {"dqn": [500, 500, 490, 480, 500], "tedqn": [100, 120, 130, 110, 140]}  # grid b: the entry only
    write_grid(tmp_path / "a", {**FINALS, f"dqn@{lr16}": dqn16, f"tedqn@{lr16}": tedqn16})
    write_grid(tmp_path / "b", b)
    for grid in ("a", "b"):
        make_sensitivity(tmp_path / grid, ("learning_rate",), [("tedqn", "dqn")], names={}, reps=200)
    summary = make_sensitivity_aggregate([str(tmp_path / "a"), str(tmp_path / "b")], tmp_path / "all",
                                         [("tedqn", "dqn")], names={}, reps=200)  # fmt: skip
    a_cells = [p_improvement(FINALS["tedqn"], FINALS["dqn"]), p_improvement(FINALS[f"tedqn@{LR4}"], FINALS[f"dqn@{LR4}"]),
               p_improvement(tedqn16, dqn16)]  # fmt: skip
    b_cells = [p_improvement(b["tedqn"], b["dqn"])]
    per_cell = np.mean(a_cells + b_cells)
    per_task = np.mean([np.mean(a_cells), np.mean(b_cells)])
    assert abs(per_cell - per_task) > 0.05  # control: the weighting is visible on these grids
    over = summary["over_cells"]["tedqn > dqn"]["finals"]
    assert over["point"] == pytest.approx(per_cell) and over["cells"] == 4
    assert [task["configs"] for task in summary["tasks"]] == [3, 1]
    task_points = [task["p"]["tedqn > dqn"]["point"] for task in summary["tasks"]]
    assert task_points == pytest.approx([np.mean(a_cells), np.mean(b_cells)])
