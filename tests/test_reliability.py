"""
Bad input, swept: one test per row of the table in docs/guide/reliability.md.

The command line answers each with one line naming the argument and exit code 2 (no traceback); Python raises
an exception SB3 users already catch (ValueError). Nothing is written, deleted or overwritten.
"""

import json
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3 import PPO

from sb3_tedqn import DQN, TEDQN, ResumableCheckpointCallback
from sb3_tedqn.cli import main
from sb3_tedqn.compare.cli import main as compare_main
from sb3_tedqn.tedqn import UnsupportedSpaceError


def cli(args: list[str], capsys, cwd: Path, monkeypatch) -> str:
    """Run ``sb3-tedqn ARGS`` in-process from ``cwd``; return its one error line (exit code 2 asserted)."""
    monkeypatch.chdir(cwd)
    with pytest.raises(SystemExit) as exit_:
        main(args)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def entry_file(folder: Path, **values) -> str:
    path = folder / "entry.yml"
    path.write_text(json.dumps({"CartPole-v1": {"n_timesteps": 1000, "policy": "MlpPolicy", **values}}))
    return str(path)


def untouched(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_yaml_unknown_key(tmp_path, capsys, monkeypatch):
    conf = entry_file(tmp_path, n_targts=3)
    args = ["train", "--algo", "tedqn", "--env", "CartPole-v1", "-conf", conf, "-f", "logs"]
    line = cli(args, capsys, tmp_path, monkeypatch)
    assert "unknown key 'n_targts'" in line and "did you mean 'n_targets'" in line
    assert not (tmp_path / "logs").exists()


def test_yaml_wrong_type(tmp_path, capsys, monkeypatch):
    conf = entry_file(tmp_path, learning_rate="fast")
    args = ["train", "--algo", "tedqn", "--env", "CartPole-v1", "-conf", conf, "-f", "logs"]
    line = cli(args, capsys, tmp_path, monkeypatch)
    assert "key 'learning_rate': expected a number, got 'fast'" in line
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("command", ["train", "compare"])
def test_unknown_env(tmp_path, capsys, monkeypatch, command):
    args = ["train", "--algo", "tedqn", "-f", "logs"] if command == "train" else ["compare", "--out", "grid"]
    line = cli([*args, "--env", "CartPoel-v1"], capsys, tmp_path, monkeypatch)
    assert "--env 'CartPoel-v1': not a registered Gymnasium env; did you mean 'CartPole-v1'?" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("budget", ["0", "-5"])
@pytest.mark.parametrize("command", ["train", "compare"])
def test_zero_or_negative_budget(tmp_path, capsys, monkeypatch, command, budget):
    args = ["train", "--algo", "tedqn", "-f", "logs"] if command == "train" else ["compare", "--out", "grid"]
    line = cli([*args, "--env", "CartPole-v1", "-n", budget], capsys, tmp_path, monkeypatch)
    assert f"-n/--n-timesteps must be a positive number of env steps, got {budget}" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("budget", [0, -5])
def test_zero_or_negative_budget_in_python(budget):
    model = DQN("MlpPolicy", "CartPole-v1")
    with pytest.raises(ValueError, match="`total_timesteps` must be a positive number"):
        model.learn(budget)


def test_continuous_action_space(tmp_path, capsys, monkeypatch):
    line = cli(["train", "--algo", "tedqn", "--env", "Pendulum-v1", "-f", "logs"], capsys, tmp_path, monkeypatch)
    assert "--env 'Pendulum-v1': TEDQN needs a Discrete action space" in line and "Box(" in line
    with pytest.raises(ValueError, match="`env`: TEDQN needs a Discrete action space") as error:
        TEDQN("MlpPolicy", "Pendulum-v1")
    assert isinstance(error.value, (UnsupportedSpaceError, AssertionError))  # what SB3 code catches there


def test_load_with_an_env_of_another_shape(tmp_path):
    model = TEDQN("MlpPolicy", "CartPole-v1")
    model.save(tmp_path / "model")
    before = untouched(tmp_path)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        TEDQN.load(tmp_path / "model", env=gym.make("Acrobot-v1"))
    assert untouched(tmp_path) == before


def test_checkpoint_or_file_of_another_algorithm(tmp_path):
    model = TEDQN("MlpPolicy", "CartPole-v1", learning_starts=50, buffer_size=1000)
    model.learn(200, callback=ResumableCheckpointCallback(100, str(tmp_path / "ckpt")))
    before = untouched(tmp_path)
    with pytest.raises(ValueError, match="DQN fixes n_targets=1, but this model has n_targets=3"):
        DQN.load_checkpoint(str(tmp_path / "ckpt"))
    PPO("MlpPolicy", "CartPole-v1", n_steps=64).save(tmp_path / "ppo")
    with pytest.raises(ValueError, match=r"needs a TEDQNPolicy .* got ActorCriticPolicy"):
        TEDQN.load(tmp_path / "ppo")
    assert {k: v for k, v in untouched(tmp_path).items() if k in before} == before


def test_compare_into_a_folder_holding_another_grid(tmp_path, capsys, monkeypatch):
    grid = tmp_path / "grid"
    grid.mkdir()
    spec = {"env": "CartPole-v1", "algos": ["dqn"], "seeds": [0], "n_timesteps": 500, "setting": None, "conf_dir": None,
            "eval_freq": 500, "eval_episodes": 2, "q_eval_freq": 500, "params": []}  # fmt: skip
    (grid / "grid.json").write_text(json.dumps(spec))
    before = untouched(tmp_path)
    line = cli(["compare", "--env", "CartPole-v1", "--algos", "dqn", "--seeds", "1", "-n", "700", "--out", "grid"],
               capsys, tmp_path, monkeypatch)  # fmt: skip
    assert "describes another grid" in line and "use another --out or the same flags" in line
    after = untouched(tmp_path)
    assert {k: after[k] for k in before} == before and set(after) - set(before) <= {"grid/.lock"}  # only its lock


def test_report_on_a_folder_without_a_grid(tmp_path, capsys, monkeypatch):
    (tmp_path / "notes.txt").write_text("not a grid")
    before = untouched(tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        compare_main(["report", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.strip().startswith("error: report:") and "no grid.json" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert untouched(tmp_path) == before


def test_unknown_algorithm(tmp_path, capsys, monkeypatch):
    line = cli(["train", "--algo", "tedqnn", "--env", "CartPole-v1", "-f", "logs"], capsys, tmp_path, monkeypatch)
    assert "Unknown algorithm 'tedqnn'" in line
