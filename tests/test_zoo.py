"""The zoo path end to end through the real entry point, on tiny budgets, and the hyperparameter files."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import optuna
import pytest
import torch as th
import yaml

from sb3_tedqn import TEDQN
from sb3_tedqn.zoo import ZOO_ALGOS, HyperparameterError, hyperparams_file, validate_hyperparams
from sb3_tedqn.zoo.hyperparams import RECOMMENDED_SETTING, hyperparams_dir

ROOT = Path(__file__).resolve().parents[1]
ENVS = ["CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3"]
ENSEMBLE_KEYS = {"n_targets", "target_decay", "target_mix"}


class Batched:
    """The result of one command line run by ``tests/cli_batch.py`` (the fields of ``subprocess.run``'s)."""

    def __init__(self, result: dict) -> None:
        self.returncode, self.stdout, self.stderr = result["returncode"], result["stdout"], result["stderr"]


#: the command lines whose checks are about what the command prints and refuses: run together in one fresh process
BATCHED = {
    "qdn": ("train", "--algo", "qdn"),
    "taxi": ("train", "--algo", "tedqn", "--env", "Taxi-v4"),
    "pendulum": ("train", "--algo", "tedqn", "--env", "Pendulum-v1"),
    "nope": ("train", "--algo", "tedqn", "--setting", "nope"),
    "params0": ("train", "--algo", "tedqn", "-params", "n_targets:0"),
    "typo": ("train", "--algo", "tedqn", "-params", "n_targtes:3"),
    "variant0": ("compare", "--env", "CartPole-v1", "--algos", "tedqn@n_targets=0", "--out", "grid"),
    "compare_params0": ("compare", "--env", "CartPole-v1", "--algos", "tedqn", "-params", "n_targets:0", "--out", "grid"),
    "help": ("--help",),
    **{f"help_{command}": (command, "--help") for command in ("train", "tune", "enjoy", "compare", "report")},
    "per_alpah": ("train", "--algo", "tedqn", "--env", "CartPole-v1", "-params", "per:dict(alpah=0.5)"),
    "per_her": (
        "train",
        "--algo",
        "tedqn",
        "--env",
        "CartPole-v1",
        "-params",
        "per:True",
        "replay_buffer_class:'HerReplayBuffer'",
    ),
    "dueling1": ("train", "--algo", "tedqn", "--env", "CartPole-v1", "-params", "dueling:1"),
}


@pytest.fixture(scope="module")
def batched(tmp_path_factory):
    """{case: (its result, its working folder)} for every command line of ``BATCHED``, each in a folder of its own."""
    folders = {name: tmp_path_factory.mktemp(name) for name in BATCHED}
    cases = [{"args": list(args), "cwd": str(folders[name])} for name, args in BATCHED.items()]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "cli_batch.py")], input=json.dumps(cases), env=env,
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads(done.stdout.strip().splitlines()[-1])
    return {name: (Batched(result), folders[name]) for name, result in zip(BATCHED, results, strict=True)}


def cli(*args, cwd, check=True):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-m", "sb3_tedqn", *args], cwd=cwd, env=env, capture_output=True, text=True)
    if check and result.returncode != 0:
        raise AssertionError(f"exit {result.returncode}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result


@pytest.mark.parametrize("env_id", ENVS)
def test_every_entry_env_can_be_made(env_id):
    """The envs of the package's entries exist after `make install` (LunarLander-v3: the box2d extra, pygame too)."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def test_train_then_enjoy(tmp_path):
    cli("train", "--algo", "tedqn", "--env", "CartPole-v1", "--seed", "0", "-tb", "runs", "-n", "1500",
        "--eval-freq", "1000", "--eval-episodes", "2", "-params", "learning_starts:200", cwd=tmp_path)  # fmt: skip
    run = tmp_path / "logs" / "tedqn" / "CartPole-v1_1"
    for name in ["CartPole-v1.zip", "evaluations.npz", "0.monitor.csv", "CartPole-v1/config.yml"]:
        assert (run / name).exists(), name
    config = dict(yaml.unsafe_load((run / "CartPole-v1" / "config.yml").read_text()))  # the zoo dumps an OrderedDict
    assert config["n_targets"] == 3 and config["learning_starts"] == 200
    assert list((tmp_path / "runs" / "CartPole-v1" / "TEDQN_1").glob("events.out.tfevents*"))
    out = cli("enjoy", "--algo", "tedqn", "--env", "CartPole-v1", "-f", "logs", "-n", "200", "--no-render", cwd=tmp_path)
    assert "Mean reward" in out.stdout or "Episode Reward" in out.stdout


def test_train_with_the_recommended_setting(tmp_path):
    """`sb3-tedqn train --setting recommended` builds the recommended model: LayerNorm in the Q-network, λ = 0.2."""
    cli("train", "--algo", "tedqn", "--env", "CartPole-v1", "--setting", "recommended", "--seed", "0", "-n", "600",
        "-params", "learning_starts:200", cwd=tmp_path)  # fmt: skip
    model = TEDQN.load(tmp_path / "logs" / "tedqn" / "CartPole-v1_1" / "CartPole-v1.zip", device="cpu")
    norms = [layer for layer in model.q_net.q_net if isinstance(layer, th.nn.LayerNorm)]
    assert model.target_decay == 0.2 and model.n_targets == 3 and len(norms) == 2 and model.policy.layer_norm
    assert model.target_update_interval == 100 and model.batch_size == 64  # the rest: the CartPole-v1 entry
    result = cli("train", "--algo", "sb3_dqn", "--env", "CartPole-v1", "--setting", "recommended", "-n", "600",
                 cwd=tmp_path, check=False)  # fmt: skip
    assert result.returncode != 0 and "recommended/CartPole-v1" in result.stdout + result.stderr


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_atari_through_the_zoo_path(tmp_path):
    """Pong with the `atari` entry (AtariWrapper, 4 frames, CnnPolicy, one stored copy of each frame): 50 of
    TEDQN's gradient steps on pixels (a smaller buffer and start, so that it trains), then replayed by enjoy."""
    cli("train", "--algo", "tedqn", "--env", "PongNoFrameskip-v4", "--seed", "0", "-n", "1200",
        "-params", "buffer_size:1200", "learning_starts:1000", cwd=tmp_path)  # fmt: skip
    run = tmp_path / "logs" / "tedqn" / "PongNoFrameskip-v4_1"
    config = dict(yaml.unsafe_load((run / "PongNoFrameskip-v4" / "config.yml").read_text()))
    assert config["policy"] == "CnnPolicy" and config["frame_stack"] == 4 and config["optimize_memory_usage"] is True
    model = TEDQN.load(run / "PongNoFrameskip-v4.zip", device="cpu")
    assert model.observation_space.shape == (4, 84, 84) and model._n_updates == (1200 - 1000) // 4
    cli("enjoy", "--algo", "tedqn", "--env", "PongNoFrameskip-v4", "-f", "logs", "-n", "100", "--no-render", cwd=tmp_path)


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_minatar_through_the_zoo_path(tmp_path):
    """A MinAtar game with the `minatar` entry (the MinAtar DQN baseline's network and optimizer): 200 gradient
    steps through the zoo path, then replayed by enjoy."""
    cli("train", "--algo", "tedqn", "--env", "MinAtar/Breakout-v1", "--seed", "0", "-n", "1200",
        "-params", "buffer_size:1200", "learning_starts:1000", cwd=tmp_path)  # fmt: skip
    model = TEDQN.load(tmp_path / "logs" / "tedqn" / "MinAtar-Breakout-v1_1" / "MinAtar-Breakout-v1.zip", device="cpu")
    assert type(model.policy.optimizer).__name__ == "RMSprop" and model.policy.optimizer.defaults["centered"]
    assert type(model.q_net.features_extractor).__name__ == "MinAtarCNN" and model._n_updates == 200
    out = cli("enjoy", "--algo", "tedqn", "--env", "MinAtar/Breakout-v1", "-f", "logs", "-n", "100", "--no-render",
              cwd=tmp_path)  # fmt: skip
    assert "Episodes" in out.stdout or "Mean reward" in out.stdout


def test_minatar_network_is_the_baselines():
    """One 3x3 convolution of 16 filters (stride 1) on the 10x10 state, then (in the Q-head) 128 units."""
    import gymnasium as gym
    import torch as th

    from sb3_tedqn.minatar import MinAtarCNN, register_minatar_envs

    assert register_minatar_envs()
    space = gym.make("MinAtar/Breakout-v1").observation_space  # (10, 10, 4), channels last
    extractor = MinAtarCNN(space)
    conv = extractor.conv[0]
    assert (conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride) == (4, 16, (3, 3), (1, 1))
    assert extractor.features_dim == 16 * 8 * 8
    obs = th.zeros(2, 10, 10, 4)
    obs[0, 3, 5, 1] = 1.0  # one cell of channel 1 set: the features of sample 0 depend on it, sample 1's do not
    features = extractor(obs)
    reference = th.relu(th.nn.functional.conv2d(obs.permute(0, 3, 1, 2), conv.weight, conv.bias)).flatten(1)
    assert th.equal(features, reference) and features.shape == (2, 1024)


def test_dqn_key_runs_this_package_dqn_and_sb3_dqn_is_named_apart(tmp_path):
    common = ("--env", "CartPole-v1", "--seed", "0", "-tb", "runs", "-n", "300", "-params", "learning_starts:100")
    cli("train", "--algo", "dqn", *common, cwd=tmp_path)
    cli("train", "--algo", "sb3_dqn", *common, cwd=tmp_path)
    assert sorted(p.name for p in (tmp_path / "runs" / "CartPole-v1").iterdir()) == ["DQN_1", "SB3_DQN_1"]
    from stable_baselines3 import DQN as SB3DQN

    from sb3_tedqn import DQN

    assert type(DQN.load(tmp_path / "logs" / "dqn" / "CartPole-v1_1" / "CartPole-v1.zip")) is DQN
    reference = SB3DQN.load(tmp_path / "logs" / "sb3_dqn" / "CartPole-v1_1" / "CartPole-v1.zip")
    assert isinstance(reference, SB3DQN) and not isinstance(reference, DQN)


def test_tune_two_trials(tmp_path):
    storage = str(tmp_path / "study.log")
    cli("tune", "--algo", "tedqn", "--env", "CartPole-v1", "--seed", "0", "-n", "400", "--n-trials", "2",
        "--n-jobs", "1", "--sampler", "random", "--pruner", "none", "--n-evaluations", "1", "--eval-episodes", "1",
        "--storage", storage, "--study-name", "tedqn-test", "--no-optim-plots", cwd=tmp_path)  # fmt: skip
    study = optuna.load_study(study_name="tedqn-test", storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(storage)))  # fmt: skip
    finished = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(finished) == 2
    for trial in finished:
        assert {"n_targets", "target_decay", "beta_dqn", "beta_sarsa", "beta_ddqn", "beta_expected_sarsa"} <= set(trial.params)


def test_sampler_converter_round_trip():
    from sb3_tedqn.zoo.samplers import CONVERTERS, SAMPLERS

    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    sampled = SAMPLERS["tedqn"](trial, 2, 1, {"using_her_replay_buffer": False})
    assert abs(sum(sampled["target_mix"].values()) - 1) < 1e-9 and 1 <= sampled["n_targets"] <= 10
    assert CONVERTERS["tedqn"](trial.params) == sampled


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("qdn", "Unknown algorithm 'qdn'"),
        ("taxi", "no entry 'Taxi-v4'"),
        ("pendulum", "needs a Discrete action space"),
        ("nope", "no entry 'nope/CartPole-v1'"),
    ],
)
def test_clear_errors_before_training(batched, case, message):
    result, folder = batched[case]
    assert result.returncode == 2 and message in result.stderr
    assert not (folder / "logs").exists()


def test_an_error_line_from_the_command_itself(tmp_path):
    """The batched checks above, once through the installed command's own process (its exit status, its stderr)."""
    result = cli("train", "--algo", "tedqn", "--env", "Taxi-v4", cwd=tmp_path, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "no entry 'Taxi-v4'" in lines[0], result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("params0", "-params (on "),
        ("typo", "unknown key 'n_targtes' for TEDQN; did you mean"),
        ("variant0", "variant 'tedqn@n_targets=0'"),
        ("compare_params0", "compare -params n_targets:0"),
    ],
)
def test_bad_command_line_values_end_in_one_line(batched, case, message):
    """A bad -params value or variant gets the same one-line error as a bad YAML value: no traceback, no training."""
    result, folder = batched[case]
    assert result.returncode == 2, result.stderr[-2000:]
    assert message in result.stderr and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (folder / "logs").exists() and not (folder / "grid" / "runs").exists()


@pytest.mark.parametrize("command", ["train", "tune", "enjoy", "compare", "report"])
def test_subcommand_help_shows_this_package_flags(batched, command):
    result, _ = batched[f"help_{command}"]
    assert result.returncode == 0, result.stderr[-2000:]
    own = {"train": "--setting", "tune": "--setting", "enjoy": "sb3-tedqn enjoy", "compare": "--algos", "report": "--sweep"}
    assert own[command] in result.stdout
    if command in ("train", "tune", "enjoy"):
        assert "--algo" in result.stdout and "tedqn" in result.stdout  # and rl_zoo3's own help after it


def test_top_level_help_lists_every_subcommand(batched):
    result, _ = batched["help"]
    assert result.returncode == 0
    for command in ("train", "enjoy", "tune", "compare", "report"):
        assert f"sb3-tedqn {command}" in result.stdout, command


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"learning_rat": 0.1}, "unknown key 'learning_rat' for TEDQN; did you mean 'learning_rate'?"),
        ({"n_targets": 0}, "key 'n_targets': `n_targets` must be an int >= 1"),
        ({"target_mix": {"dqn": 0.2}}, "key 'target_mix'"),
        ({"batch_size": "big"}, "key 'batch_size': expected a number"),
    ],
)
def test_validation_names_file_and_key(tmp_path, change, message):
    entry = {**yaml.safe_load(hyperparams_file("tedqn").read_text())["CartPole-v1"], **change}
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump({"CartPole-v1": entry}))
    with pytest.raises(HyperparameterError, match=str(path)) as info:
        validate_hyperparams(path, ZOO_ALGOS["tedqn"], "CartPole-v1")
    assert message in str(info.value)


def test_baseline_file_may_not_set_fixed_arguments(tmp_path):
    entry = {**yaml.safe_load(hyperparams_file("ddqn").read_text())["CartPole-v1"], "n_targets": 3}
    path = tmp_path / "ddqn.yml"
    path.write_text(yaml.safe_dump({"CartPole-v1": entry}))
    with pytest.raises(HyperparameterError, match="unknown key 'n_targets' for DDQN"):
        validate_hyperparams(path, ZOO_ALGOS["ddqn"], "CartPole-v1")


@pytest.mark.parametrize("key, value", [("layer_norm", True), ("dueling", True), ("per", True), ("per", {"alpha": 0.5})])
def test_sb3_dqn_refuses_this_package_extensions(key, value):
    """SB3's own DQN would reject LayerNorm and dueling at construction, and would train a prioritized buffer
    without its weights or updates: all three are refused up front, naming the key and what to use instead."""
    path = hyperparams_file("sb3_dqn")
    with pytest.raises(HyperparameterError, match=f"key '{key}'.*use --algo dqn"):
        validate_hyperparams(path, ZOO_ALGOS["sb3_dqn"], "CartPole-v1", overrides={key: value})
    # control: off, or on this package's DQN, they pass
    validate_hyperparams(path, ZOO_ALGOS["sb3_dqn"], "CartPole-v1", overrides={key: False})
    validate_hyperparams(hyperparams_file("dqn"), ZOO_ALGOS["dqn"], "CartPole-v1", overrides={key: value})


def test_every_file_has_every_env_and_shares_all_but_the_ensemble():
    files = {algo: yaml.safe_load(hyperparams_file(algo).read_text()) for algo in ZOO_ALGOS}
    recommended = [*(f"recommended/{env}" for env in ENVS), "recommended/minatar"]
    for env in [*ENVS, "paper/CartPole-v1", "atari", "minatar", "minatar-1m/minatar", *recommended]:
        # SB3's own DQN has no LayerNorm, so sb3_dqn.yml has no entry of the recommended setting
        holders = [algo for algo in files if not (env.startswith("recommended/") and algo == "sb3_dqn")]
        shared = {algo: {k: v for k, v in files[algo][env].items() if k not in ENSEMBLE_KEYS} for algo in holders}
        reference = shared["tedqn"]
        for algo, values in shared.items():
            assert values == reference, (algo, env)
        env_id = {"atari": "PongNoFrameskip-v4", "minatar": "MinAtar/Breakout-v1"}.get(env.split("/")[-1], env.split("/")[-1])
        setting = env.split("/")[0] if "/" in env else None
        for algo in holders:
            validate_hyperparams(hyperparams_file(algo), ZOO_ALGOS[algo], env_id, setting)


@pytest.mark.parametrize("env", ENVS)
def test_the_recommended_setting_runs_the_confirmed_arms(env, tmp_path):
    """`--setting recommended` is exactly what the recommendation page's grids ran on each env: with `tedqn` the
    selected design, with `dqn` DQN + LayerNorm (the labels and the grid as committed in their grid.json)."""
    import dataclasses
    import json

    from sb3_tedqn.compare.grid import GridSpec, run_entry

    results = ROOT / "docs" / "results"
    _, layer_norm, winner = json.loads((results / "CartPole-v1-adopt-confirm" / "grid.json").read_text())["algos"]
    spec = json.loads((results / f"{env}-adopt" / "grid.json").read_text())
    spec.pop("code", None)
    grid = GridSpec(**{key: tuple(value) if isinstance(value, list) else value for key, value in spec.items()})
    assert {winner, layer_norm} <= set(grid.algos) and grid.setting is None
    named = dataclasses.replace(grid, setting=RECOMMENDED_SETTING)
    for label in (winner, layer_norm):
        algo = label.partition("@")[0]
        assert run_entry(named, algo, str(tmp_path)) == run_entry(grid, label, str(tmp_path)), label
        assert run_entry(named, algo, str(tmp_path)) != run_entry(grid, algo, str(tmp_path))  # control: not the plain entry


@pytest.mark.parametrize("game", ["Asterix", "Breakout", "Freeway", "Seaquest", "SpaceInvaders"])
def test_minatar_settings_resolve_for_every_game(game, tmp_path):
    """`--setting minatar-1m` and `--setting recommended` find the shared MinAtar entries for every game; the
    recommended entry is the study's recommended arm, tedqn@layer_norm=true,target_decay=0.2 on minatar-1m, and with
    `dqn` its DQN + LayerNorm arm."""
    from sb3_tedqn.compare.grid import GridSpec, run_entry

    env_id = f"MinAtar/{game}-v1"
    study = GridSpec(algos=("dqn",), seeds=(0,), env=env_id, setting="minatar-1m")
    recommended = GridSpec(algos=("dqn",), seeds=(0,), env=env_id, setting=RECOMMENDED_SETTING)
    for arm, algo in (("tedqn@layer_norm=true,target_decay=0.2", "tedqn"), ("dqn@layer_norm=true", "dqn")):
        assert run_entry(recommended, algo, str(tmp_path)) == run_entry(study, arm, str(tmp_path)), arm
        assert run_entry(recommended, algo, str(tmp_path)) != run_entry(study, algo, str(tmp_path))  # control
    entry = run_entry(study, "dqn", str(tmp_path))
    assert entry["train_freq"] == 4 and entry["n_timesteps"] == 1_000_000


def test_train_with_the_recommended_setting_on_a_minatar_game(tmp_path, monkeypatch):
    """`sb3-tedqn train --algo tedqn --env MinAtar/Breakout-v1 --setting recommended`: the entry the zoo gets is
    the recommended MinAtar arm (control: without --setting, the MinAtar baseline's own entry)."""
    import tempfile

    from sb3_tedqn.cli import prepare_train_argv

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def entry(*extra: str) -> dict:
        argv = prepare_train_argv(["--algo", "tedqn", "--env", "MinAtar/Breakout-v1", *extra])
        return yaml.safe_load(Path(argv[argv.index("-conf") + 1]).read_text())["MinAtar/Breakout-v1"]

    recommended = entry("--setting", "recommended")
    assert recommended["target_decay"] == 0.2 and "layer_norm': True" in recommended["policy_kwargs"]
    assert recommended["train_freq"] == 4 and recommended["n_timesteps"] == 1_000_000
    baseline = entry()
    assert baseline["target_decay"] == 1.0 and "layer_norm" not in baseline["policy_kwargs"]
    assert baseline["train_freq"] == 1


def test_compare_checks_a_minatar_game_in_a_fresh_process():
    """`sb3-tedqn compare --env MinAtar/...` validates the env before anything else imports MinAtar (a process
    where nothing has registered its envs, as in a user's shell); an unknown id still fails (control)."""
    code = (
        "import sys\n"
        "from sb3_tedqn.zoo.hyperparams import HyperparameterError, check_env\n"
        "from sb3_tedqn import TEDQN\n"
        "check_env('MinAtar/Seaquest-v1', TEDQN)\n"
        "try:\n    check_env('MinAtar/Pong-v1', TEDQN)\nexcept HyperparameterError as error:\n    print(error)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    assert "'MinAtar/Pong-v1': not a registered Gymnasium env" in done.stdout


def test_hyperparams_travel_in_the_wheel(tmp_path):
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)]
    subprocess.run(command, check=True, capture_output=True)
    (wheel,) = tmp_path.glob("sb3_tedqn-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for algo in ZOO_ALGOS:
        assert f"sb3_tedqn/hyperparams/{algo}.yml" in names
    assert sorted(p.stem for p in hyperparams_dir().glob("*.yml")) == sorted(ZOO_ALGOS)


@pytest.mark.parametrize("budget, expected", [(None, 5000 / 500_000), (20_000, 5000 / 20_000), (4_000, 1.0)])
def test_paper_epsilon_decays_over_5000_steps_whatever_the_budget(tmp_path, monkeypatch, budget, expected):
    import tempfile

    from sb3_tedqn.cli import prepare_train_argv

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    extra = [] if budget is None else ["-n", str(budget)]
    argv = prepare_train_argv(["--algo", "dsn", "--env", "CartPole-v1", "--setting", "paper", *extra])
    entry = yaml.safe_load(Path(argv[argv.index("-conf") + 1]).read_text())["CartPole-v1"]
    assert "exploration_steps" not in entry  # rl_zoo3 would reject it
    assert entry["exploration_fraction"] == pytest.approx(expected)


def test_compare_resolves_exploration_steps_for_its_budget(tmp_path):
    from sb3_tedqn.compare.grid import GridSpec, run_entry

    grid = GridSpec(algos=("tedqn",), seeds=(0,), env="CartPole-v1", setting="paper", n_timesteps=10_000)
    entry = run_entry(grid, "tedqn", str(tmp_path))
    assert "exploration_steps" not in entry and entry["exploration_fraction"] == pytest.approx(0.5)


def test_exploration_steps_and_fraction_together_are_refused(tmp_path):
    entry = {**yaml.safe_load(hyperparams_file("tedqn").read_text())["paper/CartPole-v1"], "exploration_fraction": 0.1}
    path = tmp_path / "tedqn.yml"
    path.write_text(yaml.safe_dump({"paper/CartPole-v1": entry}))
    with pytest.raises(HyperparameterError, match="not both"):
        validate_hyperparams(path, ZOO_ALGOS["tedqn"], "CartPole-v1", "paper")


def test_per_and_dueling_keys_from_params_and_grid_variants(tmp_path):
    """`per` and `dueling` reach the model: from -params (folded into the entry, not passed on to rl_zoo3's
    -params) and from a grid variant; the strings they set evaluate in rl_zoo3's namespace as rl_zoo3 does."""
    from rl_zoo3 import exp_manager

    from sb3_tedqn.cli import prepare_train_argv
    from sb3_tedqn.compare.grid import GridSpec, run_entry, validate_grid
    from sb3_tedqn.prioritized import PrioritizedReplayBuffer
    from sb3_tedqn.zoo import register

    register()
    argv = prepare_train_argv(["--algo", "ddqn", "--env", "CartPole-v1", "-params", "per:dict(alpha=0.5)", "dueling:True",
                               "gamma:0.9"])  # fmt: skip
    assert argv[argv.index("-params") + 1 :][:1] == ["gamma:0.9"] and "dueling:True" not in argv
    written = yaml.safe_load(open(argv[argv.index("-conf") + 1]))["CartPole-v1"]
    grid = GridSpec(env="CartPole-v1", algos=("tedqn@per=true,dueling=true",), seeds=(0,), n_timesteps=1_000)
    validate_grid(grid)
    from_variant = run_entry(grid, "tedqn@per=true,dueling=true", str(tmp_path))
    for entry, kwargs in [(written, {"alpha": 0.5}), (from_variant, None)]:
        assert "per" not in entry and "dueling" not in entry
        assert eval(entry["replay_buffer_class"], vars(exp_manager)) is PrioritizedReplayBuffer
        assert eval(entry["policy_kwargs"], vars(exp_manager))["dueling"] is True
        assert eval(entry["policy_kwargs"], vars(exp_manager))["net_arch"] == [64, 64]  # the entry's own kept
        assert entry.get("replay_buffer_kwargs") == kwargs


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("per_alpah", "unknown argument 'alpah' of PrioritizedReplayBuffer"),
        ("per_her", "prioritized replay replaces the replay buffer"),
        ("dueling1", "key 'dueling': expected true or false"),
    ],
)
def test_per_and_dueling_keys_are_checked(batched, case, message):
    result, _ = batched[case]
    assert result.returncode == 2 and message in result.stderr, result.stderr


TAXI = {"n_timesteps": 600, "policy": "MlpPolicy", "learning_rate": 0.001, "learning_starts": 200,
        "target_update_interval": 100, "exploration_fraction": 0.3}  # fmt: skip


def users_file(tmp_path, env="Taxi-v4", entry=TAXI):
    path = tmp_path / "my.yml"
    path.write_text(yaml.safe_dump({env: entry}))
    return path


def test_the_recommended_setting_is_built_from_the_users_own_entry(tmp_path):
    """--setting recommended on an env with no recommended/<env> entry: the env's own entry (the user's file's or the
    package's) with LayerNorm and, for TEDQN, λ = 0.2, said in one line; control: an existing entry is used as it is."""
    from sb3_tedqn.zoo.hyperparams import find_entry

    mine = users_file(tmp_path)
    entry, note = find_entry(mine, "Taxi-v4", RECOMMENDED_SETTING, "tedqn")
    assert entry == {"n_timesteps": 600, "policy": "MlpPolicy", "learning_rate": 0.001, "learning_starts": 200,
                     "target_update_interval": 100, "exploration_fraction": 0.3, "layer_norm": True,
                     "target_decay": 0.2}  # fmt: skip
    assert note == f"{mine}: no entry 'recommended/Taxi-v4': the recommended setting built from its entry 'Taxi-v4' " \
                   "with layer_norm: true, target_decay: 0.2"  # fmt: skip
    assert find_entry(mine, "Taxi-v4", RECOMMENDED_SETTING, "dqn")[0] == {**TAXI, "layer_norm": True}
    packaged, none = find_entry(hyperparams_file("tedqn"), "CartPole-v1", RECOMMENDED_SETTING, "tedqn")
    assert none is None and packaged == yaml.safe_load(hyperparams_file("tedqn").read_text())["recommended/CartPole-v1"]
    with pytest.raises(HyperparameterError, match=r"sb3_dqn.*cannot run the recommended setting"):
        find_entry(mine, "Taxi-v4", RECOMMENDED_SETTING, "sb3_dqn")


def test_an_env_with_no_entry_anywhere_gets_sb3s_defaults_with_a_budget(tmp_path):
    from sb3_tedqn.zoo.hyperparams import find_entry

    entry, note = find_entry(hyperparams_file("dqn"), "FrozenLake-v1", None, "dqn", n_timesteps=500)
    assert entry == {"policy": "MlpPolicy", "n_timesteps": 500} and "SB3's DQN defaults" in note
    entry, _ = find_entry(hyperparams_file("tedqn"), "FrozenLake-v1", RECOMMENDED_SETTING, "tedqn", n_timesteps=500)
    assert entry == {"policy": "MlpPolicy", "n_timesteps": 500, "layer_norm": True, "target_decay": 0.2}
    with pytest.raises(HyperparameterError, match=r"no entry 'FrozenLake-v1'.*give -n N .* -conf FILE"):
        find_entry(hyperparams_file("dqn"), "FrozenLake-v1", None, "dqn")  # no budget: how to give an entry


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_train_the_recommended_setting_on_the_users_env(tmp_path):
    """`train --setting recommended -conf my.yml` on Taxi-v4 (the user's entry) and on FrozenLake-v1 with -n (no entry
    anywhere): each trains the model the derived entry describes."""
    mine = users_file(tmp_path)
    out = cli("train", "--algo", "tedqn", "--env", "Taxi-v4", "--setting", "recommended", "-conf", str(mine),
              "--seed", "0", cwd=tmp_path)  # fmt: skip
    assert "the recommended setting built from its entry 'Taxi-v4' with layer_norm: true, target_decay: 0.2" in out.stdout
    model = TEDQN.load(tmp_path / "logs" / "tedqn" / "Taxi-v4_1" / "Taxi-v4.zip", device="cpu")
    assert model.target_decay == 0.2 and model.policy.layer_norm and model.lr_schedule(1.0) == 0.001
    assert model.num_timesteps == 600 and model.target_update_interval == 100
    out = cli("train", "--algo", "tedqn", "--env", "FrozenLake-v1", "--setting", "recommended", "-n", "400",
              "--seed", "0", cwd=tmp_path)  # fmt: skip
    assert "SB3's DQN defaults" in out.stdout
    model = TEDQN.load(tmp_path / "logs" / "tedqn" / "FrozenLake-v1_1" / "FrozenLake-v1.zip", device="cpu")
    assert model.target_decay == 0.2 and model.policy.layer_norm and model.lr_schedule(1.0) == 1e-4  # DQN's default
    failed = cli("train", "--algo", "tedqn", "--env", "FrozenLake-v1", "--setting", "recommended", cwd=tmp_path,
                 check=False)  # fmt: skip
    assert failed.returncode != 0 and "give -n N" in failed.stderr and len(failed.stderr.strip().splitlines()) == 1


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_diagnose_the_users_env_with_their_file_or_sb3s_defaults(tmp_path):
    mine = users_file(tmp_path, "FrozenLake-v1", {**TAXI, "n_timesteps": 1000})
    out = cli("diagnose", "--env", "FrozenLake-v1", "--seeds", "1", "-conf", str(mine), "--out", "fl", cwd=tmp_path)
    assert "Runs of DQN:" in out.stdout and out.stdout.strip().splitlines()[-1].endswith(f"-conf {mine}")
    hyperparams = yaml.safe_load((tmp_path / "fl" / "runs" / "dqn" / "seed0" / "hyperparams.yml").read_text())
    assert {k: v for k, v in hyperparams["FrozenLake-v1"].items() if k != "callback"} == {**TAXI, "n_timesteps": 1000}
    out = cli("diagnose", "--env", "Taxi-v4", "--seeds", "1", "-n", "600", "--out", "taxi", cwd=tmp_path)
    assert "Runs of DQN:" in out.stdout
    hyperparams = yaml.safe_load((tmp_path / "taxi" / "runs" / "dqn" / "seed0" / "hyperparams.yml").read_text())
    assert {k: v for k, v in hyperparams["Taxi-v4"].items() if k != "callback"} == {"policy": "MlpPolicy",
                                                                                      "n_timesteps": 600}  # fmt: skip
    failed = cli("diagnose", "--env", "Taxi-v4", "--seeds", "1", cwd=tmp_path, check=False)
    assert failed.returncode == 2 and "give -n N" in failed.stderr and len(failed.stderr.strip().splitlines()) == 1
