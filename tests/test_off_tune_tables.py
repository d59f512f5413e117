"""The off-tune page's tables for each complete grid are those `benchmarks.off_tune_tables` prints from the
committed reports, and its predictions are read from the page's own table."""

import copy
import json

import pytest

from benchmarks import off_tune_tables
from benchmarks.off_tune import RESULTS, TASKS

PAGE = off_tune_tables.PAGE.read_text()
COMPLETE = [task for task in TASKS.values() if (RESULTS / task.name / "sides.json").exists()]


def section(env: str) -> str:
    """The page's results subsection of a task (from its heading to the next)."""
    start = PAGE.index(f"\n### {env} (complete")
    end = PAGE.find("\n### ", start + 1)
    return PAGE[start : end if end > 0 else None]


def test_the_predictions_are_the_page_table_rows():
    found = off_tune_tables.predictions(PAGE)
    assert len(found) == 11  # ten (task, side) rows and "every cell (30)"
    assert found[("Acrobot-v1", "slow")] == ["0.45 / 0.40", "0.55 / 0.55", "0.40 / 0.35"]
    assert found[("MinAtar Breakout-v1", "fast")] == ["0.60 / 0.55", "0.55 / 0.55", "0.55 / 0.50"]
    assert {side for _, side in found} == {"fast", "slow", "both"}


@pytest.mark.parametrize("task", COMPLETE, ids=[task.env for task in COMPLETE])
def test_each_complete_grids_tables_on_the_page_are_its_reports(task):
    text = section(task.env)
    for table in off_tune_tables.tables(task)[:3]:
        assert table in text, f"this table of {task.env} is not on the page as its reports give it:\n{table}"


def test_control_a_changed_median_or_interval_is_not_on_the_page(tmp_path):
    """The check tells tables apart: one median moved by 0.1, or one interval's end by 0.01, is not found."""
    if not COMPLETE:
        pytest.fail("no complete off-tune grid is committed")
    task = COMPLETE[0]
    report = json.loads((RESULTS / task.name / "sensitivity.json").read_text())
    moved = copy.deepcopy(report)
    moved["rows"][0]["median_final"] += 0.1
    assert off_tune_tables.median_table(moved) not in section(task.env)
    assert off_tune_tables.median_table(report) in section(task.env)
    moved = copy.deepcopy(report)
    over = next(iter(moved["over_cells"].values()))["finals"]
    over["ci95"] = [over["ci95"][0] + 0.01, over["ci95"][1]]
    assert off_tune_tables.over_table(moved) not in section(task.env)


def test_the_verdict_reads_an_interval_touching_half_as_a_tie():
    assert off_tune_tables.verdict({"ci95": [0.5, 0.9]}) == "tie"
    assert off_tune_tables.verdict({"ci95": [0.51, 0.9]}) == "**better**"
    assert off_tune_tables.verdict({"ci95": [0.1, 0.49]}) == "**worse**"


def test_a_minatar_grid_gets_three_rows_and_the_fast_side_only(tmp_path):
    """The MinAtar games have three configurations and no slow side: their tables have the entry, the learning rate
    × 4 and the target period × 1/10, one side's columns with the game's predictions, and the game's predicted
    counts. Built from a committed grid's reports cut to those configurations (the numbers are not MinAtar's)."""
    if not COMPLETE:
        pytest.fail("no complete off-tune grid is committed")
    kept = ("entry", "learning_rate x4", "target_update_interval x0.1")
    report = json.loads((RESULTS / COMPLETE[0].name / "sensitivity.json").read_text())
    report["rows"] = [row for row in report["rows"] if row["config"] in kept]
    report["per_cell"] = {pair: {c: p for c, p in cells.items() if c in kept} for pair, cells in report["per_cell"].items()}
    report["configs"] = 3
    report["works"] = {arm: sum(r["works"] for r in report["rows"] if r["arm"] == arm) for arm in report["works"]}
    sides = json.loads((RESULTS / COMPLETE[0].name / "sides.json").read_text())
    task = TASKS["MinAtar/Breakout-v1"]
    (tmp_path / task.name).mkdir()
    (tmp_path / task.name / "sensitivity.json").write_text(json.dumps(report))
    (tmp_path / task.name / "sides.json").write_text(json.dumps({"fast": sides["fast"]}))
    medians, _, by_side, notes = off_tune_tables.tables(task, tmp_path, PAGE)
    names = [line.split(" | ")[0].removeprefix("| ") for line in medians.splitlines()[2:]]
    assert names == ["entry", "learning rate × 4", "target period × 1/10", "configurations that work"]
    assert medians.splitlines()[-1].endswith(" of 3 |")
    header, _, first, *_ = by_side.splitlines()
    assert header == "| pair | fast side (3 configurations) | predicted |"
    assert first.endswith("| 0.60 / 0.55 |")  # the page's Breakout fast-side prediction for recommended > DQN
    assert "(predicted 2 / 3 / 3)" in notes  # the page's Breakout counts
