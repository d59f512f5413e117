"""The off-tune study's grids (benchmarks/off_tune.py): the labels hold the page's values, and the entry's cells
are the committed grids' runs."""

import json

import pytest
import yaml

from benchmarks.off_tune import ARMS, TASKS, export, seed_entry_cells
from sb3_tedqn.compare.grid import parse_label


@pytest.mark.parametrize("env", list(TASKS))
def test_each_label_changes_one_value_of_the_entry_by_a_multiplier_of_the_page(env):
    task = TASKS[env]
    entry = task.entry()
    pixels = env.startswith("MinAtar")
    expected = {("learning_rate", 4), ("target_update_interval", 0.1)} | (
        set() if pixels else {("learning_rate", 0.25), ("learning_rate", 16), ("target_update_interval", 4)}
    )
    seen = {}
    for label in task.labels():
        _, overrides = parse_label(label)
        changed = {k: v for k, v in overrides.items() if k not in ("layer_norm", "target_decay")}
        name, _, spec = label.partition("@")
        kept = [item for item in spec.split(",") if item and not item.startswith(("learning_rate=", "target_update"))]
        arm = name + ("@" + ",".join(kept) if kept else "")
        assert arm in ARMS
        if not changed:
            continue
        [(key, value)] = changed.items()
        assert isinstance(value, (int, float))  # read back as a number, not a string
        multiplier = round(value / float(entry[key]), 6)
        seen.setdefault((key, multiplier), set()).add(arm)
    assert set(seen) == expected
    assert all(arms == set(ARMS) for arms in seen.values())  # every configuration has the three arms
    assert len(task.labels()) == 3 * (1 + len(expected))


def test_the_entry_cells_are_copied_from_the_reference_grid_and_exported(tmp_path):
    task = TASKS["CartPole-v1"]
    assert seed_entry_cells(task, tmp_path / "out") == 15
    assert seed_entry_cells(task, tmp_path / "out") == 0  # once
    copied = tmp_path / "out" / task.name / "runs" / "dqn" / "seed30" / "result.json"
    from benchmarks.off_tune import RESULTS

    assert copied.read_text() == (RESULTS / task.reference / "runs" / "dqn" / "seed30" / "result.json").read_text()
    (tmp_path / "out" / task.name / "grid.json").write_text(json.dumps({"env": task.env}))
    running = tmp_path / "out" / task.name / "runs" / "dqn@learning_rate=0.0092" / "seed30"
    running.mkdir(parents=True)
    (running / "status.json").write_text(json.dumps({"state": "running"}))
    assert export(task, tmp_path / "out", tmp_path / "docs") == 15  # the running one is left out
    assert not (tmp_path / "docs" / task.name / "runs" / "dqn@learning_rate=0.0092").exists()
    exported = yaml.safe_load((tmp_path / "docs" / task.name / "grid.json").read_text())
    assert exported["env"] == task.env


def test_an_export_names_the_code_of_the_runs_it_holds(tmp_path):
    """A grid still running has no ``code`` in its grid.json (compare writes it at the end); the export's names the
    code versions of the settled runs it copied, each once; control: a run still going adds none."""
    task = TASKS["CartPole-v1"]
    seed_entry_cells(task, tmp_path / "out")
    out = tmp_path / "out" / task.name
    (out / "grid.json").write_text(json.dumps({"env": task.env}))
    new = {"version": "9.9.9", "commit": "f" * 40}
    for seed, state in ((30, "done"), (31, "non-finite"), (32, "running")):
        run = out / "runs" / "dqn@learning_rate=0.0092" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "result.json").write_text("{}")
        (run / "status.json").write_text(json.dumps({"state": state, "code": {**new, "seed": seed}}))
    assert export(task, tmp_path / "out", tmp_path / "docs") == 17
    entry_codes = []
    for status in sorted(out.glob("runs/*/seed*/status.json")):
        code = json.loads(status.read_text())["code"]
        if "seed" not in code and code not in entry_codes:
            entry_codes.append(code)
    assert entry_codes  # the copied entry cells name their code
    codes = json.loads((tmp_path / "docs" / task.name / "grid.json").read_text())["code"]
    assert sorted(map(json.dumps, codes)) == sorted(map(json.dumps, [*entry_codes, {**new, "seed": 30}, {**new, "seed": 31}]))
    assert json.loads((out / "grid.json").read_text()) == {"env": task.env}  # the running grid's own is left alone


def test_a_new_machine_goes_on_from_the_committed_runs(tmp_path):
    """--restore copies a grid's committed runs into an empty --out (and not over runs it holds), so that `compare`
    counts them as done; control: a run still going is neither exported nor restored."""
    from benchmarks.off_tune import restore

    task = TASKS["CartPole-v1"]
    seed_entry_cells(task, tmp_path / "old")
    (tmp_path / "old" / task.name / "grid.json").write_text(json.dumps({"env": task.env}))
    assert export(task, tmp_path / "old", tmp_path / "committed") == 15
    assert restore(task, tmp_path / "committed", tmp_path / "new") == 15
    assert restore(task, tmp_path / "committed", tmp_path / "new") == 0  # not over what it holds
    restored = tmp_path / "new" / task.name / "runs" / "dqn" / "seed31" / "status.json"
    assert json.loads(restored.read_text())["state"] == "done"


def test_the_reports_use_the_page_thresholds_and_wait_for_a_complete_grid(tmp_path, capsys):
    """--report renders a grid only once all its runs are settled, with the threshold its page gives; control: a
    grid with one run missing is named partial and gets no report command."""
    import re
    import shutil

    from benchmarks.off_tune import RESULTS, report

    page = (RESULTS.parent / "off-tune.md").read_text()
    sentence = re.search(r"the same as in the committed grids: (.*?)\.\n", page, re.S).group(1).replace("\n", " ")
    written = {name: float(value.replace("−", "-")) for name, value in re.findall(r"([\w-]+) (−?\d+)", sentence)}
    for env, task in TASKS.items():
        name = env.removeprefix("MinAtar/").removesuffix("-v1") if env.startswith("MinAtar/") else env
        assert task.threshold == written[name], env
    assert TASKS["CartPole-v1"].value_bound() == pytest.approx(1 / (1 - 0.99))  # r_max 1, gamma 0.99
    assert TASKS["MountainCar-v0"].value_bound() == 0  # every reward is -1: no true value is above 0

    task = TASKS["CartPole-v1"]
    shutil.copytree(RESULTS / task.name / "runs", tmp_path / task.name / "runs")
    assert task.settled(tmp_path) == task.size() == 90
    assert report(["CartPole-v1"], tmp_path, dry=True) == 0
    printed = capsys.readouterr().out
    assert "90/90 runs settled\n" in printed
    assert f"report {tmp_path / task.name} --sensitivity learning_rate target_update_interval --threshold 475 " in printed
    assert "--value-bound 100" in printed
    assert "benchmarks.off_tune_rule" not in printed and "--grids" not in printed  # five tasks to go: no rule yet
    import benchmarks.off_tune as off_tune

    with pytest.MonkeyPatch.context() as patch:  # a study of this one task: it is complete, so the rule follows
        patch.setattr(off_tune, "TASKS", {"CartPole-v1": task})
        assert report(["CartPole-v1"], tmp_path, dry=True) == 0
        printed = capsys.readouterr().out
        assert f"--grids {tmp_path / task.name}" in printed
        assert f"-m benchmarks.off_tune_rule {tmp_path}\n" in printed
    shutil.rmtree(tmp_path / task.name / "runs" / "dqn" / "seed30")
    assert report(["CartPole-v1"], tmp_path, dry=True) == 0
    printed = capsys.readouterr().out
    assert "89/90 runs settled, partial: no report" in printed and "sb3-tedqn report" not in printed


def test_the_p_on_each_side_is_over_that_sides_configurations_only(tmp_path):
    """sides.md's P(A > B) on the fast side (learning rate × 4 and × 16, target period × 1/10) and on the slow side
    (× 1/4 and × 4), against a plain count over seed pairs; control: the entry, where A always wins, is on neither
    side (counted in, it would move both points)."""
    import numpy as np

    from benchmarks.off_tune import PAIRS, side, sides

    task = TASKS["CartPole-v1"]
    configs = ["entry", "learning_rate x0.25", "learning_rate x4", "learning_rate x16", "target_update_interval x0.1",
               "target_update_interval x4"]  # fmt: skip
    rng = np.random.default_rng(0)
    cells = {config: {arm: {"finals": rng.integers(0, 5, 5).astype(float).tolist(),
                            "areas": rng.normal(size=5).tolist()} for arm in ARMS} for config in configs}  # fmt: skip
    a, b = PAIRS[0]
    cells["entry"][a]["finals"], cells["entry"][b]["finals"] = [9.0] * 5, [0.0] * 5
    (tmp_path / task.name).mkdir()
    (tmp_path / task.name / "sensitivity.json").write_text(json.dumps({"cells": cells}))

    def plain(chosen, a, b, measure):  # P(a > b) per configuration, ties counted half, averaged over them
        per = []
        for config in chosen:
            x, y = cells[config][a][measure], cells[config][b][measure]
            per.append(sum((xi > yj) + 0.5 * (xi == yj) for xi in x for yj in y) / (len(x) * len(y)))
        return sum(per) / len(per)

    expected = {"fast": configs[2:5], "slow": [configs[1], configs[5]]}
    assert {config: side(config) for config in configs} == {"entry": None, **dict.fromkeys(expected["fast"], "fast"),
                                                           **dict.fromkeys(expected["slow"], "slow")}  # fmt: skip
    found = sides(task, tmp_path, reps=200)
    for name, chosen in expected.items():
        assert found[name]["configs"] == chosen
        for pa, pb in PAIRS:
            for measure in ("finals", "areas"):
                assert found[name][f"{pa} > {pb}"][measure]["point"] == pytest.approx(plain(chosen, pa, pb, measure))
        with_entry = plain(["entry", *chosen], a, b, "finals")
        assert abs(with_entry - found[name][f"{a} > {b}"]["finals"]["point"]) > 0.05


def test_the_page_above_its_results_is_as_committed_before_the_first_run():
    """docs/off-tune.md above its `---` (design, predictions, rule) is the text of the commit its new runs ran from
    (named in the grids' grid.json), not edited since; control: the part compared holds the rule and the
    predictions, and the results below it are not part of it."""
    import subprocess
    import warnings

    from benchmarks.off_tune import RESULTS
    from tests.test_reproduce_cells import family_commit

    page = (RESULTS.parent / "off-tune.md").read_text()
    head, _, results = page.partition("\n---\n")
    assert "## The rule (written first)" in head and "## Predictions (before the runs)" in head and "## Results" in results
    commit = family_commit("off-tune")
    shown = subprocess.run(["git", "show", f"{commit}:docs/off-tune.md"], cwd=RESULTS.parents[1],
                           capture_output=True, text=True)  # fmt: skip
    if shown.returncode != 0:  # not a git checkout with that commit (a source tarball)
        warnings.warn(f"the page's text at {commit[:12]} could not be read ({shown.stderr.strip()}): not checked",
                      stacklevel=1)  # fmt: skip
        return
    assert shown.stdout.partition("\n---\n")[0] == head, f"docs/off-tune.md above its --- differs from {commit[:12]}'s"
