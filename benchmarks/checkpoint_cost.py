"""
What resumable checkpoints cost: wall time of a whole run with and without them, and their size on disk.

    python benchmarks/checkpoint_cost.py                     # CartPole-v1, the package's entry, full budget
    python benchmarks/checkpoint_cost.py --env Acrobot-v1 --repeats 1

For each repeat, the same run (same seed) twice, in alternating order: without checkpoints, and with one every
tenth of the budget (the default of ``sb3-tedqn compare``). Printed: each run's wall time, the time spent writing
checkpoints, their ratio to the run without them, and one checkpoint's size. ``--buffer-size`` also writes one
checkpoint of a model with a replay buffer of that size (1M: SB3's default) and reports its size and write time.
"""

import argparse
import os
import shutil
import tempfile
import time
from typing import Any

import torch as th

from sb3_tedqn import ALGOS
from sb3_tedqn.checkpoint import ResumableCheckpointCallback, save_checkpoint
from sb3_tedqn.zoo import hyperparams_file
from sb3_tedqn.zoo.hyperparams import load_entry, resolve_entry


class TimedCheckpoints(ResumableCheckpointCallback):
    seconds = 0.0

    def _on_rollout_start(self) -> None:
        start = time.perf_counter()
        super()._on_rollout_start()
        self.seconds += time.perf_counter() - start


def model_kwargs(algo: str, env_id: str) -> tuple[int, dict[str, Any]]:
    entry = resolve_entry(load_entry(hyperparams_file(algo), env_id))
    budget = int(entry.pop("n_timesteps"))
    entry.pop("callback", None)
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # the zoo's convention: the file is code
    return budget, entry


def folder_bytes(path: str) -> int:
    return sum(os.path.getsize(os.path.join(root, name)) for root, _, names in os.walk(path) for name in names)


def one_run(algo: str, env_id: str, seed: int, checkpoint_dir: str | None) -> tuple[float, float, int]:
    budget, kwargs = model_kwargs(algo, env_id)
    model = ALGOS[algo](env=env_id, seed=seed, **kwargs)
    callback = None if checkpoint_dir is None else TimedCheckpoints(max(budget // 10, 1), checkpoint_dir)
    start = time.perf_counter()
    model.learn(budget, callback=callback)
    seconds = time.perf_counter() - start
    if callback is None:
        return seconds, 0.0, 0
    newest = sorted(os.listdir(checkpoint_dir), key=lambda name: int(name.split("_")[-2]))[-1]
    return seconds, callback.seconds, folder_bytes(os.path.join(checkpoint_dir, newest))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="tedqn")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--buffer-size", type=int, default=1_000_000, help="0: skip the large-buffer checkpoint")
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    for repeat in range(args.repeats):
        folder = tempfile.mkdtemp(prefix="ckpt-cost-")
        try:  # alternate which of the two runs goes first, so that a change of the machine's load evens out
            if repeat % 2 == 0:
                plain, _, _ = one_run(args.algo, args.env, repeat, None)
            timed, saving, size = one_run(args.algo, args.env, repeat, folder)
            if repeat % 2 == 1:
                plain, _, _ = one_run(args.algo, args.env, repeat, None)
        finally:
            shutil.rmtree(folder)
        rows.append((plain, timed, saving, size))
        print(f"repeat {repeat}: without {plain:.1f} s, with {timed:.1f} s (ratio {timed / plain:.3f}); writing "
              f"the 10 checkpoints took {saving:.2f} s = {saving / plain:.1%} of the run; one checkpoint "
              f"{size / 1e6:.1f} MB", flush=True)  # fmt: skip
    saving_share = max(saving / plain for plain, _, saving, _ in rows)
    total_plain, total_timed = sum(row[0] for row in rows), sum(row[1] for row in rows)
    print(f"{args.algo} on {args.env}: checkpoint writing at most {saving_share:.1%} of the run's wall time; "
          f"whole runs with / without checkpoints, summed over repeats: {total_timed / total_plain:.3f}")  # fmt: skip
    if args.buffer_size:
        _, kwargs = model_kwargs(args.algo, args.env)
        kwargs["buffer_size"] = args.buffer_size
        model = ALGOS[args.algo](env=args.env, seed=0, **kwargs)
        model.learn(1_000)
        folder = tempfile.mkdtemp(prefix="ckpt-size-")
        try:
            start = time.perf_counter()
            save_checkpoint(model, os.path.join(folder, "checkpoint_1000_steps"))
            seconds = time.perf_counter() - start
            size = folder_bytes(folder)
        finally:
            shutil.rmtree(folder)
        print(f"a checkpoint with a {args.buffer_size:,}-transition buffer on {args.env}: {size / 1e6:.0f} MB, "
              f"written in {seconds:.2f} s (the buffer's arrays are saved whole, however full)")  # fmt: skip


if __name__ == "__main__":
    main()
