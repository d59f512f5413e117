"""
Which code produced a run: the package version and, when the package is imported from a git checkout, its
commit (with ``+dirty`` when tracked files under the package differ from that commit). Written into each run's
``status.json`` and gathered into ``grid.json``, so that a report names the code behind every number.
"""

import subprocess
from functools import cache
from pathlib import Path
from typing import Any


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@cache
def code_version() -> dict[str, Any]:
    """``{"version": "0.2.0", "commit": "<40 hex>" | "<40 hex>+dirty" | None}`` of the imported package."""
    import sb3_tedqn

    package = Path(sb3_tedqn.__file__).resolve().parent
    commit = _git(["rev-parse", "HEAD"], package.parent)
    if commit is not None and _git(["status", "--porcelain", "--untracked-files=no", "--", str(package)], package.parent):
        commit += "+dirty"
    return {"version": sb3_tedqn.__version__, "commit": commit}


def describe(codes: list[dict[str, Any]]) -> str:
    """One line for a report: ``sb3-tedqn 0.2.0 at 1a2b3c4d5e6f (12 runs), ...``; ``unrecorded`` for older runs."""
    counts: dict[str, int] = {}
    for code in codes:
        if not code:
            name = "unrecorded (runs older than the recording of code versions)"
        else:
            commit = code.get("commit")
            name = f"sb3-tedqn {code.get('version')}"
            if commit:
                name += f" at {commit[:12]}" + ("+dirty" if commit.endswith("+dirty") else "")
        counts[name] = counts.get(name, 0) + 1
    return ", ".join(f"{name} ({n} run{'s' * (n != 1)})" for name, n in counts.items())
