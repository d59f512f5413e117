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
