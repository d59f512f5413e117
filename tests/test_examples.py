"""The examples run (on tiny budgets)."""

import os
import subprocess
import sys


def test_quickstart(tmp_path):
    out = subprocess.run(
        [sys.executable, "examples/quickstart.py", "--steps", "1500", "--out", str(tmp_path / "agent.zip")],
        check=True, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=os.getcwd()),
    )  # fmt: skip
    assert (tmp_path / "agent.zip").exists()
    assert "evaluation over 10 episodes" in out.stdout


def test_compare_example(tmp_path):
    out = subprocess.run(
        [sys.executable, "examples/compare_cartpole.py", "--steps", "1000", "--seeds", "1", "--out", str(tmp_path / "grid")],
        check=True, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=os.getcwd()),
    )  # fmt: skip
    assert "4 of 4 runs finished" in out.stdout
    assert (tmp_path / "grid" / "report.md").exists()
