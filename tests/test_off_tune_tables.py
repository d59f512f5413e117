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
