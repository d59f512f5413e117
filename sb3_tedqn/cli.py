"""
The ``sb3-tedqn`` command (also ``python -m sb3_tedqn``).

    sb3-tedqn train --algo tedqn --env CartPole-v1 --seed 0 -tb runs/   rl_zoo3's train, this package registered
    sb3-tedqn enjoy --algo tedqn --env CartPole-v1 -f logs/             rl_zoo3's enjoy (replay / evaluate)
    sb3-tedqn tune  --algo tedqn --env CartPole-v1 --n-trials 20        rl_zoo3's train -optimize (optuna)
    sb3-tedqn compare --env CartPole-v1 --algos dqn tedqn --seeds 5     an (algorithm x seed) grid and its report
    sb3-tedqn report runs/CartPole-v1                                   re-render a grid's report, no training
    sb3-tedqn diagnose logs/dqn/CartPole-v1_1                           is this DQN unstable? what to run next

Every rl_zoo3 flag of those commands is accepted. Added here: ``--setting NAME`` picks the hyperparameter entry
``NAME/<env>`` (for example ``--setting paper`` or ``--setting recommended``) instead of ``<env>``. Without
``-conf``, the hyperparameters come from this package's files (``sb3_tedqn/hyperparams/<algo>.yml``), validated
before any training starts.
In this command, ``dqn`` is sb3_tedqn.DQN (same maths as SB3's, one code path with TEDQN); ``sb3_dqn`` is
stable_baselines3.DQN itself.
"""

import argparse
import os
import sys
import tempfile
from collections.abc import Iterable, Sequence

import yaml

from sb3_tedqn.zoo import ZOO_ALGOS, HyperparameterError, hyperparams_file, register, validate_hyperparams
from sb3_tedqn.zoo.hyperparams import PACKAGE_KEYS, check_env, entry_name, find_entry, parse_zoo_params, resolve_entry


#: What ``--help`` of the zoo's subcommands shows first: this package's own flags and algorithms, then the zoo's help
OWN_FLAGS = {
    command: f"""sb3-tedqn {command}: rl_zoo3's {zoo} with this package's algorithms ({", ".join(ZOO_ALGOS)}) registered.
Flags of sb3-tedqn (on top of rl_zoo3's, below):
  --setting NAME        use the hyperparameter entry NAME/<env> (paper, recommended) instead of <env>{extra}
Without -conf, hyperparameters come from this package's files, checked (with -params) before training starts.
"""
    for command, zoo, extra in [
        (
            "train",
            "train",
            "\n  --checkpoint-freq N   every N env steps, a checkpoint that resumes exactly (<run folder>/checkpoints)"
            "\n  --resume              continue the newest unfinished run of --algo / --env under -f from its last"
            "\n                        checkpoint, into the same folder (non-zero exit when there is none)",
        ),
        ("tune", "train -optimize", "\n  (-optimize is added for you; --n-trials, --storage, --study-name as in rl_zoo3)"),
        ("enjoy", "enjoy", "\n  (enjoy reads the saved model: --setting is not needed)"),
    ]
}


def _pre_parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="tedqn")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("--setting", default=None)
    parser.add_argument("-n", "--n-timesteps", type=int, default=None)
    parser.add_argument("-params", "--hyperparams", nargs="+", default=[])
    known, _ = parser.parse_known_args(argv)
    rest = list(argv)
    if known.setting is not None:  # --setting is ours, not the zoo's
        index = rest.index("--setting")
        del rest[index : index + 2]
    return known, rest


def prepare_train_argv(argv: Sequence[str]) -> list[str]:
    """Validate the hyperparameters and return the argv for rl_zoo3's train (with ``-conf`` added)."""
    known, rest = _pre_parse(argv)
    if "-h" in rest or "--help" in rest:
        return rest
    if known.algo not in ZOO_ALGOS:
        raise HyperparameterError(f"Unknown algorithm {known.algo!r}; this package runs: {', '.join(ZOO_ALGOS)}")
    if known.n_timesteps is not None and known.n_timesteps <= 0:
        raise HyperparameterError(f"-n/--n-timesteps must be a positive number of env steps, got {known.n_timesteps}")
    check_env(known.env, ZOO_ALGOS[known.algo])
    path = known.conf_file or str(hyperparams_file(known.algo))
    if path.endswith((".yml", ".yaml")):
        algo_class, budget = ZOO_ALGOS[known.algo], known.n_timesteps
        entry = validate_hyperparams(path, algo_class, known.env, known.setting, n_timesteps=budget)
        _, built = find_entry(path, known.env, known.setting, known.algo, budget)  # no entry of its own: say how
        if built:
            print(built)
        overrides = parse_zoo_params(known.hyperparams)
        if overrides:  # rl_zoo3 applies them; check them here first, so that a bad value stops before training
            validate_hyperparams(path, algo_class, known.env, known.setting, overrides=overrides, n_timesteps=budget)
            ours = {key: value for key, value in overrides.items() if key in PACKAGE_KEYS}
            if ours:  # this package's keys (per, dueling, ...) go into the entry, not to rl_zoo3's -params
                entry = {**entry, **ours}
                rest = _without_params(rest, ours)
        resolved = resolve_entry(entry, known.n_timesteps)
        shared_entry = known.env.startswith("MinAtar/")  # the file's `minatar` entry, which rl_zoo3 does not know
        if (
            known.setting or resolved != entry or shared_entry or built
        ):  # rl_zoo3 looks entries up by env id: hand it a file with that one entry
            handle, path = tempfile.mkstemp(prefix=f"{known.algo}-{known.setting or 'entry'}-", suffix=".yml")
            with os.fdopen(handle, "w") as file:
                yaml.safe_dump({known.env: resolved}, file)
            print(f"Using hyperparameter entry {entry_name(known.env, known.setting)!r}")
    if known.conf_file is None or path != known.conf_file:
        for flag in ("-conf", "--conf-file"):
            if flag in rest:
                index = rest.index(flag)
                del rest[index : index + 2]
        rest += ["-conf", path]
    return rest


def _without_params(argv: list[str], keys: Iterable[str]) -> list[str]:
    """``argv`` without the ``-params`` items of ``keys`` (and without ``-params`` once it has no item left)."""
    flags = {"-params", "--hyperparams"}
    out, in_params, dropped = [], False, tuple(f"{key}:" for key in keys)
    for item in argv:
        if item in flags:
            in_params = True
            out.append(item)
            continue
        if in_params and item.startswith("-"):
            in_params = False
        if in_params and item.startswith(dropped):
            continue
        out.append(item)
    return [item for i, item in enumerate(out) if item not in flags or (i + 1 < len(out) and not out[i + 1].startswith("-"))]


def _pop_resume_flags(argv: list[str]) -> tuple[int, bool, list[str]]:
    """``--checkpoint-freq N`` and ``--resume`` are ours, not the zoo's."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--checkpoint-freq", type=int, default=0)
    parser.add_argument("--resume", action="store_true")
    known, rest = parser.parse_known_args(argv)
    if known.checkpoint_freq < 0:
        raise HyperparameterError(f"--checkpoint-freq must be >= 0, got {known.checkpoint_freq}")
    return known.checkpoint_freq, known.resume, rest


def _run_zoo_train(argv: list[str], checkpoint_freq: int = 0, resume: bool = False) -> None:
    import rl_zoo3.train

    from sb3_tedqn.zoo.resume import NothingToResume, resumable_manager

    if checkpoint_freq or resume:
        rl_zoo3.train.ExperimentManager = resumable_manager(checkpoint_freq, resume)  # type: ignore[misc]
    sys.argv = ["sb3-tedqn train", *argv]
    from sb3_tedqn.checkpoint import CheckpointError

    try:
        rl_zoo3.train.train()
    except (NothingToResume, CheckpointError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)


def _run_zoo_enjoy(argv: list[str]) -> None:
    from rl_zoo3.enjoy import enjoy

    sys.argv = ["sb3-tedqn enjoy", *argv]
    enjoy()


def main(argv: Sequence[str] | None = None) -> None:
    """The ``sb3-tedqn`` command. Output piped into a reader that stops early (``| head``) ends it quietly."""
    try:
        _main(argv)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader is gone: point stdout at devnull so that the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        sys.exit(0)


def _main(argv: Sequence[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = ("train", "enjoy", "tune", "compare", "report", "diagnose")
    if not argv or argv[0] not in commands:
        print(__doc__)
        sys.exit(0 if argv and argv[0] in ("-h", "--help") else 2)
    command, rest = argv[0], argv[1:]
    if command == "diagnose":
        from sb3_tedqn.diagnose import main as diagnose_main

        diagnose_main(rest)
        return
    if command in ("compare", "report"):
        from sb3_tedqn.compare.cli import main as compare_main

        compare_main([command, *rest])
        return
    if "-h" in rest or "--help" in rest:
        print(OWN_FLAGS[command])
    register()
    try:
        if command == "enjoy":
            _run_zoo_enjoy(rest)
            return
        if command == "tune" and "-optimize" not in rest and "--optimize-hyperparameters" not in rest:
            rest = [*rest, "-optimize"]
        checkpoint_freq, resume, rest = _pop_resume_flags(rest)
        if resume and command == "tune":
            raise HyperparameterError("--resume continues a training run; tune runs are resumed through optuna's --storage")
        _run_zoo_train(prepare_train_argv(rest), checkpoint_freq, resume)
    except HyperparameterError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
