"""
Which code produced a run: the package version and, when the package is imported from a git checkout, its
commit (with ``+dirty`` when tracked files under the package differ from that commit). Written into each run's
``status.json`` and gathered into ``grid.json``, so that a report names the code behind every number.

And which machine: a run is bit for bit the same only on the same kind of processor (torch's floating-point
results differ between kinds, most likely in MKL's matrix products: a CartPole-v1 run trained on an AVX-512
machine parts from its rerun on an AVX2 AMD EPYC after some thousand steps, with identical code). So
``status.json`` also records the processor (vendor, family, model), torch's CPU kernel level and torch's version.
"""

import platform
import subprocess
from collections import Counter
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


@cache
def machine() -> dict[str, Any]:
    """``{"cpu": "AuthenticAMD family 25 model 1", "kernels": "AVX2", "torch": "2.13.0+cpu"}``: what a run's bits
    depend on besides the code (the processor as ``/proc/cpuinfo`` names it, torch's CPU capability)."""
    import torch

    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    if "vendor_id" in fields:
        cpu = f"{fields['vendor_id']} family {fields.get('cpu family', '?')} model {fields.get('model', '?')}"
    else:
        cpu = platform.processor() or platform.machine()
    return {"cpu": cpu, "kernels": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__}


def machine_name(record: dict[str, Any] | None) -> str:
    """``AuthenticAMD family 25 model 1, AVX2, torch 2.13.0+cpu``; ``unrecorded`` for older runs."""
    if not record:
        return "unrecorded"
    return f"{record.get('cpu')}, {record.get('kernels')}, torch {record.get('torch')}"


def _counted(names: list[str], separator: str) -> str:
    """``name (3 runs)<separator>other (1 run)``, in the order first seen."""
    counts = Counter(names)
    return separator.join(f"{name} ({n} run{'s' * (n != 1)})" for name, n in counts.items())


def describe_machines(records: list[dict[str, Any] | None]) -> str:
    """One line for a report: each machine with its count of runs."""
    return _counted([machine_name(record) for record in records], "; ")


def describe(codes: list[dict[str, Any]]) -> str:
    """One line for a report: ``sb3-tedqn 0.2.0 at 1a2b3c4d5e6f (12 runs), ...``; ``unrecorded`` for older runs."""
    names = []
    for code in codes:
        if not code:
            name = "unrecorded (runs older than the recording of code versions)"
        else:
            commit = code.get("commit")
            name = f"sb3-tedqn {code.get('version')}"
            if commit:
                name += f" at {commit[:12]}" + ("+dirty" if commit.endswith("+dirty") else "")
        names.append(name)
    return _counted(names, ", ")
