"""
Runs several ``sb3-tedqn`` command lines in one fresh process, each as the command runs them (``sb3_tedqn.cli.main``
on its arguments, in its own working folder), and prints each one's exit status, stdout and stderr as JSON: the
command-line checks pay torch's and RL Zoo's import once, not once a case.

    python tests/cli_batch.py < cases.json      # [{"args": [...], "cwd": "..."}, ...]
"""

import contextlib
import io
import json
import os
import sys


def run(args: list[str], cwd: str) -> dict:
    from sb3_tedqn.cli import main

    out, err = io.StringIO(), io.StringIO()
    here, argv = os.getcwd(), sys.argv
    os.chdir(cwd)
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main(args)
            except SystemExit as exit_:
                code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    finally:
        os.chdir(here)
        sys.argv = argv
    return {"returncode": code, "stdout": out.getvalue(), "stderr": err.getvalue()}


if __name__ == "__main__":
    cases = json.load(sys.stdin)
    print(json.dumps([run(case["args"], case["cwd"]) for case in cases]))
