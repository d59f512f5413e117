"""
Whole runs of the package's zoo entries, eager and with ``compile_train_step=True``, against SB3's DQN.

    python benchmarks/zoo_runs.py                                  # CartPole-v1, Acrobot-v1, LunarLander-v3, 1 round
    python benchmarks/zoo_runs.py --envs CartPole-v1 --rounds 3
    python benchmarks/zoo_runs.py --timesteps 5000 --envs CartPole-v1   # a smoke run
    python benchmarks/zoo_runs.py --envs CartPole-v1 --dqn --k 3 --no-compiled --rounds 3   # the lean path's effect

Every run is a new Python process (as a user's run is: the compilation is paid in each process) doing
``learn(n_timesteps)`` with the env's entry of ``hyperparams/tedqn.yml`` (its full budget unless
``--timesteps``), single-threaded torch. Variants: ``sb3_dqn`` (``stable_baselines3.DQN``), with ``--dqn``
``dqn`` (``sb3_tedqn.DQN``, K = 1), ``tedqn_k<K>``
(TEDQN, K snapshots, the default blend, eager) and ``tedqn_k<K>_compiled`` (the same with
``compile_train_step=True``; its wall time includes the compilation). The inductor cache is the one torch uses
by default (``TORCHINDUCTOR_CACHE_DIR``); ``--cold`` empties a private cache before every compiled run, so that
each pays a cold compilation. Each process also reports the time spent in ``train()`` (the gradient steps,
compilation included) so that the rest of the run (rollouts, buffer, callbacks) is seen apart. Rounds alternate
the order of the variants; a ratio is the median over rounds of (variant wall time / SB3 DQN's in the same round).
Writes ``benchmarks/results/zoo_runs.json``.
"""

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
from typing import Any

from sb3_tedqn.compare.provenance import code_version, machine

CHILD = r"""
import json, sys, time
import torch as th
import yaml
th.set_num_threads(1)
from stable_baselines3 import DQN as SB3DQN
from sb3_tedqn import DQN, TEDQN
from sb3_tedqn.zoo import hyperparams_file

env_id, variant, k, timesteps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
entry = dict(yaml.safe_load(hyperparams_file("tedqn").read_text())[env_id])
n_timesteps = int(entry.pop("n_timesteps"))
budget = timesteps or n_timesteps
policy = entry.pop("policy")
entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # the package's own file
ensemble = {name: entry.pop(name) for name in ("n_targets", "target_decay", "target_mix")}
if variant == "sb3_dqn":
    model = SB3DQN(policy, env_id, seed=0, **entry)
elif variant == "dqn":
    model = DQN(policy, env_id, seed=0, **entry)
else:
    ensemble["n_targets"] = k
    model = TEDQN(policy, env_id, seed=0, compile_train_step=variant.endswith("_compiled"), **ensemble, **entry)
train, in_train = model.train, [0.0]
def timed_train(*args, **kwargs):
    start = time.perf_counter()
    train(*args, **kwargs)
    in_train[0] += time.perf_counter() - start
model.train = timed_train
start = time.perf_counter()
model.learn(budget)
wall = time.perf_counter() - start
print(json.dumps({"wall_s": wall, "train_s": in_train[0], "timesteps": budget, "n_updates": model._n_updates}))
"""


def run_one(env_id: str, variant: str, k: int, timesteps: int, cache_dir: str | None) -> dict[str, float]:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if cache_dir is not None:  # --cold: a private, emptied cache
        shutil.rmtree(cache_dir, ignore_errors=True)
        env["TORCHINDUCTOR_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", CHILD, env_id, variant, str(k), str(timesteps)], env=env, capture_output=True, text=True
    )
    if out.returncode:
        raise RuntimeError(f"{env_id} {variant} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["CartPole-v1", "Acrobot-v1", "LunarLander-v3"])
    parser.add_argument("--k", type=int, default=6, help="snapshots of the TEDQN variants")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--timesteps", type=int, default=0, help="default: each entry's n_timesteps")
    parser.add_argument("--no-eager", action="store_true", help="leave out the eager TEDQN variant")
    parser.add_argument("--cold", action="store_true", help="a cold compilation in every compiled run")
    parser.add_argument("--no-compiled", action="store_true", help="leave out the compiled TEDQN variant")
    parser.add_argument("--dqn", action="store_true", help="add sb3_tedqn.DQN (K = 1, bit for bit SB3's DQN)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "zoo_runs.json"))
    args = parser.parse_args()
    variants = ["sb3_dqn", *(["dqn"] if args.dqn else []), *([] if args.no_eager else [f"tedqn_k{args.k}"]),
                *([] if args.no_compiled else [f"tedqn_k{args.k}_compiled"])]  # fmt: skip
    cold_dir = tempfile.mkdtemp(prefix="inductor-cold-") if args.cold else None
    result: dict[str, Any] = {
        "machine": {**machine(), "platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "code": code_version(), "args": vars(args), "runs": {},
    }  # fmt: skip
    try:
        for env_id in args.envs:
            runs: dict[str, list[dict[str, float]]] = {name: [] for name in variants}
            for r in range(args.rounds):
                for name in variants if r % 2 == 0 else list(reversed(variants)):
                    row = run_one(env_id, name, args.k, args.timesteps, cold_dir if "compiled" in name else None)
                    runs[name].append(row)
                    print(f"  {env_id} round {r + 1} {name:18s} {row['wall_s']:8.1f} s (train() {row['train_s']:7.1f} s)",
                          flush=True)  # fmt: skip
            base = [row["wall_s"] for row in runs["sb3_dqn"]]
            summary = {}
            for name, rows in runs.items():
                walls = [row["wall_s"] for row in rows]
                summary[name] = {
                    "wall_s": statistics.median(walls),
                    "train_s": statistics.median(row["train_s"] for row in rows),
                    "rest_s": statistics.median(row["wall_s"] - row["train_s"] for row in rows),
                    "n_updates": rows[0]["n_updates"],
                    "ratio_to_sb3_dqn": statistics.median(w / b for w, b in zip(walls, base, strict=True)),
                }
            result["runs"][env_id] = {"timesteps": runs["sb3_dqn"][0]["timesteps"], "variants": summary, "rounds": runs}
            print(f"{env_id}, learn({runs['sb3_dqn'][0]['timesteps']}), median of {args.rounds} round(s):")
            for name, row in summary.items():
                print(f"  {name:18s} {row['wall_s']:8.1f} s  train() {row['train_s']:7.1f} s  rest {row['rest_s']:6.1f} s"
                      f"  x{row['ratio_to_sb3_dqn']:.3f}")  # fmt: skip
            os.makedirs(os.path.dirname(args.out), exist_ok=True)
            with open(args.out, "w") as file:  # after each env: a stopped run keeps what it measured
                json.dump(result, file, indent=2)
    finally:
        if cold_dir is not None:
            shutil.rmtree(cold_dir, ignore_errors=True)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
