"""
``sb3-tedqn diagnose``: the decision guide's diagnosis of a DQN, as one command.

    sb3-tedqn diagnose logs/dqn/CartPole-v1_1            a run you have: an RL Zoo log folder, or a model .zip
    sb3-tedqn diagnose model.zip --env CartPole-v1       (a .zip outside a zoo folder needs --env)
    sb3-tedqn diagnose --env CartPole-v1 --seeds 3       a setting: train it on a few seeds first, then diagnose

From a saved run it computes the held-out max Q of the saved model (the mean over states visited by a seeded
random policy of max_a Q(s, a), the states ``QDiagnosticCallback`` uses) against the bound on true values
max(r_max, 0) / (1 - gamma), with r_max from ``--r-max`` or else the largest reward it observes; where the rewards
have no useful maximum (a shaped reward) it says so and judges the overestimation gap instead. It reads the run's
``evaluations.npz`` for a fall-back: the threshold reached, then the floor (a random policy's score) again. Files
saved by SB3's own DQN are read as they are. It ends with the guide's advice and the command to run next;
``--json`` prints the same as JSON. The rules are those of ``sb3_tedqn.instability``.
"""

import argparse
import dataclasses
import json
import shutil
import sys
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml

from sb3_tedqn import instability

HELDOUT_SEED, N_HELDOUT, N_EPISODES = 12_345, 512, 5
#: a greedy episode's cap where the env has no time limit of its own (MinAtar's games: one greedy Seaquest episode
#: of a trained DQN ran 2.66M frames); ``--max-episode-steps`` sets another
EPISODE_CAP = 10_000


class DiagnoseError(ValueError):
    """Input that cannot be diagnosed; its message is the one line the command prints."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-tedqn diagnose", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("path", nargs="?", help="an RL Zoo log folder (or a folder of them), or a model .zip")
    parser.add_argument("--env", help="the env id (read from the zoo folder when there is one)")
    parser.add_argument("--r-max", type=float, default=None, help="the largest reward of a step (default: observed)")
    parser.add_argument("--threshold", type=float, default=None, help="the score that counts as learned "
                        "(default: the env's reward_threshold)")  # fmt: skip
    parser.add_argument("--max-episode-steps", type=int, default=None, help="end each greedy episode after this many "
                        f"steps (default: the env's time limit, or {EPISODE_CAP:,} where it has none)")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    train = parser.add_argument_group("a setting to check (with --env and no PATH): trained first, as a small grid")
    train.add_argument("--algo", default="dqn", help="the algorithm of this package to train (default dqn)")
    train.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 (default 3)")
    train.add_argument("-n", "--n-timesteps", type=int, default=None, help="steps per run (default: the entry's)")
    train.add_argument("--setting", default=None, help="the hyperparameter entry <setting>/<env>")
    train.add_argument("-conf", "--conf-file", default=None, help="your own hyperparameter file (RL Zoo YAML) "
                       "holding the env's entry, instead of this package's")  # fmt: skip
    train.add_argument("-params", "--hyperparams", nargs="+", default=(), help="zoo overrides, key:value")
    train.add_argument("--out", default=None, help="the grid's folder (default runs/diagnose/<env>-<algo>)")
    train.add_argument("--workers", type=int, default=2)
    return parser


def _fail(message: str) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


# ---- a saved run ------------------------------------------------------------------------------------------------


def find_runs(path: Path) -> list[Path]:
    """The model files to diagnose: ``path`` itself (a .zip), or the final model of each zoo run folder under it."""
    if not path.exists():
        raise DiagnoseError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix != ".zip":
            raise DiagnoseError(f"{path}: not a model .zip (SB3 saves models as .zip files)")
        return [path]
    found = {p.parent for p in path.rglob("evaluations.npz")} | {p.parent for p in path.rglob("*.zip")}
    folders = sorted(f for f in found if "checkpoints" not in f.relative_to(path).parts)  # a run's checkpoints
    models = []
    for folder in folders:
        finals = [z for z in sorted(folder.glob("*.zip")) if z.stem != "best_model" and "rl_model" not in z.stem]
        if finals:
            models.append(finals[0])
        elif (folder / "best_model.zip").exists():
            models.append(folder / "best_model.zip")
    if not models:
        raise DiagnoseError(f"{path}: no saved model (.zip) in it or below it; give an RL Zoo log folder or a .zip")
    return models


def env_of(model_file: Path, given: str | None) -> str:
    """``--env``, or the zoo's record of the run (``<env>/args.yml``), or the zoo's folder name ``<env>_<n>``."""
    if given:
        return given
    folder = model_file.parent
    for args_file in sorted(folder.glob("*/args.yml")):
        try:
            args = yaml.load(args_file.read_text(), Loader=yaml.UnsafeLoader)  # the zoo writes an OrderedDict
        except yaml.YAMLError:
            continue
        if isinstance(args, dict) and args.get("env"):
            return str(args["env"])
    name, _, number = folder.name.rpartition("_")
    if name and number.isdigit():
        return name
    raise DiagnoseError(f"{model_file}: which env was it trained on? Give --env ENV")


#: what SB3 1.x files pickled with code this Python cannot read: replaced as SB3's ``custom_objects`` allows (the
#: schedules only matter to training, not to a diagnosis)
_SCHEDULES = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "exploration_schedule": lambda _: 0.0}


def _env_spaces(env_id: str) -> tuple[Any, Any]:
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def _describe(observation_space: Any, action_space: Any) -> str:
    from gymnasium import spaces

    actions = f"{action_space.n} actions" if isinstance(action_space, spaces.Discrete) else f"actions {action_space}"
    return f"observations of shape {getattr(observation_space, 'shape', observation_space)}, {actions}"


def _gymnasium_spaces(data: dict[str, Any] | None) -> dict[str, Any] | None:
    """The saved spaces as gymnasium's: SB3 1.x files pickled ``gym`` spaces, read as such where ``gym`` is
    installed, and converted as SB3's own ``load`` converts them (through shimmy)."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env.patch_gym import _convert_space

    for key in ("observation_space", "action_space"):
        if data and data.get(key) is not None and not isinstance(data[key], spaces.Space):
            try:
                data[key] = _convert_space(data[key])
            except (ValueError, ImportError, TypeError, AttributeError) as error:  # not a space SB3 can convert
                raise _UnreadableSpaces(f"its {key} {data[key]!r} is not a space SB3 converts ({error})") from None
    return data


class _UnreadableSpaces(Exception):
    """Spaces that were unpickled but are not gymnasium's or convertible gym ones: --env's are used instead."""


def _read_data(model_file: Path, env_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the file's saved data, the ``custom_objects`` needed to load it). A file whose spaces cannot be unpickled
    here (SB3 1.x files pickled them with ``gym``, which gymnasium replaced) gets ``--env``'s spaces instead."""
    from stable_baselines3.common.save_util import load_from_zip_file

    unreadable = f"{model_file}: not a readable SB3 model file"
    custom: dict[str, Any] = {}
    try:
        data, _, _ = load_from_zip_file(model_file, device="cpu", load_data=True)
        data = _gymnasium_spaces(data)
    except (zipfile.BadZipFile, ValueError, KeyError, EOFError, OSError) as error:
        raise DiagnoseError(f"{unreadable} ({type(error).__name__}: {error})") from None
    except Exception as error:  # (an object pickled with code this Python cannot import or read)
        observation_space, action_space = _env_spaces(env_id)
        custom = {"observation_space": observation_space, "action_space": action_space, **_SCHEDULES}
        try:
            data, _, _ = load_from_zip_file(model_file, device="cpu", load_data=True, custom_objects=custom)
        except Exception as again:
            raise DiagnoseError(
                f"{unreadable}: its saved data cannot be read here ({type(error).__name__}: {error}; with --env "
                f"{env_id}'s spaces in its place: {type(again).__name__}: {again})"
            ) from None
    if not data or "policy_class" not in data:
        raise DiagnoseError(f"{unreadable} (no saved data)")
    return data, custom


def load_model(model_file: Path, env_id: str) -> Any:
    """The saved model, read by the class that wrote it: SB3's own DQN or this package's algorithms. A file saved
    by SB3 1.x (its spaces pickled with ``gym``) is read with ``--env``'s spaces, as SB3's ``custom_objects``
    allows; a file whose spaces or parameters do not fit ``--env`` is refused in one line."""
    from gymnasium import spaces

    check_env_id(env_id)
    data, custom = _read_data(model_file, env_id)
    policy_class = data["policy_class"]
    action_space = data.get("action_space")
    if not custom and action_space is not None and not isinstance(action_space, spaces.Discrete):
        raise DiagnoseError(
            f"{model_file}: its action space is {action_space}; the diagnosis reads Q-values, one per discrete "
            "action (DQN and its family), and this model has a continuous or non-discrete action space"
        )
    from stable_baselines3 import DQN as SB3DQN
    from stable_baselines3.dqn.policies import DQNPolicy

    from sb3_tedqn import TEDQN
    from sb3_tedqn.policies import TEDQNPolicy

    if not isinstance(policy_class, type) or not issubclass(policy_class, (DQNPolicy, TEDQNPolicy)):
        name = getattr(policy_class, "__name__", repr(policy_class))
        raise DiagnoseError(
            f"{model_file}: a {name} model, not a DQN's (actor-critic files of PPO, A2C, SAC and the like have no "
            "Q-network to diagnose)"
        )
    env_spaces = _env_spaces(env_id)
    file_spaces = (data.get("observation_space"), action_space)
    if not isinstance(env_spaces[1], spaces.Discrete):
        raise DiagnoseError(f"{model_file}: --env {env_id} has {_describe(*env_spaces)}; a DQN's file needs an env "
                            "with discrete actions (give the env the model was trained on)")  # fmt: skip
    if not custom and (
        getattr(file_spaces[0], "shape", None) != env_spaces[0].shape or getattr(file_spaces[1], "n", None) != env_spaces[1].n
    ):
        raise DiagnoseError(
            f"{model_file}: its spaces ({_describe(*file_spaces)}) are not --env {env_id}'s ({_describe(*env_spaces)})"
        )
    algo = TEDQN if issubclass(policy_class, TEDQNPolicy) else SB3DQN
    try:
        return algo.load(model_file, device="cpu", custom_objects=custom or None)
    except RuntimeError as error:  # the parameters' shapes: a network for other spaces than --env's
        if custom and "size mismatch" in str(error):
            raise DiagnoseError(
                f"{model_file}: its network does not fit --env {env_id}'s spaces ({_describe(*env_spaces)}): give "
                "the env the model was trained on"
            ) from None
        raise DiagnoseError(f"{model_file}: could not be loaded ({type(error).__name__}: {error})") from None
    except Exception as error:  # (a damaged archive entry, a missing parameter, ...)
        raise DiagnoseError(f"{model_file}: could not be loaded ({type(error).__name__}: {error})") from None


def check_env_id(env_id: str) -> None:
    import gymnasium as gym

    from sb3_tedqn.zoo import register

    register()  # envs of the zoo's own registry (and MinAtar, where installed)
    try:
        gym.spec(env_id)
    except gym.error.Error as error:
        raise DiagnoseError(f"--env {env_id}: no such env ({error})") from None


def _scores(folder: Path) -> list[float] | None:
    file = folder / "evaluations.npz"
    if not file.exists():
        return None
    try:
        return np.load(file)["results"].mean(axis=1).tolist()
    except (OSError, ValueError, KeyError) as error:
        raise DiagnoseError(f"{file}: not a readable evaluations file ({error})") from None


def episode_limit(env_id: str, given: int | None) -> int | None:
    """The greedy episodes' cap: ``given``, or none where the env has a time limit (its own), or ``EPISODE_CAP``."""
    import gymnasium as gym

    if given is not None:
        if given <= 0:
            raise DiagnoseError(f"--max-episode-steps must be a positive number of steps, got {given}")
        return given
    return None if gym.spec(env_id).max_episode_steps else EPISODE_CAP


def _counting_cuts(env: Any, limit: int | None) -> Any:
    """``env`` with a ``cut`` count: the episodes that ``limit`` (the diagnosis's cap, not the env's own) ended."""
    import gymnasium as gym

    class Cuts(gym.Wrapper):
        cut, steps = 0, 0

        def reset(self, **kwargs: Any) -> Any:
            self.steps = 0
            return self.env.reset(**kwargs)

        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.steps += 1
            self.cut += bool(limit is not None and truncated and not terminated and self.steps >= limit)
            return obs, reward, terminated, truncated, info

    return Cuts(env)


def diagnose_model(
    model_file: Path, env_id: str, r_max: float | None, threshold: float | None, max_episode_steps: int | None = None
) -> dict[str, Any]:
    """One saved run against the guide's rules."""
    import gymnasium as gym

    from sb3_tedqn.callbacks import greedy_episodes, heldout_states, max_q

    model = load_model(model_file, env_id)
    kind = instability.run_kind(model)
    limit = episode_limit(env_id, max_episode_steps)
    env = _counting_cuts(gym.make(env_id) if limit is None else gym.make(env_id, max_episode_steps=limit), limit)
    if env.observation_space.shape != model.observation_space.shape:
        raise DiagnoseError(f"{model_file}: its observations {model.observation_space} are not {env_id}'s")
    gamma = float(model.gamma)
    states, seen = heldout_states(env, N_HELDOUT, HELDOUT_SEED)
    heldout = float(max_q(model.policy, states).mean())
    env.cut = 0  # the greedy episodes' cuts only
    predicted, actual, received = greedy_episodes(model, env, N_EPISODES, HELDOUT_SEED + 1, gamma)
    rewards = np.concatenate([seen, received])
    bound: instability.Bound | None
    if r_max is not None:
        bound = instability.value_bound(r_max, gamma, "--r-max")
    else:
        bound = instability.bound_from_rewards(rewards, gamma)
    result: dict[str, Any] = {"model": str(model_file), "env": env_id, "gamma": gamma, "heldout_q": heldout,
                              "episode_limit": limit, "episodes_cut": env.cut}  # fmt: skip
    result["run"] = dataclasses.asdict(kind)
    if bound is not None:
        result.update(bound=bound.value, r_max=bound.r_max, bound_source=bound.source)
        result["over"] = instability.over_bound(heldout, bound)
    else:
        gap = float(np.mean(predicted) - np.mean(actual))
        result.update(bound=None, bound_source=f"none: the rewards take {np.unique(rewards).size} distinct values "
                      "(a shaped reward has no useful maximum); the overestimation gap is judged instead")  # fmt: skip
        result.update(predicted_q=float(np.mean(predicted)), discounted_return=float(np.mean(actual)), gap=gap)
        result["over"] = instability.overestimating(float(np.mean(predicted)), float(np.mean(actual)))
    if threshold is None:
        threshold = env.spec.reward_threshold if env.spec is not None else None
    scores = _scores(model_file.parent)
    result["threshold"] = threshold
    if scores is None:
        result["fell_back"] = None
        result["fell_back_note"] = "no evaluations.npz beside the model: the fall-back is not checked"
    elif threshold is None:
        result["fell_back"] = None
        result["fell_back_note"] = "the env has no reward_threshold: give --threshold to check a fall-back"
    else:
        floor = instability.random_policy_score(env_id)
        result.update(floor=floor, scores=scores, fell_back=instability.fell_back(scores, threshold, floor))
        result["reached"] = max(scores) >= threshold
    env.close()
    return result


# ---- the output -------------------------------------------------------------------------------------------------


def advice_of(runs: Sequence[dict[str, Any]], env_id: str) -> dict[str, Any]:
    kinds = {json.dumps(r["run"], sort_keys=True) for r in runs}
    if len(kinds) > 1:
        described = sorted({r["run"]["description"] for r in runs})
        raise DiagnoseError(f"runs of several algorithms or settings ({'; '.join(described)}): diagnose each apart")
    kind = instability.RunKind(**runs[0]["run"])
    verdict = instability.verdict([r["over"] for r in runs], [r.get("fell_back") for r in runs])
    sentence, command = instability.advice_for(verdict, kind, env_id)
    scored = [r for r in runs if "reached" in r]  # runs with evaluations and a threshold to read them against
    if verdict == "stable" and scored and not any(r["reached"] for r in scored):
        sentence = ("No run reached the threshold, so this says only that the values stayed under the bound (a "
                    "longer run, such as the entry's full budget, tells more). " + sentence)  # fmt: skip
    guide_row = instability.ADVICE[verdict].row if kind.is_dqn else None
    return {"verdict": verdict, "run": kind.description, "advice": sentence, "guide_row": guide_row, "next": command}


def run_line(run: dict[str, Any]) -> str:
    name = run.get("seed_name") or run["model"]
    if run["bound"] is not None:
        side = "over" if run["over"] else "under"
        values = (f"held-out max Q {run['heldout_q']:.1f} {side} the bound {run['bound']:.1f} "
                  f"(r_max {run['r_max']:g}, {run['bound_source']})")  # fmt: skip
        if "over_at" in run:
            values += f"; over the bound at {run['over_at']} of {run['evaluations']} evaluations"
    else:
        side = "overestimating" if run["over"] else "not overestimating"
        values = (f"held-out max Q {run['heldout_q']:.1f}, no bound ({run['bound_source']}); predicted "
                  f"{run['predicted_q']:.1f} against {run['discounted_return']:.1f} obtained: {side}")  # fmt: skip
    if run.get("fell_back") is None:
        score = run.get("fell_back_note", "fall-back not checked")
    elif not run["reached"]:
        score = (f"the score never reached the threshold {run['threshold']:g} (best evaluation "
                 f"{max(run['scores']):.1f}): too little learned to show a fall-back")  # fmt: skip
    else:
        score = f"score fell back: {'yes' if run['fell_back'] else 'no'} (threshold {run['threshold']:g})"
    if run.get("episodes_cut"):
        score += (f"; {run['episodes_cut']} of {N_EPISODES} greedy episodes cut at {run['episode_limit']:,} steps "
                  "(--max-episode-steps)")  # fmt: skip
    return f"{name}: {values}; {score}"


def report(runs: list[dict[str, Any]], env_id: str, as_json: bool, conf_file: str | None = None) -> None:
    summary = {"env": env_id, "runs": runs, **advice_of(runs, env_id)}
    if conf_file and summary["next"].startswith(("sb3-tedqn train ", "sb3-tedqn diagnose --env ")):
        summary["next"] += f" -conf {conf_file}"  # the user's entry, as the diagnosed runs had it
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    print(f"Runs of {summary['run']}:")
    for run in runs:
        print(run_line(run))
    print(f"Advice: {summary['advice']}")
    print(f"Next: {summary['next']}")


# ---- a setting, trained first -----------------------------------------------------------------------------------


def diagnose_setting(args: argparse.Namespace) -> list[dict[str, Any]]:
    from sb3_tedqn.compare.grid import GridSpec, run_grid
    from sb3_tedqn.zoo import ZOO_ALGOS, HyperparameterError, hyperparams_file
    from sb3_tedqn.zoo.hyperparams import load_entry

    if args.algo not in ZOO_ALGOS:
        raise DiagnoseError(f"--algo {args.algo}: not an algorithm of this package ({', '.join(ZOO_ALGOS)})")
    if args.seeds < 1 or (args.n_timesteps is not None and args.n_timesteps <= 0):
        raise DiagnoseError("--seeds and -n/--n-timesteps must be positive")
    check_env_id(args.env)
    budget = args.n_timesteps or 100_000
    eval_freq = max(500, budget // 20)
    out = Path(args.out or f"runs/diagnose/{args.env}-{args.algo}")
    conf_dir = None
    if args.conf_file:  # the user's file stands for the algorithm's: copied beside the grid, as <algo>.yml
        if not Path(args.conf_file).is_file():
            raise DiagnoseError(f"-conf {args.conf_file}: no such file")
        conf_dir = out / "conf"
        conf_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(args.conf_file, conf_dir / f"{args.algo}.yml")
    try:  # the run's own budget: evaluated at least twice, however short (a user's entry may be)
        entry = load_entry(conf_dir / f"{args.algo}.yml" if conf_dir else hyperparams_file(args.algo), args.env,
                           args.setting, args.algo, args.n_timesteps)  # fmt: skip
    except HyperparameterError as error:
        raise DiagnoseError(str(error)) from None
    eval_freq = min(eval_freq, max(1, int(float(args.n_timesteps or entry["n_timesteps"])) // 2))
    grid = GridSpec(
        env=args.env, algos=(args.algo,), seeds=tuple(range(args.seeds)), n_timesteps=args.n_timesteps,
        setting=args.setting, conf_dir=None if conf_dir is None else str(conf_dir), eval_freq=eval_freq,
        eval_episodes=10, q_eval_freq=eval_freq, params=tuple(args.hyperparams),
    )  # fmt: skip
    try:
        statuses = run_grid(grid, out, workers=args.workers)
    except (RuntimeError, ValueError) as error:
        raise DiagnoseError(str(error)) from None
    runs = []
    for status in statuses:
        folder = out / "runs" / args.algo / f"seed{status['seed']}"
        if status.get("state") != "done":
            raise DiagnoseError(f"seed {status['seed']} did not finish: see {folder / 'train.log'}")
        [model_file] = find_runs(folder / "logs")
        run = diagnose_model(model_file, args.env, args.r_max, args.threshold, args.max_episode_steps)
        heldout = json.loads((folder / "result.json").read_text()).get("q", {}).get("heldout_q", [])
        if run["bound"] is not None and heldout:
            run.update(over_at=sum(q > run["bound"] for q in heldout), evaluations=len(heldout))
            run["over"] = run["over"] or run["over_at"] > 0  # over at any evaluation counts
        run["seed_name"] = f"seed {status['seed']}"
        runs.append(run)
    return runs


def main(argv: Sequence[str]) -> None:
    args = _parser().parse_args(list(argv))
    try:
        if args.path is None:
            if not args.env:
                _fail("give PATH (a zoo log folder or a model .zip), or --env ENV to train a setting and diagnose it")
            runs = diagnose_setting(args)
            env_id = args.env
        else:
            models = find_runs(Path(args.path))
            envs = [env_of(model, args.env) for model in models]
            if len(set(envs)) > 1:
                raise DiagnoseError(f"{args.path}: runs of several envs ({', '.join(sorted(set(envs)))}); give one")
            env_id = envs[0]
            check_env_id(env_id)
            runs = [diagnose_model(model, env_id, args.r_max, args.threshold, args.max_episode_steps) for model in models]
        report(runs, env_id, args.json, args.conf_file)
    except DiagnoseError as error:  # bad input: one line naming it
        _fail(str(error))
    except Exception as error:  # not the input's fault: a bug of this package, said as one, with how to report it
        print(f"error: {args.path or args.env}: could not be diagnosed: an internal error ({type(error).__name__}: "
              f"{error}). This is a bug of sb3-tedqn, not a fault of your input: please report it with the command "
              "you ran and this message.", file=sys.stderr)  # fmt: skip
        sys.exit(3)
