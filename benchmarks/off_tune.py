"""
The off-tune study's grids (docs/off-tune.md): on each task, DQN, DQN + LayerNorm and the recommended setting on
the task's entry and on the entry with one hyperparameter changed (the learning rate or the target period, by the
multipliers below), one ``sb3-tedqn compare`` grid a task.

    python -m benchmarks.off_tune --print                    # the compare commands, one a task
    python -m benchmarks.off_tune --out runs/off-tune        # run them in turn (resumable: rerun to go on)
    python -m benchmarks.off_tune --out runs/off-tune --tasks CartPole-v1
    python -m benchmarks.off_tune --out runs/off-tune --export docs/results   # the settled runs' files, to commit
    python -m benchmarks.off_tune --out runs/off-tune --restore docs/results  # a new machine: go on from them
    python -m benchmarks.off_tune --report docs/results      # each complete grid's reports (sensitivity, values,
                                                             # and the page's P's on each side: sides.md); once
                                                             # all six are: the aggregate and the page's rule
                                                             # (benchmarks/off_tune_rule.py: decision.md)

The entry's own cells are the committed grids' runs of the same seeds (a test shows that the code reproduces
them): they are copied into each grid's folder before its first run, so that ``compare`` counts them as done.
"""

import argparse
import json
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from sb3_tedqn.compare.grid import SETTLED, record_codes
from sb3_tedqn.compare.sensitivity import ENTRY, improvement
from sb3_tedqn.zoo import hyperparams_file
from sb3_tedqn.zoo.hyperparams import load_entry

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
ARMS = ("dqn", "dqn@layer_norm=true", "tedqn@layer_norm=true,target_decay=0.2")
LOW_DIMENSIONAL = {"learning_rate": (0.25, 4, 16), "target_update_interval": (0.1, 4)}
PIXELS = {"learning_rate": (4,), "target_update_interval": (0.1,)}
RECOMMENDED, LAYER_NORM = ARMS[2], ARMS[1]
PAIRS = ((RECOMMENDED, "dqn"), (LAYER_NORM, "dqn"), (RECOMMENDED, LAYER_NORM))
NAMES = {RECOMMENDED: "recommended", LAYER_NORM: "DQN + LN", "dqn": "DQN"}
#: the sensitivity report's --pair and --name arguments (the page's three pairs, each arm by its name)
PAIR_ARGS = [arg for a, b in PAIRS for arg in ("--pair", a, b)] + [
    arg for label, name in NAMES.items() for arg in ("--name", label, name)
]


@dataclass(frozen=True)
class Task:
    env: str
    reference: str  # the committed grid whose runs are the entry's cells
    seeds: tuple[int, ...]
    eval_freq: int
    multipliers: dict[str, tuple[float, ...]]
    threshold: float  # the page's: a configuration works for an arm when its median final score reaches it
    r_max: float  # the largest reward of one step: the bound on true values is max(r_max, 0) / (1 - gamma)
    setting: str | None = None

    @property
    def name(self) -> str:
        return f"{self.env.replace('/', '-')}-off-tune"

    def entry(self) -> dict:
        return load_entry(hyperparams_file("dqn"), self.env, self.setting)

    def values(self) -> dict[str, list[str]]:
        """key -> the changed values, as written in the labels (decimal, read back by YAML as numbers)."""
        entry, values = self.entry(), {}
        for key, multipliers in self.multipliers.items():
            written = []
            for multiplier in multipliers:
                value = float(entry[key]) * multiplier
                text = f"{value:.6g}" if key == "learning_rate" else str(round(value))
                if not isinstance(yaml.safe_load(text), (int, float)):
                    raise ValueError(f"{key}={text} would not read back as a number")
                written.append(text)
            values[key] = written
        return values

    def labels(self) -> list[str]:
        changed = [f"{key}={value}" for key, values in self.values().items() for value in values]
        return [*ARMS, *(f"{arm}{',' if '@' in arm else '@'}{change}" for change in changed for arm in ARMS)]

    def command(self, out: Path) -> list[str]:
        command = ["sb3-tedqn", "compare", "--env", self.env, "--full", "--seed-list", *map(str, self.seeds),
                   "--algos", *self.labels(), "--eval-freq", str(self.eval_freq), "--eval-episodes", "10",
                   "--workers", "2", "--out", str(out / self.name)]  # fmt: skip
        return [*command[:4], "--setting", self.setting, *command[4:]] if self.setting else command

    def value_bound(self) -> float:
        return max(self.r_max, 0.0) / (1.0 - float(self.entry().get("gamma", 0.99)))

    def reports(self, results: Path) -> list[list[str]]:
        """The grid's two reports: the sensitivity report (the page's three pairs) and its curves and values."""
        grid = str(results / self.name)
        threshold = ["--threshold", f"{self.threshold:g}"]
        return [["sb3-tedqn", "report", grid, "--sensitivity", *self.multipliers, *threshold, *PAIR_ARGS],
                ["sb3-tedqn", "report", grid, *threshold, "--value-bound", f"{self.value_bound():g}"]]  # fmt: skip

    def settled(self, results: Path) -> int:
        """How many of the grid's runs under ``results`` are settled (done, or stopped on a non-finite value)."""
        statuses = (results / self.name / "runs" / label / f"seed{seed}" / "status.json"
                    for label in self.labels() for seed in self.seeds)  # fmt: skip
        return sum(status.exists() and json.loads(status.read_text()).get("state") in SETTLED for status in statuses)

    def size(self) -> int:
        return len(self.labels()) * len(self.seeds)


LOW = tuple(range(30, 35))
TASKS = {
    task.env: task
    for task in (
        Task("CartPole-v1", "CartPole-v1-adopt-confirm", LOW, 5_000, LOW_DIMENSIONAL, 475, 1),
        Task("MountainCar-v0", "MountainCar-v0-adopt-confirm", LOW, 10_000, LOW_DIMENSIONAL, -110, -1),
        Task("Acrobot-v1", "Acrobot-v1-adopt-confirm", LOW, 10_000, LOW_DIMENSIONAL, -100, 0),
        Task("LunarLander-v3", "LunarLander-v3-adopt-confirm", LOW, 10_000, LOW_DIMENSIONAL, 200, 100),  # landing
        Task("MinAtar/Breakout-v1", "MinAtar-Breakout-v1", tuple(range(5)), 50_000, PIXELS, 9, 1, "minatar-1m"),
        Task("MinAtar/Asterix-v1", "MinAtar-Asterix-v1", tuple(range(5)), 50_000, PIXELS, 6, 1, "minatar-1m"),
    )
}


def seed_entry_cells(task: Task, out: Path) -> int:
    """Copy the reference grid's finished runs of the entry's arms and seeds into the grid's folder (once)."""
    copied = 0
    for arm in ARMS:
        for seed in task.seeds:
            source = RESULTS / task.reference / "runs" / arm / f"seed{seed}"
            target = out / task.name / "runs" / arm / f"seed{seed}"
            if not (target / "status.json").exists():
                target.mkdir(parents=True, exist_ok=True)
                for name in ("result.json", "status.json"):  # the status last: it marks the run as done
                    shutil.copy2(source / name, target / name)
                copied += 1
    return copied


def copy_settled(source: Path, target: Path, overwrite: bool = True) -> int:
    """Copy a grid's committable files (``grid.json``, each settled run's ``result.json`` and ``status.json``, the
    status last) from ``source`` to ``target``; returns the number of runs copied. Runs still going are left out;
    without ``overwrite``, so are runs ``target`` holds already. With ``overwrite`` (an export), ``target``'s
    ``grid.json`` names the code versions of the runs it holds, as a finished grid's does (``compare`` writes them
    into ``source``'s only when the grid finishes)."""
    if not (source / "grid.json").exists():
        return 0
    target.mkdir(parents=True, exist_ok=True)
    if overwrite or not (target / "grid.json").exists():
        shutil.copy2(source / "grid.json", target / "grid.json")
    copied = 0
    for status in sorted(source.glob("runs/*/seed*/status.json")):
        run = target / status.parent.relative_to(source)
        if not overwrite and (run / "status.json").exists():
            continue
        if json.loads(status.read_text()).get("state") in SETTLED and (status.parent / "result.json").exists():
            run.mkdir(parents=True, exist_ok=True)
            for name in ("result.json", "status.json"):
                shutil.copy2(status.parent / name, run / name)
            copied += 1
    if overwrite:
        record_codes(target, [json.loads(f.read_text()) for f in sorted(target.glob("runs/*/seed*/status.json"))])
    return copied


def export(task: Task, out: Path, to: Path) -> int:
    """The grid's settled runs, from ``out`` to ``to`` (to commit them)."""
    return copy_settled(out / task.name, to / task.name)


def restore(task: Task, committed: Path, out: Path) -> int:
    """The grid's committed runs, from ``committed`` into ``out`` where it has none (a new machine goes on from
    them: ``compare`` counts them as done)."""
    return copy_settled(committed / task.name, out / task.name, overwrite=False)


def side(config: str) -> str | None:
    """The page's side of a configuration of the sensitivity report ("<key> x<multiplier>"): "fast" where the
    target moves faster (a higher learning rate, a shorter target period), "slow" where it moves slower; None for
    the entry."""
    if config == ENTRY:
        return None
    key, multiplier = config.rsplit(" x", 1)
    return "fast" if (float(multiplier) > 1) == (key == "learning_rate") else "slow"


def sides(task: Task, results: Path, reps: int = 2000) -> dict[str, dict]:
    """The page's three P's on each side of the task's grid (its configurations on that side as tasks, stratified
    over them), from the grid's ``sensitivity.json``: side -> {"configs": [...], pair -> {"finals", "areas"}}."""
    cells = json.loads((results / task.name / "sensitivity.json").read_text())["cells"]
    found = {}
    for name in ("fast", "slow"):
        configs = [config for config in cells if side(config) == name]
        if configs:
            chosen = [cells[config] for config in configs]
            found[name] = {"configs": configs, **{f"{a} > {b}": {measure: improvement(chosen, a, b, measure, reps)
                                                                 for measure in ("finals", "areas")}
                                                  for a, b in PAIRS}}  # fmt: skip
    return found


def write_sides(task: Task, results: Path) -> str:
    """``sides.md`` and ``sides.json`` beside the grid's sensitivity report; returns the text."""
    found = sides(task, results)
    fmt = lambda p: "—" if p is None else f"{p['point']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]"  # noqa: E731
    lines = [f"# {task.env}: P(A > B) on each side", "",
             "Each side's configurations as tasks, the bootstrap stratified over them (2,000 draws): the fast side "
             "has the target moving faster (a higher learning rate, a shorter target period), the slow side slower.",
             "", "| pair | side | configurations | final score | area |", "|---|---|---|---|---|"]  # fmt: skip
    for a, b in PAIRS:
        for name, found_side in found.items():
            p = found_side[f"{a} > {b}"]
            lines.append(f"| {NAMES[a]} > {NAMES[b]} | {name} | {', '.join(found_side['configs'])} | "
                         f"{fmt(p['finals'])} | {fmt(p['areas'])} |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    (results / task.name / "sides.md").write_text(text)
    (results / task.name / "sides.json").write_text(json.dumps(found, indent=1))
    return text


def report(envs: list[str], results: Path, dry: bool = False) -> int:
    """Each complete grid's two reports, then, once every task's grid is complete, the aggregate over them
    (rule (a)) into ``results/off-tune``, and each complete grid's P's on each side (``sides.md``); a partial grid
    is named with its count and left alone. Once every grid is complete, the page's rule on them
    (``results/off-tune/decision.md``)."""
    complete = []
    for env in envs:
        task = TASKS[env]
        settled, size = task.settled(results), task.size()
        print(f"== {task.name}: {settled}/{size} runs settled" + ("" if settled == size else ", partial: no report"))
        if settled == size:
            complete.append(task)
    commands = [command for task in complete for command in task.reports(results)]
    if len(complete) == len(TASKS):
        commands.append(["sb3-tedqn", "report", str(results / "off-tune"), "--sensitivity", *LOW_DIMENSIONAL,
                         "--grids", *(str(results / task.name) for task in complete), *PAIR_ARGS])  # fmt: skip
    for command in commands:
        print(shlex.join(command), flush=True)
        if not dry and (code := subprocess.run(command).returncode) != 0:
            return code
    for task in complete:
        print(f"sides: {results / task.name / 'sides.md'}")
        if not dry:
            print(write_sides(task, results), flush=True)
    if len(complete) == len(TASKS):  # the page's rule, on the reports just written
        rule = [sys.executable, "-m", "benchmarks.off_tune_rule", str(results)]
        print(shlex.join(rule), flush=True)
        if not dry:
            return subprocess.run(rule).returncode
    return 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/off-tune"))
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--print", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--export", type=Path, default=None, metavar="DIR", help="copy the settled runs to DIR, run nothing")
    parser.add_argument("--restore", type=Path, default=None, metavar="DIR",
                        help="first copy DIR's committed runs into --out where it has none (a new machine)")  # fmt: skip
    parser.add_argument("--report", type=Path, default=None, metavar="DIR",
                        help="render each complete grid's reports in DIR (the committed grids), run nothing else")  # fmt: skip
    args = parser.parse_args()
    if args.report is not None:
        sys.exit(report(args.tasks, args.report, args.print))
    for env in args.tasks:
        task = TASKS[env]
        if args.export is not None:
            print(f"{task.name}: {export(task, args.out, args.export)} runs")
            continue
        command = task.command(args.out)
        if args.print:
            print(" ".join(command))
            continue
        if args.restore is not None:
            print(f"== {env}: {restore(task, args.restore, args.out)} committed runs restored from {args.restore}")
        print(f"== {env}: {seed_entry_cells(task, args.out)} entry cells copied from {task.reference}", flush=True)
        code = subprocess.run(command).returncode
        if code not in (0, 1):  # 1: some run failed (it is retried by a rerun); anything else stops the study
            sys.exit(code)


if __name__ == "__main__":
    main()
