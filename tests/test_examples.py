"""The examples run (on tiny budgets)."""

import pytest
import importlib.util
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


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_compare_example(tmp_path):
    out = subprocess.run(
        [sys.executable, "examples/compare_cartpole.py", "--steps", "1000", "--seeds", "1", "--out", str(tmp_path / "grid")],
        check=True, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=os.getcwd()),
    )  # fmt: skip
    assert "4 of 4 runs finished" in out.stdout
    assert (tmp_path / "grid" / "report.md").exists()


def test_check_divergence_example():
    # a bound below any value the run can reach (r_max -10: -1000) must read as overestimation
    out = subprocess.run(
        [sys.executable, "examples/check_divergence.py", "--steps", "2000", "--r-max", "-10"],
        check=True, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=os.getcwd()),
    )  # fmt: skip
    lines = out.stdout.strip().splitlines()
    assert lines[-1].startswith("held-out max Q") and "> bound -1000.0" in lines[-1]
    assert sum(line.startswith("step ") for line in lines) == 10
    spec = importlib.util.spec_from_file_location("check_divergence", "examples/check_divergence.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert "keep DQN" in module.verdict(99.9, 100.0) and "keep DQN" in module.verdict(100.0, 100.0)
    assert "TEDQN" in module.verdict(100.1, 100.0) and "keep DQN" not in module.verdict(100.1, 100.0)
