"""
How long ``compile_train_step=True`` takes to compile, in a new process with an empty cache and then warm.

    python benchmarks/compile_cache.py                 # TEDQN K = 6, [64, 64]: cold, then 2 warm processes
    python benchmarks/compile_cache.py --warm 4 --cache-dir /tmp/my-cache
    python benchmarks/compile_cache.py --artifacts     # also: torch's cache artifacts loaded into an empty cache

Each measurement is a new Python process timing ``learn(120)`` with ``learning_starts=100`` (so that it holds
the first 20 gradient steps, the compilation included); the first runs with an emptied
``TORCHINDUCTOR_CACHE_DIR``, the next ones reuse it; one eager process is the reference.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

CHILD = """
import os, sys, time
import torch as th
th.set_num_threads(1)
if os.environ.get("ARTIFACTS_IN"):
    with open(os.environ["ARTIFACTS_IN"], "rb") as file:
        th.compiler.load_cache_artifacts(file.read())
from sb3_tedqn import TEDQN
model = TEDQN("MlpPolicy", "CartPole-v1", n_targets=6, learning_starts=100, buffer_size=5000, batch_size=64,
              policy_kwargs=dict(net_arch=[64, 64]), compile_train_step=sys.argv[1] == "1", seed=0)
start = time.perf_counter()
model.learn(120)
elapsed = time.perf_counter() - start
if os.environ.get("ARTIFACTS_OUT"):
    with open(os.environ["ARTIFACTS_OUT"], "wb") as file:
        file.write(th.compiler.save_cache_artifacts()[0])
print(elapsed)
"""


def measure(compiled: bool, cache_dir: str, **artifacts: str) -> float:
    env = dict(os.environ, TORCHINDUCTOR_CACHE_DIR=cache_dir, **artifacts)
    out = subprocess.run([sys.executable, "-c", CHILD, "1" if compiled else "0"], env=env, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(out.stderr)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--warm", type=int, default=2, help="warm processes after the cold one")
    parser.add_argument("--cache-dir", default=None, help="default: a new temporary folder, removed at the end")
    parser.add_argument("--artifacts", action="store_true",
                        help="save torch's cache artifacts after the cold run, then time a process that loads them "
                             "into an emptied cache")  # fmt: skip
    args = parser.parse_args()
    cache_dir = args.cache_dir or tempfile.mkdtemp(prefix="inductor-cache-")
    shutil.rmtree(cache_dir, ignore_errors=True)
    try:
        print(f"eager: {measure(False, cache_dir):.1f} s", flush=True)
        artifacts = os.path.join(tempfile.gettempdir(), f"compile-artifacts-{os.getpid()}.bin")
        saving = {"ARTIFACTS_OUT": artifacts} if args.artifacts else {}
        print(f"compiled, cold cache: {measure(True, cache_dir, **saving):.1f} s", flush=True)
        for index in range(args.warm):
            print(f"compiled, warm cache (process {index + 1}): {measure(True, cache_dir):.1f} s", flush=True)
        if args.artifacts:
            empty = tempfile.mkdtemp(prefix="inductor-empty-")
            seconds = measure(True, empty, ARTIFACTS_IN=artifacts)
            print(f"compiled, empty cache + cache artifacts: {seconds:.1f} s", flush=True)
            shutil.rmtree(empty, ignore_errors=True)
            os.remove(artifacts)
    finally:
        if args.cache_dir is None:
            shutil.rmtree(cache_dir, ignore_errors=True)


if __name__ == "__main__":
    main()
