"""
How long ``examples/quickstart.py`` takes with one torch thread and with two, on a quiet machine and with one
training run beside it (what a newcomer's laptop often has: another job on a core).

    python -m benchmarks.example_threads                  # 10k steps; writes benchmarks/results/example_threads.json
    python -m benchmarks.example_threads --steps 40000    # the example's own budget (two threads beside a run: long)

Each variant runs the example in a new process with ``--threads N``. The load beside it is ``sb3-tedqn train``
of TEDQN on LunarLander-v3 with one thread (a grid's run), started before and killed after each busy variant.
Ratios are to the two-thread run under the same condition, measured in the same call. Take it with nothing else
running.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sb3_tedqn.compare.provenance import code_version, machine

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "example_threads.json"


def time_example(threads: int, steps: int, timeout: float) -> tuple[float, str]:
    """Seconds and the example's last line; past ``timeout`` the run is stopped and its time reads as a lower bound."""
    start = time.perf_counter()
    command = [sys.executable, str(ROOT / "examples" / "quickstart.py"), "--steps", str(steps), "--threads", str(threads)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, check=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return time.perf_counter() - start, f"stopped after {timeout:.0f} s (a lower bound)"
    return time.perf_counter() - start, done.stdout.strip().splitlines()[-1]


def start_load(folder: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "sb3_tedqn", "train", "--algo", "tedqn", "--env", "LunarLander-v3", "-n",
               "10000000", "--num-threads", "1", "-f", folder, "--eval-freq", "-1", "--log-interval", "-1"]  # fmt: skip
    load = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    time.sleep(10)  # past its imports and set-up: training
    return load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds before a run is stopped")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args()
    rows = []
    for condition in ("quiet", "one training run beside it"):
        for threads in (2, 1):
            with tempfile.TemporaryDirectory() as folder:
                load = start_load(folder) if condition != "quiet" else None
                try:
                    seconds, last = time_example(threads, args.steps, args.timeout)
                finally:
                    if load is not None:
                        os.killpg(load.pid, signal.SIGKILL)
                        load.wait()
            rows.append({"condition": condition, "threads": threads, "seconds": round(seconds, 1), "result": last})
            print(f"{condition:>28}, {threads} thread(s): {seconds:6.1f} s   ({last})", flush=True)
    for row in rows:
        two = next(r for r in rows if r["condition"] == row["condition"] and r["threads"] == 2)
        row["ratio_to_two_threads"] = round(row["seconds"] / two["seconds"], 2)
    for row in rows:
        print(f"{row['condition']:>28}, {row['threads']} thread(s): {row['ratio_to_two_threads']:.2f}x two threads")
    record = {"steps": args.steps, "rows": rows, "code": code_version(), "machine": machine(), "cores": os.cpu_count()}
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
