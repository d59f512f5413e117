"""
The code that ships reproduces a committed grid cell bit for bit.

``tedqn`` seed 5 of ``docs/results/CartPole-v1`` (the package's CartPole-v1 entry, full budget, trained from an
earlier commit) is rerun through the same grid machinery with the grid's own ``grid.json`` settings, and its
``result.json`` (every evaluation, every episode end, every Q diagnostic) must equal the committed one exactly.
A change to the training path that alters any number fails here; the grids then need rerunning.

Bit-identity holds only on the kind of processor that trained the cell: torch's floating-point results
differ on other CPUs (the grid ran on an AVX-512 machine; on an AVX2 AMD EPYC the same code parts from it
after some thousand steps). So the cell's rerun on another kind of machine is committed beside the grid, under
``reproductions/<machine>/`` with the machine and the code that produced it, recorded with

    python -m tests.test_reproduce_grid --record

from code whose rerun still equals the grid's on the grid's own kind of machine. The test compares with that
file where this machine's kind has one. On a kind with none (most users' machines) a difference is no fault of the
code: there the rerun passes if it equals the run of any recorded kind, and otherwise the test checks what holds on
every machine (the same short run twice gives the same result) and then skips, naming the machine and how to
record one.
"""

import dataclasses
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

from sb3_tedqn.compare import GridSpec, run_grid
from sb3_tedqn.compare.provenance import machine, machine_name

GRID = Path(__file__).resolve().parents[1] / "docs" / "results" / "CartPole-v1"
LABEL, SEED = "tedqn", 5


def folder_name(record: dict) -> str:
    """A machine record (processor, torch kernels and version) as a folder name."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", machine_name(record))


def machine_folder() -> Path:
    """``reproductions/<this machine>``."""
    return GRID / "reproductions" / folder_name(machine())


def first_differing_episode(a: dict, b: dict) -> int | None:
    """The first training episode (1-based) whose end differs between two runs' ``result.json``, or None."""
    pairs = zip(a["episode_ends"], b["episode_ends"], strict=False)
    return next((i + 1 for i, (x, y) in enumerate(pairs) if x != y), None)


def grid_spec(grid_dir: Path = GRID, label: str = LABEL, seed: int = SEED) -> GridSpec:
    """One cell of a committed grid, with the grid's own ``grid.json`` settings."""
    spec = json.loads((grid_dir / "grid.json").read_text())
    return GridSpec(
        env=spec["env"], algos=(label,), seeds=(seed,), n_timesteps=spec["n_timesteps"], setting=spec["setting"],
        eval_freq=spec["eval_freq"], eval_episodes=spec["eval_episodes"], q_eval_freq=spec["q_eval_freq"],
        params=tuple(spec["params"]),
    )  # fmt: skip


def rerun(out: Path, grid_dir: Path = GRID, label: str = LABEL, seed: int = SEED, grid: GridSpec | None = None) -> Path:
    """Run a cell of a committed grid through the grid machinery under ``out`` (by default with the grid's own
    settings); the folder of its run."""
    grid = grid_spec(grid_dir, label, seed) if grid is None else grid
    [status] = run_grid(grid, out, workers=1)
    assert status["state"] == "done", status
    return out / "runs" / label / f"seed{seed}"


def grid_cell() -> Path:
    return GRID / "runs" / LABEL / f"seed{SEED}"


def recorded_runs() -> dict[str, Path]:
    """Every committed run of the cell: the grid's own, and each recorded kind's reproduction."""
    runs = {"the grid's cell": grid_cell()}
    for folder in sorted(GRID.glob(f"reproductions/*/{LABEL}/seed{SEED}")):
        runs[folder.parents[1].name] = folder
    return runs


RECORD_HINT = (
    "record one with `python -m tests.test_reproduce_grid --record` from a commit whose rerun equals a recorded "
    "kind's on that kind, and commit the folder it writes"
)


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_a_committed_grid_cell_is_reproduced_bit_for_bit(tmp_path):
    result = json.loads((rerun(tmp_path) / "result.json").read_text())
    # control: the comparison tells runs apart (another seed's committed files differ)
    other = json.loads((GRID / "runs" / LABEL / f"seed{SEED + 1}" / "result.json").read_text())
    assert other["episode_ends"] != result["episode_ends"]
    here = machine_name(machine())
    own = machine_folder() / LABEL / f"seed{SEED}"
    if (own / "result.json").exists():  # this kind has a recording: it must hold bit for bit
        committed = json.loads((own / "result.json").read_text())
        hint = f"compared with {own.relative_to(GRID.parent)}; this machine: {here}"
        assert result.keys() == committed.keys(), hint
        for key in committed:
            assert result[key] == committed[key], f"{key} differs from the committed run ({hint})"
        return
    equal = [name for name, run in recorded_runs().items() if json.loads((run / "result.json").read_text()) == result]
    if equal:  # an unrecorded kind that computes as a recorded one does
        return
    # What holds on any machine: the same run twice gives the same numbers (a short run of the cell, twice)
    short = dataclasses.replace(grid_spec(), n_timesteps=5_000, eval_freq=2_500, q_eval_freq=2_500)
    first = json.loads((rerun(tmp_path / "a", grid=short) / "result.json").read_text())
    second = json.loads((rerun(tmp_path / "b", grid=short) / "result.json").read_text())
    assert first == second, f"two runs of the same cell differ on this machine ({here}): the training is not deterministic"
    pytest.skip(
        f"bit-for-bit reproduction not checked: no reproduction is recorded for this kind of processor ({here}), and "
        f"the rerun differs from every recorded one ({', '.join(recorded_runs())}), as floating-point sums do "
        f"between kinds; checked instead: two reruns here are identical. To check it on this kind, {RECORD_HINT}"
    )


def test_reproductions_name_their_machine_and_code():
    """Each committed reproduction was trained on the machine its folder names, from recorded code, and differs
    from the grid's cell (one that equals it is not needed)."""
    cell = json.loads((grid_cell() / "result.json").read_text())
    for status_file in GRID.glob("reproductions/*/*/seed*/status.json"):
        assert json.loads((status_file.parent / "result.json").read_text()) != cell, status_file
        status = json.loads(status_file.read_text())
        folder = status_file.parents[2].name
        assert folder == folder_name(status["machine"]), status_file
        assert status["state"] == "done" and status["code"]["commit"], status_file
        assert not status["code"]["commit"].endswith("+dirty"), status_file


def test_recorded_checks_agree_with_the_committed_files():
    """Where a grid's reproductions.json compares two committed runs (``rerun`` names the other grid's cell), its
    verdict and first differing episode are recomputed here from the two files."""
    checked = 0
    for record_file in GRID.parent.glob("*/reproductions.json"):
        for entry in json.loads(record_file.read_text()):
            if "rerun" not in entry:
                continue
            a = json.loads((record_file.parent / entry["compared_with"]).read_text())
            b = json.loads((GRID.parent / entry["rerun"] / "result.json").read_text())
            assert (entry["equal"], entry["first_differing_episode"]) == (a == b, first_differing_episode(b, a)), entry
            checked += 1
    assert checked >= 10


def record() -> None:
    """Rerun the cell here and copy its files under ``reproductions/<this machine>/``."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        run = rerun(Path(tmp))
        target = machine_folder() / LABEL / f"seed{SEED}"
        target.mkdir(parents=True, exist_ok=True)
        shutil.copy(run / "result.json", target / "result.json")
        status = json.loads((run / "status.json").read_text())
        status.pop("log", None)
        (target / "status.json").write_text(json.dumps(status, indent=2))
    same = json.loads((target / "result.json").read_text()) == json.loads((grid_cell() / "result.json").read_text())
    print(f"recorded {target} ({'equal to' if same else 'differs from'} the grid's cell)")


def verify(grid_dir: Path, label: str, seed: int) -> None:
    """Rerun a committed cell here and add to ``<grid>/reproductions.json`` whether it equals the committed one
    (with the code and the machine of the rerun, and the first training episode that differs)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        run = rerun(Path(tmp), grid_dir, label, seed)
        result = json.loads((run / "result.json").read_text())
        status = json.loads((run / "status.json").read_text())
    committed = json.loads((grid_dir / "runs" / label / f"seed{seed}" / "result.json").read_text())
    entry = {"algo": label, "seed": seed, "compared_with": f"runs/{label}/seed{seed}/result.json",
             "equal": result == committed, "first_differing_episode": first_differing_episode(result, committed),
             "code": status["code"],
             "machine": status["machine"]}  # fmt: skip
    record_file = grid_dir / "reproductions.json"
    entries = json.loads(record_file.read_text()) if record_file.exists() else []
    entries.append(entry)
    record_file.write_text(json.dumps(entries, indent=2) + "\n")
    print(json.dumps(entry))


USAGE = "usage: python -m tests.test_reproduce_grid --record | --verify docs/results/<grid> <algo> <seed>"

if __name__ == "__main__":
    if sys.argv[1:] == ["--record"]:
        record()
    elif sys.argv[1:2] == ["--verify"] and len(sys.argv) == 5:
        verify(Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]))
    else:
        sys.exit(USAGE)
