"""
The code that ships trains as the code of the committed grids that studies reuse or that span code changes.

Three sets of grids, each run from one commit (recorded in its grids' ``grid.json``): the MinAtar study's five games
(``docs/results/MinAtar-<Game>-v1``) and the adopt-blind confirmation's four grids (``docs/results/<task>-adopt-
confirm``), whose seeds 0–4 and 30–34 are the off-tune study's entry cells; and the off-tune study's own grids
(``docs/results/<task>-off-tune``), whose new runs ran from the commit of their page. A whole cell takes minutes to
half an hour, so what is rerun here is a short cell of a grid: its own settings (entry, evaluation episodes
aside, the Q diagnostic), its arms, one of its seeds, a short budget. Its ``result.json`` (every evaluation, every
episode end, every Q diagnostic) must equal, bit for bit, the same short cell run from the grids' commit,
committed under ``reproductions/<machine>/short/`` beside the grid. A change to the training path that alters any
number (the lean forward passes, the optimizer step, the ensemble's target, LayerNorm, the diagnostic) fails
here; the grids then need rerunning.

As for the CartPole-v1 reproduction (``test_reproduce_grid``), bit-identity holds only on the kind of processor
that recorded it. On a kind with no recording the rerun passes if it equals a recorded kind's; otherwise the test
checks that the same short cell run twice gives the same numbers, and skips, naming the machine. A kind whose
recording predates an arm of its short cell is checked on the arms it holds, and the test warns of the rest. A
recording for another kind comes from the grids' commit: this file run by the Python of an environment installed
from a worktree of that commit (``record`` refuses other code), from this checkout's root:

    <worktree>/.venv/bin/python tests/test_reproduce_cells.py --record minatar
    <worktree>/.venv/bin/python tests/test_reproduce_cells.py --record adopt-confirm
    <worktree>/.venv/bin/python tests/test_reproduce_cells.py --record off-tune
"""

import json
import re
import shutil
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

from sb3_tedqn.compare import GridSpec, run_grid
from sb3_tedqn.compare.provenance import code_version, machine, machine_name

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
RECOMMENDED = "tedqn@layer_norm=true,target_decay=0.2"
ARMS = ("dqn", "dqn@layer_norm=true", RECOMMENDED)


@dataclass(frozen=True)
class Short:
    """A short cell of a committed grid: its arms, one seed, ``n_timesteps`` env steps, evaluated twice."""

    grid: str
    labels: tuple[str, ...]
    seed: int
    n_timesteps: int
    family: str  # the set of grids that ran from one commit
    settings: str = ""  # the committed grid whose grid.json gives the settings, where not the grid's own

    @property
    def folder(self) -> Path:
        return RESULTS / self.grid

    def spec(self) -> GridSpec:
        saved = json.loads((RESULTS / (self.settings or self.grid) / "grid.json").read_text())
        half = self.n_timesteps // 2
        return GridSpec(
            env=saved["env"], algos=self.labels, seeds=(self.seed,), n_timesteps=self.n_timesteps,
            setting=saved["setting"], eval_freq=half, eval_episodes=3, q_eval_freq=half, params=tuple(saved["params"]),
        )  # fmt: skip


#: family -> the grids that ran from its one commit
FAMILIES = {
    "minatar": tuple(f"MinAtar-{game}-v1" for game in ("Asterix", "Breakout", "Freeway", "Seaquest", "SpaceInvaders")),
    "adopt-confirm": tuple(
        f"{task}-adopt-confirm" for task in ("CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3")
    ),
}
#: the grids whose runs were reused in a family's grids: their commits are not the family's own
REUSED = {"off-tune": ("minatar", "adopt-confirm")}
FAMILIES["off-tune"] = tuple(f"{task}-off-tune" for task in ("CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3",
                                                              "MinAtar-Breakout-v1", "MinAtar-Asterix-v1"))  # fmt: skip
SHORTS = (
    Short("MinAtar-Breakout-v1", ARMS, 0, 10_000, "minatar"),  # 1,250 gradient steps
    Short("CartPole-v1-adopt-confirm", ARMS, 30, 3_000, "adopt-confirm"),
    Short("MountainCar-v0-adopt-confirm", ARMS, 30, 3_000, "adopt-confirm"),
    Short("Acrobot-v1-adopt-confirm", ARMS, 30, 2_000, "adopt-confirm"),
    Short("LunarLander-v3-adopt-confirm", ARMS, 30, 2_000, "adopt-confirm"),
    # the off-tune study's new runs (its entry cells are the adopt-confirm and MinAtar grids' own)
    Short(
        "CartPole-v1-off-tune", ("dqn@learning_rate=0.0092", f"{RECOMMENDED},target_update_interval=10"), 30, 3_000, "off-tune"
    ),
    # the conv network's new configurations; the grid's setting is its entry's, the MinAtar grid's (a test holds it)
    Short(
        "MinAtar-Breakout-v1-off-tune",
        ("dqn@learning_rate=0.001", f"{RECOMMENDED},target_update_interval=100"),
        0,
        10_000,
        "off-tune",
        settings="MinAtar-Breakout-v1",
    ),
)


@pytest.mark.parametrize("short", [short for short in SHORTS if short.settings], ids=lambda short: short.grid)
def test_a_short_cell_read_from_another_grid_has_that_grids_settings(short):
    """A short cell whose settings come from another grid (its entry's) stands for its own grid only while that
    grid's committed settings are the same."""
    own = short.folder / "grid.json"
    source = json.loads((RESULTS / short.settings / "grid.json").read_text())
    keys = ("env", "setting", "params", "conf_dir")
    if own.exists():  # once the grid runs: its setting must be the one the short cell was recorded with
        saved = json.loads(own.read_text())
        assert {k: saved.get(k) for k in keys} == {k: source.get(k) for k in keys}, (short.grid, short.settings)
    from benchmarks.off_tune import TASKS  # here, not above: `--record` runs this file with the grids' code

    # and before: the grid's planned command runs the same env and setting, with nothing more
    task = next(task for task in TASKS.values() if task.name == short.grid)
    assert task.env == source["env"] and task.reference == short.settings and not source["params"]
    command = task.command(Path("runs"))
    assert command[command.index("--setting") + 1] == source["setting"], command


def folder_name(record: dict) -> str:
    """A machine record as a folder name (the CartPole-v1 reproductions' form)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", machine_name(record))


def family_commit(family: str) -> str:
    """The commit every grid of a family ran from (one, recorded in each grid.json that is committed), less the
    commits of the grids whose runs it reused."""
    commits = {code["commit"] for grid in FAMILIES[family] if (RESULTS / grid / "grid.json").exists()
               for code in json.loads((RESULTS / grid / "grid.json").read_text()).get("code", [])}  # fmt: skip
    commits -= {family_commit(reused) for reused in REUSED.get(family, ())}
    assert len(commits) == 1, (family, commits)
    return commits.pop()


def run_short(short: Short, out: Path) -> dict[str, dict]:
    """Each arm's ``result.json`` of the short cell, run through the grid machinery under ``out``."""
    statuses = run_grid(short.spec(), out, workers=2)
    failed = [status for status in statuses if status["state"] != "done"]
    logs = [Path(status["log"]).read_text()[-3000:] for status in failed if Path(status.get("log", "")).is_file()]
    assert not failed, (failed, logs)
    return {label: json.loads((out / "runs" / label / f"seed{short.seed}" / "result.json").read_text())
            for label in short.labels}  # fmt: skip


def recordings(short: Short) -> dict[str, Path]:
    """Each recorded kind of processor's folder of the short cell."""
    return {folder.parent.name: folder for folder in sorted(short.folder.glob("reproductions/*/short"))}


def recorded(short: Short, folder: Path) -> dict[str, dict]:
    """The short cell's arms that a recording holds (one made before an arm joined the short cell lacks it)."""
    return {label: json.loads((folder / label / f"seed{short.seed}" / "result.json").read_text())
            for label in short.labels if (folder / label / f"seed{short.seed}" / "result.json").is_file()}  # fmt: skip


@pytest.mark.ci  # each a few short runs side by side, up to half a minute; .ci/run runs them after `make test`
@pytest.mark.parametrize("short", SHORTS, ids=[short.grid for short in SHORTS])
def test_a_short_cell_of_a_reused_grid_is_reproduced_bit_for_bit(short, tmp_path):
    results = run_short(short, tmp_path / "run")
    # control: the comparison tells runs apart (the arms' numbers differ)
    assert results[short.labels[0]]["q"] != results[short.labels[-1]]["q"]
    here = machine_name(machine())
    own = recordings(short).get(folder_name(machine()))
    unchecked = set(short.labels)
    if own is not None:  # this kind has a recording from the grids' commit: it must hold bit for bit
        for label, committed in recorded(short, own).items():
            hint = f"{label}, compared with {own.relative_to(ROOT)}; this machine: {here}"
            assert results[label].keys() == committed.keys(), hint
            for key in committed:
                assert results[label][key] == committed[key], f"{key} differs from the grids' code ({hint})"
            unchecked.discard(label)
    for folder in recordings(short).values():  # as a recorded kind
        unchecked -= {label for label, committed in recorded(short, folder).items() if results[label] == committed}
    if not unchecked:
        return
    if unchecked != set(short.labels):  # some arms were checked bit for bit: say which were not
        warnings.warn(
            f"{short.grid}: {', '.join(sorted(unchecked))} not checked bit for bit on this kind of processor "
            f"({here}): its recording lacks them and no other kind's matches; record them with "
            f"`<worktree>/.venv/bin/python tests/test_reproduce_cells.py --record {short.family}`",
            stacklevel=1,
        )
        return
    again = run_short(short, tmp_path / "again")
    assert again == results, f"two runs of the same short cell differ on this machine ({here}): not deterministic"
    pytest.skip(
        f"bit-for-bit reproduction of {short.grid}'s code not checked: no recording for this kind of processor "
        f"({here}), and the rerun differs from every recorded kind's ({', '.join(recordings(short))}); checked "
        f"instead: two reruns here are identical. To check it on this kind, record one from the grids' commit "
        f"(`<worktree>/.venv/bin/python tests/test_reproduce_cells.py --record {short.family}`, the worktree at "
        f"{family_commit(short.family)[:12]})"
    )


@pytest.mark.parametrize("short", SHORTS, ids=[short.grid for short in SHORTS])
def test_the_recordings_come_from_the_grids_commit_and_machine(short):
    """Each recording was trained from the commit its grids ran from, on the machine its folder names."""
    assert recordings(short), f"no recording of the short cell of {short.grid} is committed"
    held = {label for folder in recordings(short).values() for label in recorded(short, folder)}
    assert held == set(short.labels), f"no kind of processor has a recording of {set(short.labels) - held}"
    commit = family_commit(short.family)
    for name, folder in recordings(short).items():
        for label in recorded(short, folder):
            status = json.loads((folder / label / f"seed{short.seed}" / "status.json").read_text())
            assert status["state"] == "done" and status["algo"] == label, (name, label)
            assert status["code"]["commit"] == commit, (name, label, status["code"])
            assert folder_name(status["machine"]) == name, (name, label)


def record(family: str) -> None:
    """Run a family's short cells with the imported code; copy their files under ``reproductions/<machine>/short``."""
    import tempfile

    commit = code_version()["commit"]
    if commit != family_commit(family):
        sys.exit(f"record from the grids' commit {family_commit(family)[:12]} (this code is {commit})")
    for short in (short for short in SHORTS if short.family == family):
        with tempfile.TemporaryDirectory() as tmp:
            run_short(short, Path(tmp))
            for label in short.labels:
                run = Path(tmp) / "runs" / label / f"seed{short.seed}"
                target = short.folder / "reproductions" / folder_name(machine()) / "short" / label / f"seed{short.seed}"
                target.mkdir(parents=True, exist_ok=True)
                shutil.copy(run / "result.json", target / "result.json")
                status = json.loads((run / "status.json").read_text())
                status.pop("log", None)
                (target / "status.json").write_text(json.dumps(status, indent=2))
                print(f"recorded {target}")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--record" or sys.argv[2] not in FAMILIES:
        sys.exit(f"usage: <python of an environment at the grids' commit> tests/test_reproduce_cells.py --record "
                 f"{{{','.join(FAMILIES)}}}")  # fmt: skip
    record(sys.argv[2])
