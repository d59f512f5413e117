"""
``sb3-tedqn compare`` and ``sb3-tedqn report``.

    sb3-tedqn compare --env CartPole-v1                          # dqn ddqn dsn tedqn x 3 seeds, a few minutes
    sb3-tedqn compare --env CartPole-v1 --algos dqn ddqn dsn tedqn --seeds 5 --out runs/cartpole --full
    sb3-tedqn compare --env CartPole-v1 --algos dqn tedqn tedqn@n_targets=6   # variants of an algorithm
    sb3-tedqn compare ... --backend ray [--address auto]         # each run a Ray task
    sb3-tedqn report runs/cartpole                               # re-render the report, no training
    sb3-tedqn report runs/all --aggregate runs/a runs/b --pair tedqn dqn   # P(A > B) over several tasks
    sb3-tedqn report runs/all --summary runs/a runs/b            # P(TEDQN > X) per task, one table and figure
    sb3-tedqn report runs/sweep --sensitivity learning_rate --pair tedqn dqn   # which arm works off the entry
"""

import argparse
import sys
from pathlib import Path
from typing import NoReturn
from collections.abc import Sequence

import yaml

from sb3_tedqn.compare.grid import NON_FINITE, SETTLED, GridSpec, ray_executor, run_grid
from sb3_tedqn.compare.report import make_report

#: The default budget of `compare` without --full / --n-timesteps: a few minutes on a laptop
QUICK_TIMESTEPS = 15_000


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-tedqn", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    compare = sub.add_parser("compare", help="run an (algorithm x seed) grid and write its report")
    compare.add_argument("--env", required=True)
    compare.add_argument("--algos", nargs="+", default=["dqn", "ddqn", "dsn", "tedqn"],
                         help="algorithms, or variants written algo@key=value,key=value (e.g. tedqn@n_targets=6)")  # fmt: skip
    compare.add_argument("--seeds", type=int, default=3, help="number of seeds (0, 1, ... N-1), the same for every algorithm")
    compare.add_argument("--seed-list", type=int, nargs="+", default=None, help="explicit seeds (instead of --seeds)")
    compare.add_argument("--out", default=None, help="output folder (default runs/<env>)")
    budget = compare.add_mutually_exclusive_group()
    budget.add_argument("-n", "--n-timesteps", type=int, default=None, help=f"steps per run (default {QUICK_TIMESTEPS})")
    budget.add_argument("--full", action="store_true", help="the hyperparameter file's own budget (n_timesteps)")
    compare.add_argument("--workers", type=int, default=2, help="parallel runs")
    compare.add_argument(
        "--checkpoint-freq",
        type=int,
        default=None,
        help="env steps between a run's checkpoints (default: a tenth of its budget; 0: none). "
        "An unfinished run resumes from its last checkpoint",
    )
    compare.add_argument("--conf-dir", default=None, help="a folder of <algo>.yml hyperparameter files")
    compare.add_argument("--setting", default=None, help="use the entries <setting>/<env> (e.g. paper)")
    compare.add_argument("--eval-freq", type=int, default=None, help="evaluate every N steps (default: budget / 20)")
    compare.add_argument("--eval-episodes", type=int, default=10)
    compare.add_argument("-params", "--hyperparams", nargs="+", default=(), help="zoo overrides for every run, key:value")
    compare.add_argument("--backend", choices=["local", "ray"], default="local")
    compare.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    compare.add_argument("--progress-interval", type=float, default=30.0, help="seconds between progress summaries")
    compare.add_argument("--bootstrap-reps", type=int, default=2000)
    report = sub.add_parser("report", help="re-render the report of a grid from its finished runs")
    report.add_argument("out")
    report.add_argument("--bootstrap-reps", type=int, default=2000)
    report.add_argument(
        "--summary",
        nargs="+",
        default=None,
        metavar="GRID",
        help="instead: one summary across the GRID folders' report.json (P(TEDQN > X), IQM) into OUT/summary.*",
    )
    report.add_argument(
        "--candidate",
        default=None,
        metavar="LABEL",
        help="with --summary: the label in TEDQN's place (its P(LABEL > B) read from each grid's pairs.json)",
    )
    report.add_argument(
        "--baselines", nargs="+", default=None, metavar="B", help="with --summary: the labels compared (default: "
        "dqn ddqn dsn adqn)"
    )  # fmt: skip
    report.add_argument(
        "--name", nargs=2, action="append", default=None, metavar=("LABEL", "NAME"),
        help="with --summary or --aggregate: the name a label is shown by (e.g. tedqn@layer_norm=true,target_decay=0.2 "
        "recommended)",
    )  # fmt: skip
    report.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="the score whose first step the report gives (default: the env's reward_threshold; MinAtar has none)",
    )
    report.add_argument(
        "--aggregate",
        nargs="+",
        default=None,
        metavar="GRID",
        help="instead: P(A > B) of each --pair over the GRID folders as tasks (rliable, stratified over tasks) "
        "into OUT/aggregate.*",
    )
    report.add_argument(
        "--first-seeds",
        type=int,
        default=None,
        metavar="N",
        help="the report of the grid's first N seeds only (report_first<N>.md/.json, no figures): how it read before it grew",
    )
    report.add_argument(
        "--sweep",
        default=None,
        metavar="KEY",
        help="also a sweep report over KEY, read from labels algo@KEY=value (e.g. target_update_interval)",
    )
    report.add_argument("--default", default=None, help="with --sweep: KEY's value for plain labels (the entry's)")
    report.add_argument(
        "--sensitivity",
        nargs="+",
        default=None,
        metavar="KEY",
        help="instead: the sensitivity report of a sweep changing one KEY at a time (labels arm@KEY=value): which arm "
        "works on which configuration, and each --pair's P(A > B) per configuration and over them (sensitivity.*)",
    )
    report.add_argument(
        "--grids", nargs="+", default=None, metavar="GRID",
        help="with --sensitivity: over every configuration of the GRID folders' sensitivity reports, into OUT",
    )  # fmt: skip
    report.add_argument("--floor", type=float, default=None, help="with --sensitivity: the score of a run's evaluations "
                        "after a non-finite stop (default: the grid's lowest evaluation)")  # fmt: skip
    report.add_argument(
        "--pair",
        nargs=2,
        action="append",
        default=None,
        metavar=("A", "B"),
        help="also P(A > B) with its 95%% interval for these two labels of the grid (pairs.md/.json); repeatable",
    )
    report.add_argument(
        "--value-bound",
        type=float,
        default=None,
        help="r_max / (1 - gamma), the bound on true values: the report counts the seeds whose held-out max Q "
        "passed it (with --sweep: counts as diverged)",
    )
    return parser


def _fail(message: str) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def _sensitivity(args: argparse.Namespace) -> None:
    from sb3_tedqn.compare.sensitivity import make_sensitivity, make_sensitivity_aggregate

    pairs, names = [(a, b) for a, b in args.pair or []], dict(args.name or [])
    if not pairs:
        _fail("--sensitivity needs at least one --pair A B (arms, e.g. --pair tedqn dqn)")
    try:
        if args.grids:
            make_sensitivity_aggregate(args.grids, args.out, pairs, names, reps=args.bootstrap_reps)
        elif not (Path(args.out) / "grid.json").is_file():
            _fail(f"report: {args.out} holds no grid (no grid.json); give the --out folder of a compare run")
        else:
            make_sensitivity(args.out, tuple(args.sensitivity), pairs, names, threshold=args.threshold,
                             floor=args.floor, reps=args.bootstrap_reps)  # fmt: skip
    except ValueError as error:
        _fail(str(error))


def _report(args: argparse.Namespace) -> None:
    if args.summary:
        from sb3_tedqn.compare.summary import BASELINES, CENTRAL, make_summary

        try:
            make_summary(args.summary, args.out, candidate=args.candidate or CENTRAL,
                         baselines=tuple(args.baselines or BASELINES), names=dict(args.name or []))  # fmt: skip
        except ValueError as error:
            _fail(str(error))
        return
    if args.sensitivity:
        _sensitivity(args)
        return
    if args.aggregate:
        from sb3_tedqn.compare.aggregate import make_aggregate

        try:
            make_aggregate(args.aggregate, [(a, b) for a, b in args.pair or []], args.out, reps=args.bootstrap_reps,
                           names=dict(args.name or []))  # fmt: skip
        except (ValueError, OSError) as error:
            _fail(str(error))
        return
    if not (Path(args.out) / "grid.json").is_file():
        _fail(f"report: {args.out} holds no grid (no grid.json); give the --out folder of a compare run")
    if args.first_seeds is not None:
        if args.first_seeds < 1:
            _fail(f"--first-seeds must be >= 1, got {args.first_seeds}")
        make_report(args.out, reps=args.bootstrap_reps, first_seeds=args.first_seeds, threshold=args.threshold,
                    value_bound=args.value_bound)  # fmt: skip
        return
    make_report(args.out, reps=args.bootstrap_reps, threshold=args.threshold, value_bound=args.value_bound)
    if args.pair:
        from sb3_tedqn.compare.report import make_pairs

        try:
            make_pairs(args.out, [(a, b) for a, b in args.pair], reps=args.bootstrap_reps)
        except ValueError as error:
            _fail(str(error))
    if args.sweep:
        from sb3_tedqn.compare.sweep import make_sweep_report

        if args.default is None or args.value_bound is None:
            _fail("--sweep needs --default and --value-bound")
        make_sweep_report(args.out, args.sweep, yaml.safe_load(args.default), args.value_bound, reps=args.bootstrap_reps)


def main(argv: Sequence[str]) -> None:
    args = _parser().parse_args(list(argv))
    if args.command == "report":
        _report(args)
        return
    if args.n_timesteps is not None and args.n_timesteps <= 0:
        _fail(f"-n/--n-timesteps must be a positive number of env steps, got {args.n_timesteps}")
    n_timesteps = None if args.full else (QUICK_TIMESTEPS if args.n_timesteps is None else args.n_timesteps)
    if n_timesteps == QUICK_TIMESTEPS and args.n_timesteps is None:
        print(f"Quick budget: {QUICK_TIMESTEPS} steps per run. For the hyperparameter file's full budget add --full.")
    eval_freq = args.eval_freq or max(500, (n_timesteps or 100_000) // 20)
    seeds = tuple(args.seed_list) if args.seed_list else tuple(range(args.seeds))
    grid = GridSpec(
        env=args.env, algos=tuple(args.algos), seeds=seeds, n_timesteps=n_timesteps, setting=args.setting,
        conf_dir=args.conf_dir, eval_freq=eval_freq, eval_episodes=args.eval_episodes, q_eval_freq=eval_freq,
        params=tuple(args.hyperparams), checkpoint_freq=args.checkpoint_freq,
    )  # fmt: skip
    out = args.out or f"runs/{args.env}"
    executor = ray_executor(args.address) if args.backend == "ray" else None
    try:
        statuses = run_grid(grid, out, workers=args.workers, executor=executor, interval=args.progress_interval)
    except (RuntimeError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    for status in statuses:
        if status.get("state") == NON_FINITE:
            print(f"run {status.get('algo')} seed {status.get('seed')} stopped on a non-finite value: {status.get('reason')}")
    failed = [s for s in statuses if s.get("state") not in SETTLED]
    for status in failed:
        print(f"run {status.get('algo')} seed {status.get('seed')} {status.get('state')}: {status.get('log', '')}")
    if len(failed) < len(statuses):
        make_report(out, reps=args.bootstrap_reps)
    print(f"tensorboard --logdir {out}/tb")
    if failed:
        sys.exit(1)
