"""
A grid of (algorithm, seed) runs through the zoo path, in parallel worker processes, resumable.

Layout of ``--out``::

    grid.json                     the grid's specification (a rerun must match it)
    .lock                         held while a grid runs: a second grid on the same --out is refused
    tb/<label>_seed<k>/<env>/...   tensorboard runs: `tensorboard --logdir <out>/tb` shows them side by side
    runs/<label>/seed<k>/         <label>: an algorithm, or a variant of it such as tedqn@n_targets=6
        hyperparams.yml           the exact entry this run used (with the Q-diagnostic callback added)
        train.log                 stdout and stderr of the run
        logs/                     the zoo's log folder (model, evaluations.npz, monitor.csv, config)
        q_diagnostic.npz          the held-out Q / overestimation series
        status.json               written last: {"state": "done" | "non-finite" | "failed", "code", ...}

A run counts as finished only once its ``status.json`` says ``done``, or ``non-finite`` where the non-finite guard
stopped it (its ``result.json`` then holds the evaluations made before the stop; it is not rerun). Runs
checkpoint every ``checkpoint_freq`` env steps (default: a tenth of the budget) into
``logs/<algo>/<env>_1/checkpoints/``; an unfinished run is resumed from its newest checkpoint (the same final
model as an uninterrupted run), or redone from scratch when it has none. A run stopped after its training ended
but before its status was written (its final model is saved and whole) is not trained again: its results are
exported from its files. A finished run's checkpoints are deleted.
"""

import dataclasses
import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from sb3_tedqn.compare.provenance import code_version, machine
from sb3_tedqn.zoo import ZOO_ALGOS, hyperparams_file, validate_hyperparams
from sb3_tedqn.zoo.hyperparams import check_env, load_entry, parse_zoo_params, resolve_entry


def split_top_level(text: str) -> list[str]:
    """Split on the commas that are not inside braces or brackets."""
    parts, depth, current = [], 0, ""
    for char in text:
        depth += char in "{["
        depth -= char in "}]"
        if char == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    return [part for part in [*parts, current] if part.strip()]


def parse_label(label: str) -> tuple[str, dict[str, Any]]:
    """
    ``tedqn@n_targets=6,target_decay=0.8`` -> ("tedqn", {"n_targets": 6, "target_decay": 0.8}). Values are YAML,
    so a mapping works too: ``tedqn@target_mix={dqn: 0.5, ddqn: 0.5}``.
    """
    algo, _, spec = label.partition("@")
    overrides: dict[str, Any] = {}
    for item in split_top_level(spec):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"Algorithm variant {label!r}: expected key=value after '@', got {item!r}")
        overrides[key.strip()] = yaml.safe_load(value)
    return algo, overrides


@dataclasses.dataclass(frozen=True)
class GridSpec:
    env: str
    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    n_timesteps: int | None = None  # None: the hyperparameter file's budget
    setting: str | None = None
    conf_dir: str | None = None  # a folder of <algo>.yml files (default: the packaged ones)
    eval_freq: int = 2_000
    eval_episodes: int = 10
    q_eval_freq: int = 2_000
    params: tuple[str, ...] = ()  # extra zoo `-params key:value` overrides, applied to every run
    checkpoint_freq: int | None = None  # env steps between checkpoints (None: a tenth of the budget; 0: none)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    grid: GridSpec
    label: str  # the algorithm, or a variant of it: tedqn@n_targets=6
    seed: int
    folder: str

    @property
    def algo(self) -> str:
        return parse_label(self.label)[0]

    @property
    def name(self) -> str:
        return f"{self.label}_seed{self.seed}"


def hyperparams_path(grid: GridSpec, algo: str) -> Path:
    return Path(grid.conf_dir) / f"{algo}.yml" if grid.conf_dir else hyperparams_file(algo)


def run_entry(grid: GridSpec, label: str, folder: str) -> dict[str, Any]:
    """The hyperparameter entry of one run: the file's entry, the variant's values, the budget, the Q callback."""
    algo, overrides = parse_label(label)
    entry = {**load_entry(hyperparams_path(grid, algo), grid.env, grid.setting, algo, grid.n_timesteps), **overrides}
    if grid.n_timesteps is not None:
        entry["n_timesteps"] = int(grid.n_timesteps)
    entry = resolve_entry(entry)  # e.g. exploration_steps -> exploration_fraction of this budget
    callbacks = entry.get("callback", [])
    callbacks = [callbacks] if isinstance(callbacks, (str, dict)) else list(callbacks)
    diagnostic, mine = "sb3_tedqn.callbacks.QDiagnosticCallback", {"eval_freq": grid.q_eval_freq, "log_path": folder}
    for index, callback in enumerate(callbacks):  # the entry's own diagnostic keeps its other arguments
        if callback == diagnostic or (isinstance(callback, dict) and diagnostic in callback):
            given = callback[diagnostic] if isinstance(callback, dict) else None
            callbacks[index] = {diagnostic: {**(given or {}), **mine}}
            break
    else:
        callbacks.append({diagnostic: mine})
    entry["callback"] = callbacks
    return entry


def run_checkpoint(folder: Path, warn: bool = True) -> Path | None:
    """
    The newest valid checkpoint of an unfinished run's folder, if it has one (damaged ones are skipped, with a
    warning). Raises ``CheckpointError`` when it has checkpoints and none is valid.
    """
    from sb3_tedqn.checkpoint import latest_checkpoint

    for checkpoints in sorted(folder.glob("logs/*/*/checkpoints")):
        found = latest_checkpoint(str(checkpoints), warn=warn)
        if found is not None:
            return Path(found)
    return None


def _checkpoint_or_none(folder: Path) -> Path | None:
    """For the progress line: the checkpoint a run will resume from (execute_run reports the damaged ones)."""
    from sb3_tedqn.checkpoint import CheckpointError

    try:
        return run_checkpoint(folder, warn=False)
    except CheckpointError:
        return None


def _die_with_parent() -> None:  # pragma: no cover (runs in the child)
    """A training process that outlives a killed grid would race the resumed one on its folder: on Linux it is
    killed with its parent."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def execute_run(run: RunSpec) -> dict[str, Any]:
    """
    Run one (algo, seed) through `sb3-tedqn train` in a subprocess; write its status last. Never raises.
    An unfinished run with a checkpoint is resumed from it (``--resume``); one without is redone from scratch.
    """
    from sb3_tedqn.checkpoint import CheckpointError

    folder = Path(run.folder)
    if finished_model(folder, run.algo, run.grid.env) is not None:  # stopped after training, before its status
        status = {"state": "done", "returncode": 0, "log": str(folder / "train.log"), "algo": run.label, "seed": run.seed,
                  "code": code_version(), "machine": machine(), "exported_after_stop": True}  # fmt: skip
        return _finish(folder, run, status)
    try:
        checkpoint = run_checkpoint(folder) if folder.exists() else None
    except CheckpointError as error:  # checkpoints, all damaged: the run fails and its folder is left as it is
        reason = f"{error} (nothing was deleted; remove {folder} to run it again from the start)"
        status = {"state": "failed", "reason": reason, "algo": run.label, "seed": run.seed, "code": code_version(),
                  "machine": machine()}  # fmt: skip
        _write_status(folder, status)
        return status
    if folder.exists() and checkpoint is None:
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = folder.parent.parent.parent
    conf = folder / "hyperparams.yml"
    entry = run_entry(run.grid, run.label, str(folder))
    conf.write_text(yaml.safe_dump({run.grid.env: entry}))
    freq = run.grid.checkpoint_freq
    freq = max(int(entry["n_timesteps"]) // 10, 1) if freq is None else freq
    command = [
        sys.executable, "-m", "sb3_tedqn", "train", "--algo", run.algo, "--env", run.grid.env, "--seed", str(run.seed),
        "-conf", str(conf), "-f", str(folder / "logs"), "-tb", str(out / "tb" / run.name),
        "--eval-freq", str(run.grid.eval_freq), "--eval-episodes", str(run.grid.eval_episodes), "--num-threads", "1",
        "--n-eval-envs", "1", "--log-interval", "-1",
    ]  # fmt: skip
    if run.grid.params:
        command += ["-params", *run.grid.params]
    if freq:
        command += ["--checkpoint-freq", str(freq)]
    if checkpoint is not None:
        command += ["--resume"]
    start = time.time()
    with open(folder / "train.log", "a" if checkpoint else "w") as log:
        if checkpoint is not None:
            print(f"== resumed from {checkpoint}", file=log, flush=True)
        code = subprocess.run(
            command, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        ).returncode  # fmt: skip
    status = {"state": "done" if code == 0 else "failed", "returncode": code, "seconds": time.time() - start,
              "log": str(folder / "train.log"), "algo": run.label, "seed": run.seed, "code": code_version(),
              "machine": machine()}  # fmt: skip
    if checkpoint is not None:
        status["resumed_from"] = checkpoint.name
    return _finish(folder, run, status)


#: The state of a run that the non-finite guard stopped (``check_finite=True``): it is not rerun, since the guard
#: stops it before any parameter is updated and a rerun would stop at the same step
NON_FINITE = "non-finite"
#: The states of a run that a rerun of its grid does not run again
SETTLED = ("done", NON_FINITE)


def non_finite_stop(log: Path) -> str | None:
    """The message of the ``NonFiniteError`` that ended a run, read from its ``train.log``, or None."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return None
    found = [line for line in lines if "NonFiniteError: " in line]
    return found[-1].split("NonFiniteError: ", 1)[1].strip() if found else None


def _finish(folder: Path, run: RunSpec, status: dict[str, Any]) -> dict[str, Any]:
    """A run's last steps: once its training ended well, delete its checkpoints and export its results; then
    write its status. A run that the non-finite guard stopped keeps its checkpoints and exports the evaluations it
    made, marked as stopped (``result.json``'s ``stopped``)."""
    reason = non_finite_stop(folder / "train.log") if status["state"] == "failed" else None
    if reason is not None:
        try:
            export_result(folder, run.algo, run.grid.env, stopped=reason)
            status.update(state=NON_FINITE, reason=reason)
        except (OSError, ValueError, KeyError) as error:
            status["reason"] = f"stopped on a non-finite value; no results to export: {error!r}"
    if status["state"] == "done":
        for checkpoints in folder.glob("logs/*/*/checkpoints"):
            shutil.rmtree(checkpoints, ignore_errors=True)  # the run is done: its final model is saved
        try:
            export_result(folder, run.algo, run.grid.env)
        except (OSError, ValueError, KeyError) as error:
            status.update(state="failed", reason=f"no results to export: {error!r}")
    _write_status(folder, status)
    return status


def zoo_name(env: str) -> str:
    """The name RL Zoo gives an env's run folders and model files: its id with ``/`` as ``-`` (``MinAtar/Breakout-v1``
    is saved as ``MinAtar-Breakout-v1_1/MinAtar-Breakout-v1.zip``), as its ``EnvironmentName`` writes it."""
    from huggingface_sb3 import EnvironmentName

    return str(EnvironmentName(env))


def finished_model(folder: Path, algo: str, env: str) -> Path | None:
    """
    The final model of a run whose training ended, if its folder has one that is whole. The zoo saves it after the
    last evaluation, so every series the results need is written by then. A damaged one (the run was stopped while
    saving it) is deleted, so that the run resumes from its checkpoint and saves it again.
    """
    import zipfile

    name = zoo_name(env)
    for model in sorted(folder.glob(f"logs/{algo}/{name}_*/{name}.zip")):
        try:
            with zipfile.ZipFile(model) as archive:
                if archive.testzip() is None and {"data", "policy.pth"} <= set(archive.namelist()):
                    return model
        except (OSError, zipfile.BadZipFile):
            pass
        model.unlink()
    return None


def export_result(folder: Path, algo: str, env: str, stopped: str | None = None) -> None:
    """
    Write ``result.json``: the run's evaluation, episode and Q-diagnostic series, in plain JSON (committable).
    ``stopped``: the reason a run ended before its budget; it is recorded, and the run may have no evaluation yet.
    """
    import numpy as np

    name = zoo_name(env)
    logs = sorted((folder / "logs").glob(f"{algo}/{name}_*"))
    if not logs:
        raise ValueError(f"no zoo log folder under {folder / 'logs'}")
    result: dict[str, Any] = {"timesteps": [], "episode_returns": []}
    if stopped is None or (logs[0] / "evaluations.npz").exists():
        evaluations = np.load(logs[0] / "evaluations.npz")
        result = {"timesteps": evaluations["timesteps"].tolist(), "episode_returns": evaluations["results"].tolist()}
    if stopped is not None:
        result["stopped"] = stopped
    monitors = sorted(logs[0].glob("*monitor.csv"))
    if monitors:
        lengths = np.loadtxt(monitors[0], delimiter=",", skiprows=2, usecols=1, ndmin=1)
        result["episode_ends"] = np.cumsum(lengths).astype(int).tolist()
    if (folder / "q_diagnostic.npz").exists():
        result["q"] = {key: value.tolist() for key, value in np.load(folder / "q_diagnostic.npz").items()}
    engaged = _engage_record(logs[0] / f"{name}.zip")
    if engaged is not None:
        result["engage"] = engaged
    (folder / "result.json").write_text(json.dumps(result))


def _engage_record(model_file: Path) -> dict[str, Any] | None:
    """Whether and when a ``TEDQN(engage=...)`` run engaged its ensemble, from its final model's saved data."""
    import zipfile

    if not model_file.exists():
        return None
    with zipfile.ZipFile(model_file) as archive:
        state = json.loads(archive.read("data")).get("engage_state")
    return None if not state else {key: state[key] for key in ("engaged", "engaged_at", "reason")}


def run_status(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / "status.json").read_text())
    except (OSError, ValueError):
        return None


def grid_runs(grid: GridSpec, out: Path) -> list[RunSpec]:
    # seed-major (every algorithm's first seed, then the second, ...): a grid stopped early stays like for like
    return [
        RunSpec(grid, label, seed, str(out / "runs" / label / f"seed{seed}")) for seed in grid.seeds for label in grid.algos
    ]


@contextmanager
def grid_lock(out: Path) -> Iterator[None]:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as error:
            raise RuntimeError(
                f"Another grid is running on {out} (it holds {out / '.lock'}); refusing to start a second."
            ) from error
        yield


def validate_grid(grid: GridSpec) -> None:
    """Validate the env and every hyperparameter entry (with its variant and -params), before anything is written."""
    unknown = [label for label in grid.algos if parse_label(label)[0] not in ZOO_ALGOS]
    if unknown:
        raise ValueError(f"Unknown algorithm(s) {unknown}; known: {', '.join(ZOO_ALGOS)}")
    check_env(grid.env, ZOO_ALGOS[parse_label(grid.algos[0])[0]])
    params = parse_zoo_params(grid.params, source="compare -params")
    for label in grid.algos:
        algo, variant = parse_label(label)
        path = hyperparams_path(grid, algo)
        validate_hyperparams(path, ZOO_ALGOS[algo], grid.env, grid.setting, n_timesteps=grid.n_timesteps)
        # the entry with the variant's values, then with -params on top (as the run applies them), must be valid too
        validate_hyperparams(path, ZOO_ALGOS[algo], grid.env, grid.setting, overrides=variant,
                             source=f"variant {label!r}", n_timesteps=grid.n_timesteps)  # fmt: skip
        if params:
            source = f"compare -params {' '.join(grid.params)}" + (f" with variant {label!r}" if variant else "")
            validate_hyperparams(path, ZOO_ALGOS[algo], grid.env, grid.setting, overrides={**variant, **params},
                                 source=source, n_timesteps=grid.n_timesteps)  # fmt: skip


def check_grid(grid: GridSpec, out: Path) -> None:
    """That a rerun on ``out`` is the same grid; writes (or extends) its ``grid.json``."""
    spec_file = out / "grid.json"
    if spec_file.exists():
        saved = json.loads(spec_file.read_text())
        # what a rerun may change (the results do not depend on it) or what is recorded, not asked for
        free = ("algos", "seeds", "checkpoint_freq", "code")
        same = {k: v for k, v in saved.items() if k not in free}
        mine = {k: v for k, v in grid.to_json().items() if k not in free}
        if json.loads(json.dumps(mine)) != same:
            raise ValueError(f"{spec_file} describes another grid ({same}); use another --out or the same flags")
        merged = {  # a rerun may add algorithms or seeds; the order of first appearance is kept
            **saved,
            "algos": saved["algos"] + [a for a in grid.algos if a not in saved["algos"]],
            "seeds": saved["seeds"] + [s for s in grid.seeds if s not in saved["seeds"]],
        }
    else:
        merged = grid.to_json()
    spec_file.write_text(json.dumps(merged, indent=2))


class Progress:
    """One line per change and a summary every ``interval`` seconds: done / running / failed, elapsed, ETA."""

    def __init__(self, total: int, workers: int, already_done: int, interval: float = 30.0, stream: Any = None) -> None:
        self.total, self.workers, self.interval = total, workers, interval
        self.done, self.failed, self.running = already_done, 0, 0
        self.start, self.last = time.time(), 0.0
        self.durations: list[float] = []
        self.stream = stream or sys.stdout

    def eta(self) -> str:
        remaining = self.total - self.done - self.failed
        if not self.durations or remaining <= 0:
            return "unknown" if remaining > 0 else "0s"
        seconds = sum(self.durations) / len(self.durations) * remaining / max(1, self.workers)
        return f"{seconds:.0f}s"

    def line(self, event: str = "") -> None:
        elapsed = time.time() - self.start
        print(f"[grid {self.done}/{self.total} done, {self.running} running, {self.failed} failed, elapsed {elapsed:.0f}s, "
              f"ETA {self.eta()}] {event}", file=self.stream, flush=True)  # fmt: skip
        self.last = time.time()

    def tick(self) -> None:
        if time.time() - self.last >= self.interval:
            self.line()


Executor = Callable[[list[RunSpec], int, Progress], list[dict[str, Any]]]


def local_executor(runs: list[RunSpec], workers: int, progress: Progress) -> list[dict[str, Any]]:
    """Each worker thread runs one training subprocess at a time: a run that crashes or is killed fails alone."""
    results: list[dict[str, Any]] = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending: dict[Future, RunSpec] = {}
        queue = list(runs)
        while queue or pending:
            while queue and len(pending) < workers:
                run = queue.pop(0)
                checkpoint = _checkpoint_or_none(Path(run.folder))
                pending[pool.submit(execute_run, run)] = run
                progress.running = len(pending)
                progress.line(f"started {run.name}" + (f" (resuming from {checkpoint.name})" if checkpoint else ""))
            finished, _ = wait(list(pending), timeout=5, return_when=FIRST_COMPLETED)
            for future in finished:
                run = pending.pop(future)
                try:
                    status = future.result()
                except Exception as error:  # the worker itself failed (disk full, ...)
                    status = _crashed(run, error)
                results.append(status)
                _account(progress, run, status, len(pending))
            progress.tick()
    return results


def _crashed(run: RunSpec, error: BaseException) -> dict[str, Any]:
    """The status of a run whose worker died before it could write one; written for it (a rerun redoes it)."""
    status = {"state": "failed", "algo": run.label, "seed": run.seed, "log": str(Path(run.folder) / "train.log")}
    status["reason"] = repr(error)
    _write_status(Path(run.folder), status)
    return status


def _write_status(folder: Path, status: dict[str, Any]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "status.json.tmp"
    tmp.write_text(json.dumps(status))
    os.replace(tmp, folder / "status.json")


def _account(progress: Progress, run: RunSpec, status: dict[str, Any], running: int) -> None:
    progress.running = running
    if status["state"] == "done":
        progress.done += 1
        if "seconds" in status:
            progress.durations.append(status["seconds"])
            progress.line(f"finished {run.name} in {status['seconds']:.0f}s")
        else:  # its training had ended before the grid was stopped
            progress.line(f"finished {run.name}: its training had ended; results exported")
    elif status["state"] == NON_FINITE:  # an outcome of its hyperparameters, not a fault: counted as settled
        progress.done += 1
        progress.line(f"stopped {run.name} on a non-finite value: {status['reason']}")
    else:
        progress.failed += 1
        progress.line(f"FAILED {run.name}: see {status.get('log')}")


def ray_executor(address: str | None) -> Executor:
    def execute(runs: list[RunSpec], workers: int, progress: Progress) -> list[dict[str, Any]]:
        import ray

        if address is None:
            # A local Ray instance starts its workers at nice 15: beside any other work (a second grid, a test
            # process) the runs then crawl (a test's two 1,000-step CartPole-v1 runs: 450 s; at nice 0, 44 s).
            os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)
        # A task whose worker dies is retried (max_retries) and, since the run's folder holds its checkpoints,
        # resumes from the last one: --out must be on a filesystem that every node of the cluster shares.
        remote = ray.remote(num_cpus=1, max_retries=3)(execute_run)
        refs = {remote.remote(run): run for run in runs}
        progress.running = min(len(refs), workers)
        progress.line(f"submitted {len(refs)} runs to Ray")
        results = []
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=5)
            for ref in ready:
                run = refs.pop(ref)
                try:
                    status = ray.get(ref)
                except Exception as error:
                    status = _crashed(run, error)
                results.append(status)
                _account(progress, run, status, min(len(refs), workers))
            progress.tick()
        return results

    return execute


def run_grid(
    grid: GridSpec, out: str | Path, workers: int = 2, executor: Executor | None = None, interval: float = 30.0
) -> list[dict[str, Any]]:
    """Run what is missing of the grid on ``out``; return the status of every run of the grid."""
    out = Path(out)
    validate_grid(grid)  # a bad grid stops before its folder is made
    with grid_lock(out):
        check_grid(grid, out)
        runs = grid_runs(grid, out)
        todo = [run for run in runs if (run_status(Path(run.folder)) or {}).get("state") not in SETTLED]
        progress = Progress(len(runs), workers, already_done=len(runs) - len(todo), interval=interval)
        progress.line(f"{len(todo)} of {len(runs)} runs to do on {out}")
        if todo:
            (executor or local_executor)(todo, workers, progress)
        progress.line("grid finished")
        statuses = [run_status(Path(run.folder)) or {"state": "missing", "algo": run.label, "seed": run.seed} for run in runs]
        record_codes(out, statuses)
    return statuses


def record_codes(out: Path, statuses: list[dict[str, Any]]) -> None:
    """``grid.json``'s ``code``: each distinct code version (package version, commit) of the grid's finished runs,
    ``{}`` for runs that predate the recording."""
    spec_file = out / "grid.json"
    spec = json.loads(spec_file.read_text())
    codes: list[dict[str, Any]] = []
    for status in statuses:
        code = status.get("code") or {}
        if status.get("state") in SETTLED and code not in codes:
            codes.append(code)
    spec["code"] = codes
    spec_file.write_text(json.dumps(spec, indent=2))
