"""The off-tune study's rule (benchmarks/off_tune_rule.py) on reports made up to hit each of its cases, and on the
committed grids' reports."""

import json
import shutil

import pytest

from benchmarks import off_tune_rule
from benchmarks.off_tune import PAIRS, RESULTS, TASKS
from sb3_tedqn.compare.sensitivity import make_sensitivity_aggregate

A, B = PAIRS[0]  # the recommended setting > DQN
KEY = f"{A} > {B}"
CONFIGS = ("entry", "learning_rate x4", "target_update_interval x4")


def p(lo, hi):
    return {"point": (lo + hi) / 2, "ci95": [lo, hi], "cells": 3, "seeds": 5}


def reports(task_ps, over, works, cell_ps=None, slow=None):
    """An aggregate and each task's report and sides: ``task_ps`` env -> (lo, hi) of the task's P, ``works`` env ->
    (A's count, B's count), ``cell_ps`` env -> config -> (lo, hi), ``slow`` env -> (lo, hi) of the slow side's P."""
    aggregate = {"over_cells": {KEY: {"finals": p(*over)}},
                 "tasks": [{"env": env, "configs": 3, "works": {A: works[env][0], B: works[env][1]},
                            "p": {KEY: p(*ci)}} for env, ci in task_ps.items()]}  # fmt: skip
    grids, sides = {}, {}
    for env in task_ps:
        cells = (cell_ps or {}).get(env, {})
        grids[env] = {"per_cell": {KEY: {c: {"finals": p(*cells.get(c, (0.4, 0.9)))} for c in CONFIGS}},
                      "rows": [{"config": c, "arm": arm, "works": True} for c in CONFIGS for arm in (A, B)]}  # fmt: skip
        sides[env] = {"fast": {KEY: {"finals": p(0.4, 0.9)}}, "slow": {KEY: {"finals": p(*(slow or {}).get(env, (0.4, 0.9)))}}}
    return aggregate, grids, sides


def test_all_three_hold_the_guide_may_say_it_keeps_dqn_working():
    decision = off_tune_rule.apply_rule(*reports({"T1": (0.55, 0.8), "T2": (0.45, 0.7)}, (0.56, 0.7),
                                                 {"T1": (2, 1), "T2": (3, 3)}), A, B)  # fmt: skip
    assert decision["holds"] == {"a": True, "b": True, "c": True}
    assert decision["says"] == "recommended keeps DQN working off its tuned values"


def test_an_interval_touching_half_is_a_tie_not_a_win_nor_a_loss():
    """Control on the bounds: [0.5, x] is not wholly above 0.5 and [x, 0.5] is not wholly below."""
    decision = off_tune_rule.apply_rule(*reports({"T1": (0.3, 0.5)}, (0.5, 0.7), {"T1": (1, 1)}), A, B)
    assert decision["holds"] == {"a": False, "b": True, "c": True}
    assert decision["says"] == "recommended is as safe as DQN off the tuned values, not safer"


def test_a_task_wholly_below_half_is_named_with_its_side_and_configurations():
    decision = off_tune_rule.apply_rule(*reports(
        {"T1": (0.6, 0.9), "T2": (0.1, 0.4)}, (0.52, 0.7), {"T1": (2, 1), "T2": (2, 2)},
        cell_ps={"T2": {"target_update_interval x4": (0.0, 0.2)}}, slow={"T2": (0.05, 0.3)}), A, B)  # fmt: skip
    assert decision["holds"] == {"a": True, "b": False, "c": True}  # (a) holds, yet (b) decides
    [lost] = decision["lost"]
    assert (lost["env"], lost["sides"], lost["configs"]) == ("T2", ["slow"], ["target_update_interval x4"])
    assert decision["says"] == (
        "recommended lost to DQN off the tuned values on T2 (slow side; configurations target_update_interval x4)"
    )


def test_fewer_working_configurations_withholds_the_claim():
    decision = off_tune_rule.apply_rule(*reports({"T1": (0.55, 0.8), "T2": (0.45, 0.7)}, (0.56, 0.7),
                                                 {"T1": (2, 1), "T2": (2, 3)}), A, B)  # fmt: skip
    assert decision["holds"] == {"a": True, "b": True, "c": False}
    assert decision["fewer"] == [{"env": "T2", A: 2, B: 3, "configs": 3}]
    assert decision["says"].startswith("no claim: (c) fails") and "on T2 " in decision["says"]


def test_on_the_committed_reports_the_rule_waits_for_every_task(tmp_path, monkeypatch):
    """From the committed complete grids' reports: with fewer than the page's six tasks, no decision (control);
    with the study narrowed to them, each pair's (a), (b) and (c) as read plainly from the reports."""
    complete = [task for task in TASKS.values() if (RESULTS / task.name / "sides.json").exists()]
    if not complete:
        pytest.fail("no complete off-tune grid is committed")
    for task in complete:
        (tmp_path / task.name).mkdir()
        for name in ("sensitivity.json", "sides.json"):
            shutil.copy(RESULTS / task.name / name, tmp_path / task.name / name)
    make_sensitivity_aggregate([str(tmp_path / t.name) for t in complete], tmp_path / "off-tune", list(PAIRS), {}, 200)
    if len(complete) < len(TASKS):
        with pytest.raises(ValueError, match="the rule waits for every task"):
            off_tune_rule.decide(tmp_path)
        monkeypatch.setattr(off_tune_rule, "TASKS", {task.env: task for task in complete})
    decisions = off_tune_rule.decide(tmp_path)
    aggregate = json.loads((tmp_path / "off-tune" / "sensitivity.json").read_text())
    for (a, b), decision in zip(PAIRS, decisions, strict=True):
        key = f"{a} > {b}"
        assert decision["holds"]["a"] == (aggregate["over_cells"][key]["finals"]["ci95"][0] > 0.5)
        grids = [json.loads((tmp_path / t.name / "sensitivity.json").read_text()) for t in complete]
        assert decision["holds"]["b"] == all(g["over_cells"][key]["finals"]["ci95"][1] >= 0.5 for g in grids)
        assert decision["holds"]["c"] == all(g["works"][a] >= g["works"][b] for g in grids)
    text = off_tune_rule.write(decisions, tmp_path / "off-tune")
    assert text.count("\n| ") == 1 + len(PAIRS)  # the header and one row a pair
