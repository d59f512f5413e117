"""``sb3-tedqn ... | head``: a reader that stops early ends the command quietly (exit 0, nothing on stderr)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_into_closed_pipe(args: list[str]) -> subprocess.CompletedProcess:
    """Run ``python -m sb3_tedqn ARGS`` with stdout a pipe whose reader has already gone (as ``head`` does)."""
    read, write = os.pipe()
    os.close(read)  # every write of the child now fails with EPIPE
    try:
        return subprocess.run(
            [sys.executable, "-m", "sb3_tedqn", *args], stdout=write, stderr=subprocess.PIPE, text=True, timeout=120,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )  # fmt: skip
    finally:
        os.close(write)


@pytest.mark.parametrize("args", [["--help"], ["compare", "--help"], ["train", "--help"]])
def test_help_into_a_closed_pipe_exits_quietly(args):
    done = run_into_closed_pipe(args)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "BrokenPipeError" not in done.stderr, done.stderr


def test_control_a_plain_print_into_a_closed_pipe_raises():
    """Control: the pipe used above does break a Python program that does not handle it."""
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run([sys.executable, "-c", "print('x' * 100)"], stdout=write, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(write)
    assert "BrokenPipeError" in done.stderr
