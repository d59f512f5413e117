"""
The packaged hyperparameter files and their validation.

The files are rl_zoo3-format YAML, one per algorithm, one entry per env id; entries named ``<setting>/<env id>``
(for example ``paper/CartPole-v1``) are alternative settings picked with ``--setting``. Like the zoo's, they
are code: rl_zoo3 ``eval``s ``policy_kwargs``, ``replay_buffer_class`` and ``replay_buffer_kwargs`` strings
and imports ``env_wrapper`` / ``callback`` classes by name. Only use files you trust.
"""

import difflib
import inspect
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from sb3_tedqn.prioritized import PRIORITY_ARGUMENTS
from sb3_tedqn.tedqn import TEDQN, check_n_targets, check_target_decay, check_target_mix
from sb3_tedqn.zoo.registry import ZOO_ALGOS

# Keys rl_zoo3 handles itself (exp_manager._preprocess_hyperparams and its helpers)
ZOO_KEYS = frozenset(
    {"n_timesteps", "n_envs", "policy", "env_kwargs", "monitor_kwargs", "frame_stack", "env_wrapper",
     "vec_env_wrapper", "callback", "normalize", "normalize_kwargs"}
)  # fmt: skip
# Keys of this package, turned into zoo / SB3 arguments by ``resolve_entry`` before rl_zoo3 reads the entry:
# ``exploration_steps``; ``per`` (true, or a mapping of PrioritizedReplayBuffer's alpha / beta / final_beta /
# epsilon) for prioritized replay; ``dueling`` (true) for a dueling head; ``layer_norm`` (true) for LayerNorm in the
# Q-network's hidden layers
PACKAGE_KEYS = frozenset({"exploration_steps", "per", "dueling", "layer_norm"})
#: The setting for a user who will not diagnose their DQN first (entries ``recommended/<env id>``, ``--setting
#: recommended``): LayerNorm in the Q-network for every algorithm but sb3_dqn, and recency weights λ = 0.2 for TEDQN
RECOMMENDED_SETTING = "recommended"
# the package keys that only its own algorithms can run
_EXTENSIONS = {"per": "prioritized replay", "dueling": "dueling head", "layer_norm": "LayerNorm option"}
# TEDQN arguments a YAML entry must not set (the zoo sets them itself)
_NOT_FROM_YAML = frozenset({"policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"})


class HyperparameterError(ValueError):
    """A hyperparameter file that cannot run: names the file, the entry and the key."""


def hyperparams_dir() -> Path:
    """The folder of the packaged YAML files (inside the installed package; the repo's ``hyperparams/``)."""
    return Path(str(resources.files("sb3_tedqn") / "hyperparams"))


def hyperparams_file(algo: str) -> Path:
    path = hyperparams_dir() / f"{algo}.yml"
    if not path.is_file():
        known = sorted(p.stem for p in hyperparams_dir().glob("*.yml"))
        raise HyperparameterError(f"No hyperparameter file for algorithm {algo!r} in {hyperparams_dir()}; known: {known}")
    return path


def entry_name(env_id: str, setting: str | None = None) -> str:
    return env_id if not setting else f"{setting}/{env_id}"


def is_atari(env_id: str) -> bool:
    """Whether ``env_id`` is an ALE game, as rl_zoo3 decides it (its entry point is ale_py's AtariEnv)."""
    import gymnasium as gym
    import rl_zoo3.import_envs  # noqa: F401  (registers ale_py's games where ale-py is installed, as the zoo does)

    spec = gym.envs.registry.get(env_id)
    return spec is not None and "AtariEnv" in str(spec.entry_point)


def check_env(env_id: str, algo_class: type[Any], argument: str = "--env") -> None:
    """
    ``env_id`` is a registered Gymnasium env with a Discrete action space (one Q-value per action), checked before
    anything trains. Raises :class:`HyperparameterError` naming ``argument`` otherwise.
    """
    import gymnasium as gym
    import rl_zoo3.import_envs  # noqa: F401  (the envs rl_zoo3 registers: ALE, MiniGrid, ... where installed)
    from gymnasium import spaces

    from sb3_tedqn.minatar import register_minatar_envs

    register_minatar_envs()  # where MinAtar is installed (its package does not register its envs with gymnasium)
    if env_id not in gym.envs.registry:
        close = difflib.get_close_matches(env_id, list(gym.envs.registry), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise HyperparameterError(f"{argument} {env_id!r}: not a registered Gymnasium env{hint}")
    env = gym.make(env_id)
    try:
        space = env.action_space
    finally:
        env.close()
    if not isinstance(space, spaces.Discrete):
        raise HyperparameterError(
            f"{argument} {env_id!r}: {algo_class.__name__} needs a Discrete action space (one Q-value per action), "
            f"and {env_id} has {space}"
        )


def load_entry(
    path: Path | str, env_id: str, setting: str | None = None, algo: str | None = None, n_timesteps: int | None = None
) -> dict[str, Any]:
    """The entry of ``env_id`` (or ``<setting>/<env_id>``), as :func:`find_entry` finds or builds it."""
    return find_entry(path, env_id, setting, algo, n_timesteps)[0]


def _entry_key(entries: dict[str, Any], env_id: str, setting: str | None) -> str:
    """The name of the entry that holds ``env_id``'s values: its own, or an Atari game's ``atari``, or a MinAtar
    game's ``minatar`` (``<setting>/minatar``)."""
    name = entry_name(env_id, setting)
    if name not in entries:
        if setting is None and "atari" in entries and is_atari(env_id):
            return "atari"  # as rl_zoo3 does
        if env_id.startswith("MinAtar/") and entry_name("minatar", setting) in entries:
            return entry_name("minatar", setting)  # every MinAtar game shares the MinAtar baseline's values
    return name


def recommended_keys(algo: str) -> dict[str, Any]:
    """What the recommended setting adds to an algorithm's entry: LayerNorm, and recency weights λ = 0.2 for TEDQN."""
    return {"layer_norm": True, **({"target_decay": 0.2} if algo == "tedqn" else {})}


def find_entry(
    path: Path | str, env_id: str, setting: str | None = None, algo: str | None = None, n_timesteps: int | None = None
) -> tuple[dict[str, Any], str | None]:
    """
    (the entry, a line saying how it was built where the file has none of its own, or None). ``--setting
    recommended`` with no ``recommended/<env_id>`` entry is built from the env's own entry with
    :func:`recommended_keys` (``algo``: the file's algorithm, by default its name, ``tedqn.yml`` -> tedqn). An env
    with no entry at all gets SB3's DQN defaults, as ``DQN("MlpPolicy", env)`` has them, where ``n_timesteps`` gives
    the budget; without one, the error says how to give an entry.
    """
    with open(path) as file:
        entries = yaml.safe_load(file) or {}
    name = _entry_key(entries, env_id, setting)
    if name in entries:
        return dict(entries[name]), None
    algo = algo or Path(path).stem
    if setting == RECOMMENDED_SETTING and algo == "sb3_dqn":
        raise HyperparameterError(
            f"{path}: no entry {name!r}: SB3's own DQN (sb3_dqn) has no LayerNorm, so it cannot run the recommended "
            "setting; use --algo tedqn (or --algo dqn for DQN + LayerNorm)"
        )
    added = recommended_keys(algo) if setting == RECOMMENDED_SETTING else {}
    shown = ", ".join(f"{key}: {str(value).lower() if isinstance(value, bool) else value}" for key, value in added.items())
    if setting == RECOMMENDED_SETTING and _entry_key(entries, env_id, None) in entries:
        base = _entry_key(entries, env_id, None)
        note = f"{path}: no entry {name!r}: the recommended setting built from its entry {base!r} with {shown}"
        return {**entries[base], **added}, note
    if setting in (None, RECOMMENDED_SETTING) and n_timesteps is not None and n_timesteps > 0:
        note = (f"{path}: no entry for {env_id}: SB3's DQN defaults, as DQN(\"MlpPolicy\", env) has them, for "
                f"{n_timesteps} steps" + (f", with {shown} (the recommended setting)" if added else ""))  # fmt: skip
        return {"policy": "MlpPolicy", "n_timesteps": int(n_timesteps), **added}, note
    available = ", ".join(sorted(entries))
    how = ""
    if setting in (None, RECOMMENDED_SETTING):
        how = (f"; give -n N to train SB3's DQN defaults for N steps, or your own entry: a YAML file holding "
               f"'{env_id}:' with its hyperparameters, passed with -conf FILE")  # fmt: skip
    raise HyperparameterError(f"{path}: no entry {name!r} (entries: {available}){how}")


def parse_zoo_params(items: Sequence[str], source: str = "-params") -> dict[str, Any]:
    """``["n_targets:6", "gamma:0.9"]`` -> ``{"n_targets": 6, "gamma": 0.9}``, as rl_zoo3's ``-params`` reads them."""
    params: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise HyperparameterError(f"{source}: expected key:value, got {item!r}")
        try:
            params[key] = eval(value)  # rl_zoo3's StoreDict evaluates the value the same way
        except Exception as error:
            raise HyperparameterError(f"{source}, key {key!r}: cannot read the value {value!r} ({error})") from error
    return params


def resolve_entry(entry: dict[str, Any], n_timesteps: int | None = None) -> dict[str, Any]:
    """
    The entry as rl_zoo3 takes it: ``exploration_steps`` (ε's decay in env steps, as the paper gives it) becomes
    ``exploration_fraction`` = steps / the run's budget (``n_timesteps``, or the entry's own when None or <= 0).
    """
    entry = dict(entry)
    if "exploration_steps" in entry:
        budget = n_timesteps if n_timesteps is not None and n_timesteps > 0 else entry["n_timesteps"]
        entry["exploration_fraction"] = min(1.0, float(entry.pop("exploration_steps")) / float(budget))
    per = entry.pop("per", False)
    if per is not False:  # replay_buffer_class is a string that rl_zoo3 evaluates (the name is registered there)
        entry["replay_buffer_class"] = "PrioritizedReplayBuffer"
        if isinstance(per, dict) and per:
            entry["replay_buffer_kwargs"] = _merged(entry.get("replay_buffer_kwargs"), per)
    for key in ("dueling", "layer_norm"):  # policy options: into policy_kwargs
        if entry.pop(key, False):
            entry["policy_kwargs"] = _merged(entry.get("policy_kwargs"), {key: True})
    return entry


def _merged(kwargs: Any, extra: dict[str, Any]) -> Any:
    """A zoo keyword-argument value (a dict, or a string that rl_zoo3 evaluates, or None) with ``extra`` on top."""
    if kwargs is None:
        return dict(extra)
    if isinstance(kwargs, str):
        return f"dict({kwargs}, **{extra!r})"
    return {**kwargs, **extra}


def _check_value(key: str, value: Any, entry: dict[str, Any]) -> None:
    """The checks of TEDQN's own arguments and of this package's keys (a ValueError that says what is wrong)."""
    if key == "n_targets":
        check_n_targets(value)
    elif key == "target_decay":
        check_target_decay(value)
    elif key == "target_mix":
        check_target_mix(value)
    elif key in ("dueling", "layer_norm") and not isinstance(value, bool):
        raise ValueError(f"expected true or false, got {value!r}")
    elif key == "per":
        accepted = ", ".join(sorted(PRIORITY_ARGUMENTS))
        if not isinstance(value, (bool, dict)):
            raise ValueError(f"expected true, false or a mapping of {accepted}, got {value!r}")
        unknown = sorted(set(value) - PRIORITY_ARGUMENTS) if isinstance(value, dict) else []
        if unknown:
            raise ValueError(f"unknown argument {unknown[0]!r} of PrioritizedReplayBuffer; accepted: {accepted}")
        other = entry.get("replay_buffer_class")
        if value is not False and other not in (None, "PrioritizedReplayBuffer"):
            raise ValueError(f"prioritized replay replaces the replay buffer, but the entry sets replay_buffer_class: {other}")


def _is_number(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and not (isinstance(value, float) and math.isnan(value))
    )


def _algo_name(algo_class: type[Any]) -> str | None:
    """The name this package runs ``algo_class`` by (tedqn, dqn, ..., sb3_dqn), or None."""
    return next((name for name, known in ZOO_ALGOS.items() if known is algo_class), None)


def validate_hyperparams(
    path: Path | str,
    algo_class: type[Any],
    env_id: str,
    setting: str | None = None,
    overrides: dict[str, Any] | None = None,
    source: str = "-params",
    n_timesteps: int | None = None,
) -> dict[str, Any]:
    """
    Check one entry before anything trains: every key is a zoo key or an argument of ``algo_class``, and the
    values of TEDQN's own arguments (and the numeric DQN ones) are acceptable. ``overrides`` (from the command
    line: ``-params``, or a variant ``algo@key=value``, named by ``source`` in errors) are checked on top of the
    entry. Returns the entry with the overrides.
    """
    file_entry = load_entry(path, env_id, setting, algo=_algo_name(algo_class), n_timesteps=n_timesteps)
    overrides = overrides or {}
    entry = {**file_entry, **overrides}
    file_where = f"{path}, entry {entry_name(env_id, setting)!r}"
    where = file_where if not overrides else f"{file_where} with {source}"
    if "n_timesteps" not in entry:
        raise HyperparameterError(f"{where}: missing key 'n_timesteps'")
    if not _is_number(entry["n_timesteps"]) or entry["n_timesteps"] <= 0:
        raise HyperparameterError(f"{where}, key 'n_timesteps': expected a positive number, got {entry['n_timesteps']!r}")
    signature = inspect.signature(algo_class)
    if any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):  # a baseline: TEDQN's signature, less the fixed
        parameters = dict(inspect.signature(TEDQN.__init__).parameters)
        for fixed in getattr(algo_class, "_fixed_arguments", {}):
            parameters.pop(fixed, None)
    else:
        parameters = dict(signature.parameters)
    accepted = (set(parameters) - _NOT_FROM_YAML) | ZOO_KEYS | PACKAGE_KEYS
    if "exploration_steps" in entry:
        steps = entry["exploration_steps"]
        if "exploration_fraction" in entry:
            raise HyperparameterError(f"{where}: set exploration_steps or exploration_fraction, not both")
        if not _is_number(steps) or steps <= 0:
            raise HyperparameterError(f"{where}, key 'exploration_steps': expected a positive number, got {steps!r}")
    for key, value in entry.items():
        where = f"{source} (on {file_where})" if key in overrides else file_where
        if key not in accepted:
            close = difflib.get_close_matches(key, accepted, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise HyperparameterError(f"{where}: unknown key {key!r} for {algo_class.__name__}{hint}")
        try:
            _check_value(key, value, entry)
        except ValueError as error:
            raise HyperparameterError(f"{where}, key {key!r}: {error}") from error
        if key in _EXTENSIONS and value is not False and not issubclass(algo_class, TEDQN):
            # SB3's DQN would reject the policy options, and sample PER's buffer without its weights or updates
            raise HyperparameterError(
                f"{where}, key {key!r}: {algo_class.__name__} is not one of this package's algorithms (SB3's own DQN "
                f"has no {_EXTENSIONS[key]}); use --algo dqn, this package's DQN (the same algorithm, bit for bit), "
                "to add it"
            )
        default = parameters[key].default if key in parameters else None
        schedule = key == "learning_rate" and isinstance(value, str) and value.startswith("lin_")
        frequency = key == "train_freq" and isinstance(value, list) and len(value) == 2
        if _is_number(default) and not (_is_number(value) or schedule or frequency):
            raise HyperparameterError(f"{where}, key {key!r}: expected a number, got {value!r}")
    return entry
