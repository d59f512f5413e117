"""
The code that ships trains MinAtar as the code of the MinAtar study's grids did.

The five MinAtar grids (``docs/results/MinAtar-<Game>-v1``) ran from one commit, recorded in each ``grid.json``.
A whole cell takes half an hour, so what is rerun here is a short cell of the Breakout grid: its own settings
(``--setting minatar-1m``, ``MinAtarCNN``, centered RMSprop, the Q diagnostic), DQN and the recommended setting
(TEDQN + LayerNorm, λ = 0.2), seed 0, 10,000 frames (1,250 gradient steps), evaluated at 5,000 and 10,000. Its
``result.json`` (every evaluation, every episode end, every Q diagnostic) must equal, bit for bit, the same short
cell run from the grids' commit, committed under ``reproductions/<machine>/short/``. A change to the training
path that alters any number (the lean forward pass of ``MinAtarCNN``, the optimizer step, the ensemble's target,
the diagnostic) fails here; the grids then need rerunning.

As for the CartPole-v1 reproduction (``test_reproduce_grid``), bit-identity holds only on the kind of processor
that recorded it. On a kind with no recording the rerun passes if it equals a recorded kind's; otherwise the test
checks that the same short cell run twice gives the same numbers, and skips, naming the machine. A recording
for another kind comes from the grids' commit: this file run by the Python of an environment installed from a
worktree of that commit (``record`` refuses other code), from this checkout's root:

    <worktree>/.venv/bin/python tests/test_reproduce_minatar.py --record
"""

import json
import re
import shutil
import sys
from pathlib import Path

import pytest

from sb3_tedqn.compare import GridSpec, run_grid
from sb3_tedqn.compare.provenance import code_version, machine, machine_name

ROOT = Path(__file__).resolve().parents[1]
GRID = ROOT / "docs" / "results" / "MinAtar-Breakout-v1"
LABELS = ("dqn", "tedqn@layer_norm=true,target_decay=0.2")
SEED = 0


def folder_name(record: dict) -> str:
    """A machine record as a folder name (the CartPole-v1 reproductions' form)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", machine_name(record))


def short_cell() -> GridSpec:
    """The Breakout grid's own settings, two arms, one seed, 10,000 frames."""
    spec = json.loads((GRID / "grid.json").read_text())
    return GridSpec(
        env=spec["env"], algos=LABELS, seeds=(SEED,), n_timesteps=10_000, setting=spec["setting"],
        eval_freq=5_000, eval_episodes=3, q_eval_freq=5_000, params=tuple(spec["params"]),
    )  # fmt: skip


def grid_commit() -> str:
    """The commit every MinAtar grid ran from (one, recorded in each grid.json)."""
    grids = GRID.parent.glob("MinAtar-*/grid.json")
    commits = {code["commit"] for path in grids for code in json.loads(path.read_text())["code"]}
    assert len(commits) == 1, commits
    return commits.pop()


def run_short(out: Path) -> dict[str, dict]:
    """Each arm's ``result.json`` of the short cell, run through the grid machinery under ``out``."""
    statuses = run_grid(short_cell(), out, workers=2)
    assert all(status["state"] == "done" for status in statuses), statuses
    return {label: json.loads((out / "runs" / label / f"seed{SEED}" / "result.json").read_text()) for label in LABELS}


def recordings() -> dict[str, Path]:
    """Each recorded kind of processor's folder of the short cell."""
    return {folder.parent.name: folder for folder in sorted(GRID.glob("reproductions/*/short"))}


def recorded(folder: Path) -> dict[str, dict]:
    return {label: json.loads((folder / label / f"seed{SEED}" / "result.json").read_text()) for label in LABELS}


@pytest.mark.ci  # two 10,000-frame runs side by side, about half a minute; .ci/run runs it after `make test`
def test_a_short_minatar_cell_is_reproduced_bit_for_bit(tmp_path):
    results = run_short(tmp_path / "run")
    # control: the comparison tells runs apart (the two arms' numbers differ)
    assert results[LABELS[0]]["q"] != results[LABELS[1]]["q"]
    here = machine_name(machine())
    own = recordings().get(folder_name(machine()))
    if own is not None:  # this kind has a recording from the grids' commit: it must hold bit for bit
        for label, committed in recorded(own).items():
            hint = f"{label}, compared with {own.relative_to(ROOT)}; this machine: {here}"
            assert results[label].keys() == committed.keys(), hint
            for key in committed:
                assert results[label][key] == committed[key], f"{key} differs from the grids' code ({hint})"
        return
    if any(recorded(folder) == results for folder in recordings().values()):  # computes as a recorded kind does
        return
    again = run_short(tmp_path / "again")
    assert again == results, f"two runs of the same short cell differ on this machine ({here}): not deterministic"
    pytest.skip(
        f"bit-for-bit reproduction of the MinAtar grids' code not checked: no recording for this kind of processor "
        f"({here}), and the rerun differs from every recorded kind's ({', '.join(recordings())}); checked instead: two "
        f"reruns here are identical. To check it on this kind, record one from the grids' commit "
        f"(`<worktree>/.venv/bin/python tests/test_reproduce_minatar.py --record`, the worktree at {grid_commit()[:12]})"
    )


def test_the_recordings_come_from_the_grids_commit_and_machine():
    """Each recording was trained from the commit the MinAtar grids ran from, on the machine its folder names."""
    assert recordings(), "no recording of the short MinAtar cell is committed"
    commit = grid_commit()
    for name, folder in recordings().items():
        for label in LABELS:
            status = json.loads((folder / label / f"seed{SEED}" / "status.json").read_text())
            assert status["state"] == "done" and status["algo"] == label, (name, label)
            assert status["code"]["commit"] == commit, (name, label, status["code"])
            assert folder_name(status["machine"]) == name, (name, label)


def record() -> None:
    """Run the short cell with the imported code and copy its files under ``reproductions/<this machine>/short``."""
    import tempfile

    commit = code_version()["commit"]
    if commit != grid_commit():
        sys.exit(f"record from the grids' commit {grid_commit()[:12]} (this code is {commit})")
    with tempfile.TemporaryDirectory() as tmp:
        run_short(Path(tmp))
        for label in LABELS:
            run = Path(tmp) / "runs" / label / f"seed{SEED}"
            target = GRID / "reproductions" / folder_name(machine()) / "short" / label / f"seed{SEED}"
            target.mkdir(parents=True, exist_ok=True)
            shutil.copy(run / "result.json", target / "result.json")
            status = json.loads((run / "status.json").read_text())
            status.pop("log", None)
            (target / "status.json").write_text(json.dumps(status, indent=2))
            print(f"recorded {target}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: <python of an environment at the grids' commit> tests/test_reproduce_minatar.py --record")
    record()
