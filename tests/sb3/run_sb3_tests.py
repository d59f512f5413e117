"""
Run Stable-Baselines3's own test suite with each sb3_tedqn class in place of ``stable_baselines3.DQN``.

    python tests/sb3/run_sb3_tests.py                   # every class: DQN DDQN DSN EDQN ADQN TEDQN
    python tests/sb3/run_sb3_tests.py --classes TEDQN   # one class
    python tests/sb3/run_sb3_tests.py -- -x -k save     # extra pytest arguments after --

SB3's tests are not installed with SB3: they come from its source distribution on the package index, for the
installed SB3 version (``pip download --no-binary :all:``), cached under ``.cache/sb3-tests/<version>``. Each
class runs in its own pytest process (``tests/sb3/plugin.py`` swaps the class in and keeps the tests that use
DQN). Exit code 0 only if every class passes.
"""

import argparse
import fcntl
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Sequence
from pathlib import Path

import stable_baselines3

ROOT = Path(__file__).resolve().parents[2]
CLASSES = ("DQN", "DDQN", "DSN", "EDQN", "ADQN", "TEDQN")


def sb3_tests(cache: Path | None = None) -> Path:
    """The folder of SB3's source distribution (its ``tests/`` and pytest configuration), downloaded once."""
    version = stable_baselines3.__version__
    folder = (cache or ROOT / ".cache" / "sb3-tests") / version
    source = folder / f"stable_baselines3-{version}"
    if (source / "tests").is_dir():
        return source
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock, tempfile.TemporaryDirectory(dir=folder) as download:
        fcntl.flock(lock, fcntl.LOCK_EX)  # test workers side by side: one downloads, the others wait for it
        if (source / "tests").is_dir():
            return source
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:",
             f"stable-baselines3=={version}", "-d", download],
            check=True,
        )  # fmt: skip
        (archive,) = Path(download).glob("stable_baselines3-*.tar.gz")  # then unpacked beside it
        with tarfile.open(archive) as tar:
            members = [m for m in tar.getmembers() if m.name.split("/")[1:2] in (["tests"], ["pyproject.toml"])]
            tar.extractall(download, members=members, filter="data")
        os.replace(Path(download) / source.name, source)  # whole or absent: a worker side by side never sees half
    return source


def run_class(name: str, source: Path, pytest_args: Sequence[str] = ()) -> subprocess.CompletedProcess[str]:
    """SB3's tests with sb3_tedqn.<name> as DQN, in a pytest process of its own (output captured)."""
    env = {**os.environ, "SB3_TEDQN_CLASS": name, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    # One torch thread: SB3's tests use tiny networks, and its wall-clock test (test_logger.py::test_fps_logger)
    # measured 49-52 fps against the 100 it needs for ADQN / TEDQN when two intra-op threads shared the two cores
    # with other work (they wait on each other); with one thread it is several times above the bound.
    env.setdefault("OMP_NUM_THREADS", "1")
    command = [sys.executable, "-m", "pytest", "-p", "tests.sb3.plugin", "tests", "-q", "-rfEs", "-p", "no:cacheprovider",
               *pytest_args]  # fmt: skip
    return subprocess.run(command, cwd=source, env=env, capture_output=True, text=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--classes", nargs="+", default=list(CLASSES), choices=CLASSES)
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args(argv)
    source = sb3_tests()
    failed = []
    for name in args.classes:
        result = run_class(name, source, args.pytest_args)
        summary = result.stdout.strip().splitlines()[-1] if result.stdout.strip() else "(no output)"
        print(f"sb3_tedqn.{name:6s} in place of SB3's DQN: {summary}", flush=True)
        if result.returncode != 0:
            failed.append(name)
            print(result.stdout[-20_000:], result.stderr[-5_000:], sep="\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
