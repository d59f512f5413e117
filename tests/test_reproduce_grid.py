"""
The code that ships reproduces a committed grid cell bit for bit.

``tedqn`` seed 5 of ``docs/results/CartPole-v1`` (the package's CartPole-v1 entry, full budget, trained from an
earlier commit) is rerun through the same grid machinery with the grid's own ``grid.json`` settings, and its
``result.json`` (every evaluation, every episode end, every Q diagnostic) must equal the committed one exactly.
A change to the training path that alters any number fails here; the grids then need rerunning. (Bit-identity
assumes the same CPU kernels as the machine that trained the grid; the project's machines share one kind.)
"""

import json
from pathlib import Path

from sb3_tedqn.compare import GridSpec, run_grid

GRID = Path(__file__).resolve().parents[1] / "docs" / "results" / "CartPole-v1"
LABEL, SEED = "tedqn", 5


def test_a_committed_grid_cell_is_reproduced_bit_for_bit(tmp_path):
    spec = json.loads((GRID / "grid.json").read_text())
    grid = GridSpec(
        env=spec["env"], algos=(LABEL,), seeds=(SEED,), n_timesteps=spec["n_timesteps"], setting=spec["setting"],
        eval_freq=spec["eval_freq"], eval_episodes=spec["eval_episodes"], q_eval_freq=spec["q_eval_freq"],
        params=tuple(spec["params"]),
    )  # fmt: skip
    [status] = run_grid(grid, tmp_path, workers=1)
    assert status["state"] == "done", status
    rerun = json.loads((tmp_path / "runs" / LABEL / f"seed{SEED}" / "result.json").read_text())
    committed = json.loads((GRID / "runs" / LABEL / f"seed{SEED}" / "result.json").read_text())
    assert rerun.keys() == committed.keys()
    for key in committed:
        assert rerun[key] == committed[key], f"{key} differs from the committed run"
    # control: the comparison tells runs apart (another seed's committed files differ)
    other = json.loads((GRID / "runs" / LABEL / f"seed{SEED + 1}" / "result.json").read_text())
    assert other["episode_ends"] != rerun["episode_ends"]
