"""
``sb3-tedqn diagnose`` and the rules it shares with the decision guide (``sb3_tedqn.instability``).

- the guide's "What to set" table holds, word for word, the row of every verdict the command can give;
- the rules, applied to the committed grid cells, give the guide's own counts (DQN's values over the bound on
  CartPole-v1, the fall-backs at a target update every 10 env steps on Acrobot-v1);
- from a saved run (an RL Zoo folder, a SB3 DQN .zip) the held-out max Q equals one computed here by hand;
- bad input gets one clear line and exit status 2.
"""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN as SB3DQN

from sb3_tedqn import instability
from sb3_tedqn.cli import main

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def what_to_set_rows(text: str) -> list[list[str]]:
    """The cells of the guide's "What to set" table."""
    section = text.split("## 3. What to set", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("|---")]
    return [[cell.strip() for cell in re.split(r"(?<!\\)\|", row)[1:-1]] for row in rows[1:]]


def advice_rows_found(text: str) -> dict[str, int]:
    rows = what_to_set_rows(text)
    return {verdict: sum(r[0] == a.row and r[1] == a.run for r in rows) for verdict, a in instability.ADVICE.items()}


def test_every_verdict_has_its_row_in_the_guide():
    text = (ROOT / "docs" / "when.md").read_text()
    assert len(what_to_set_rows(text)) >= 10
    assert advice_rows_found(text) == {verdict: 1 for verdict in instability.ADVICE}
    # control: a guide whose row was reworded (the advice changed) no longer matches
    changed = text.replace("| keep DQN (or DDQN) |", "| keep DQN |")
    assert advice_rows_found(changed)["stable"] == 0


def cells(grid: str, label: str, seeds: range = range(10)) -> list[dict]:
    return [json.loads((RESULTS / grid / "runs" / label / f"seed{s}" / "result.json").read_text()) for s in seeds]


def verdicts(grid: str, label: str, env_id: str, bound: float, threshold: float, seeds: range = range(10)) -> tuple[int, int]:
    """(seeds over the bound at the end, seeds that fell back) by the package's rules, from committed cells."""
    floor = instability.random_policy_score(env_id)
    over = falls = 0
    for cell in cells(grid, label, seeds):
        over += instability.over_bound(cell["q"]["heldout_q"][-1], instability.Bound(bound, 0.0, "test"))
        falls += instability.fell_back(np.mean(cell["episode_returns"], axis=1), threshold, floor)
    return over, falls


def test_the_rules_give_the_guides_counts_on_the_committed_grids():
    # the guide: DQN's held-out values ended above the bound on 10 of 10 seeds 0-9, TEDQN's on 1
    assert verdicts("CartPole-v1-rivals", "dqn", "CartPole-v1", 100.0, 475)[0] == 10
    assert verdicts("CartPole-v1-rivals", "tedqn", "CartPole-v1", 100.0, 475)[0] == 1
    # the guide: at a target update every 10 env steps DQN's evaluations fell back to -500 after reaching -100
    # on 8 of 10 seeds, TEDQN's never; DQN + LayerNorm fell back on 1 of 10
    p = "target_update_interval=10"
    assert verdicts("Acrobot-v1-rivals", f"dqn@{p}", "Acrobot-v1", 0.0, -100) == (0, 8)
    assert verdicts("Acrobot-v1-rivals", f"tedqn@{p}", "Acrobot-v1", 0.0, -100) == (0, 0)
    assert verdicts("Acrobot-v1-rivals", f"dqn@{p},layer_norm=true", "Acrobot-v1", 0.0, -100) == (0, 1)
    # the recommendation page: the adopt-blind designs fell back on none of their 10 seeds at period 10
    for design in ("layer_norm=true,target_decay=0.2", "layer_norm=true,n_steps=3"):
        assert verdicts("Acrobot-v1-adopt-p10", f"tedqn@{p},{design}", "Acrobot-v1", 0.0, -100) == (0, 0)
    # its confirmation on seeds 30-39: over the bound at the end on CartPole-v1, the winner 0, DQN + LayerNorm 0, DQN 10
    fresh = range(30, 40)
    winner = "layer_norm=true,target_decay=0.2"
    assert verdicts("CartPole-v1-adopt-confirm", f"tedqn@{winner}", "CartPole-v1", 100.0, 475, fresh)[0] == 0
    assert verdicts("CartPole-v1-adopt-confirm", "dqn@layer_norm=true", "CartPole-v1", 100.0, 475, fresh)[0] == 0
    assert verdicts("CartPole-v1-adopt-confirm", "dqn", "CartPole-v1", 100.0, 475, fresh)[0] == 10
    # and at period 10 on Acrobot-v1 the scores fell back on 0 (winner), 3 (DQN + LayerNorm) and 8 (DQN) of seeds 30-39
    confirm = "Acrobot-v1-adopt-p10-confirm"
    assert verdicts(confirm, f"tedqn@{p},{winner}", "Acrobot-v1", 0.0, -100, fresh) == (0, 0)
    assert verdicts(confirm, f"dqn@{p},layer_norm=true", "Acrobot-v1", 0.0, -100, fresh) == (0, 3)
    assert verdicts(confirm, f"dqn@{p}", "Acrobot-v1", 0.0, -100, fresh) == (0, 8)
    # and on MountainCar-v0 no arm's score fell back (threshold -110) on seeds 30-39
    for arm in ("dqn", "dqn@layer_norm=true", f"tedqn@{winner}"):
        assert verdicts("MountainCar-v0-adopt-confirm", arm, "MountainCar-v0", 0.0, -110, fresh) == (0, 0)
    # and on LunarLander-v3 none fell back either (threshold 200; no useful bound, so none is applied)
    for arm in ("dqn", "dqn@layer_norm=true", f"tedqn@{winner}"):
        assert verdicts("LunarLander-v3-adopt-confirm", arm, "LunarLander-v3", np.inf, 200, fresh)[1] == 0
    # and on Acrobot-v1 with RL Zoo's entry (threshold -100) they fell back on 0 (winner), 0 (DQN + LayerNorm), 1 (DQN)
    for arm, count in ((f"tedqn@{winner}", 0), ("dqn@layer_norm=true", 0), ("dqn", 1)):
        assert verdicts("Acrobot-v1-adopt-confirm", arm, "Acrobot-v1", 0.0, -100, fresh)[1] == count
    # and what the command would say of each
    assert instability.verdict([True, False], [False, False]) == "over_bound"
    assert instability.verdict([False, False], [False, True]) == "falls_back"
    assert instability.verdict([False, False], [False, None]) == "stable"


def test_the_rules_on_plain_numbers():
    assert instability.fell_back([-500, -90, -80, -480], -100, floor=-500)  # -480 <= -500 + 0.1 * 400 = -460
    assert not instability.fell_back([-500, -90, -80, -450], -100, floor=-500)
    assert not instability.fell_back([-500, -480, -500], -100, floor=-500)  # never learned: no fall-back
    assert instability.fell_back([1, 2], None, floor=0) is None
    bound = instability.bound_from_rewards([1.0, 1.0, 1.0], 0.99)
    assert bound is not None and abs(bound.value - 100.0) < 1e-9
    assert instability.bound_from_rewards([-1.0, 0.0], 0.99).value == 0.0  # max(r_max, 0) / (1 - gamma)
    assert instability.bound_from_rewards(np.linspace(-3, 3, 50), 0.99) is None  # shaped
    assert instability.overestimating(30.0, 10.0) and not instability.overestimating(15.0, 10.0)


@pytest.fixture(scope="module")
def sb3_file(tmp_path_factory) -> Path:
    """A model saved by SB3's own DQN, with no zoo folder around it."""
    path = tmp_path_factory.mktemp("sb3") / "model.zip"
    SB3DQN("MlpPolicy", "CartPole-v1", learning_starts=100, buffer_size=2_000, seed=0).learn(600).save(path)
    return path


def diagnose_json(args, capsys) -> dict:
    main(["diagnose", *args, "--json"])
    return json.loads(capsys.readouterr().out)


def test_an_sb3_dqn_file(sb3_file, capsys):
    out = diagnose_json([str(sb3_file), "--env", "CartPole-v1"], capsys)
    [run] = out["runs"]
    # the held-out max Q computed here by hand: 512 states of a random policy seeded 12345, online network's max
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=12_345)
    env.action_space.seed(12_345)
    states = []
    while len(states) < 512:
        states.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    model = SB3DQN.load(sb3_file, device="cpu")
    with th.no_grad():
        expected = model.q_net(th.as_tensor(np.array(states))).max(dim=1)[0].mean().item()
    assert abs(run["heldout_q"] - expected) < 1e-5
    assert abs(run["bound"] - 100.0) < 1e-6 and run["bound_source"] == "the largest reward observed"
    assert run["over"] is False and out["verdict"] == "stable"
    assert run["fell_back"] is None  # no evaluations beside a bare file
    assert not out["advice"].startswith("No run reached the threshold")  # none was read, so none is claimed
    assert out["next"] == "sb3-tedqn train --algo dqn --env CartPole-v1 -params layer_norm:True"
    # --r-max: a bound under the values turns the verdict and the advice
    low = diagnose_json([str(sb3_file), "--env", "CartPole-v1", "--r-max", str(expected * 0.01 / 2)], capsys)
    assert low["runs"][0]["over"] is True and low["runs"][0]["bound_source"] == "--r-max"
    assert low["verdict"] == "over_bound" and low["next"] == "sb3-tedqn train --algo tedqn --env CartPole-v1"


def test_a_zoo_folder_with_its_evaluations(tmp_path, capsys):
    main(["train", "--algo", "dqn", "--env", "CartPole-v1", "-n", "2000", "--eval-freq", "500", "--eval-episodes",
          "2", "-f", str(tmp_path / "logs"), "--log-interval", "-1"])  # fmt: skip
    capsys.readouterr()
    checkpoints = tmp_path / "logs" / "dqn" / "CartPole-v1_1" / "checkpoints"  # a run's checkpoints are no run
    checkpoints.mkdir()
    shutil.copy(tmp_path / "logs" / "dqn" / "CartPole-v1_1" / "CartPole-v1.zip", checkpoints / "checkpoint_2000.zip")
    out = diagnose_json([str(tmp_path / "logs")], capsys)  # the env is read from the zoo's folder
    [run] = out["runs"]
    assert out["env"] == "CartPole-v1" and run["model"].endswith("CartPole-v1_1/CartPole-v1.zip")
    evaluations = np.load(tmp_path / "logs" / "dqn" / "CartPole-v1_1" / "evaluations.npz")
    assert run["scores"] == pytest.approx(evaluations["results"].mean(axis=1).tolist())
    assert run["threshold"] == 475 and run["fell_back"] is False
    main(["diagnose", str(tmp_path / "logs" / "dqn" / "CartPole-v1_1")])
    text = capsys.readouterr().out.splitlines()
    assert text[0] == "Runs of DQN:"  # what made the run: this package's DQN (K = 1, DQN's target)
    assert text[1].startswith(run["model"]) and "under the bound 100.0" in text[1]
    assert text[-2].startswith("Advice: No run reached the threshold") and text[-1].startswith("Next: sb3-tedqn train")


def test_a_shaped_reward_uses_the_overestimation_gap(tmp_path, capsys):
    path = tmp_path / "lunar.zip"
    SB3DQN("MlpPolicy", "LunarLander-v3", learning_starts=10_000, buffer_size=2_000, seed=0).save(path)
    [run] = diagnose_json([str(path), "--env", "LunarLander-v3"], capsys)["runs"]
    assert run["bound"] is None and "shaped reward" in run["bound_source"]
    assert run["gap"] == pytest.approx(run["predicted_q"] - run["discounted_return"])


def test_a_setting_trained_first(tmp_path, capsys):
    out = tmp_path / "grid"
    main(["diagnose", "--env", "CartPole-v1", "--seeds", "1", "-n", "1500", "--out", str(out)])
    lines = capsys.readouterr().out.splitlines()
    seed_line = next(line for line in lines if line.startswith("seed 0: "))
    heldout = json.loads((out / "runs" / "dqn" / "seed0" / "result.json").read_text())["q"]["heldout_q"]
    assert f"over the bound at 0 of {len(heldout)} evaluations" in seed_line and max(heldout) < 100
    assert lines[-1] == "Next: sb3-tedqn train --algo dqn --env CartPole-v1 -params layer_norm:True"


def fails_with(args, capsys, *words) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(["diagnose", *args])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    for word in words:
        assert word in err, err
    return err


def test_bad_input_gets_one_line(tmp_path, capsys, sb3_file):
    from stable_baselines3 import PPO, SAC

    PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32).save(tmp_path / "ppo.zip")
    fails_with([str(tmp_path / "ppo.zip"), "--env", "CartPole-v1"], capsys, "ActorCriticPolicy", "not a DQN")
    SAC("MlpPolicy", "Pendulum-v1", buffer_size=100).save(tmp_path / "sac.zip")
    fails_with([str(tmp_path / "sac.zip"), "--env", "Pendulum-v1"], capsys, "continuous")
    fails_with([str(tmp_path / "missing.zip")], capsys, "no such file")
    (tmp_path / "damaged.zip").write_bytes(b"PK\x03\x04 not really a zip")
    fails_with([str(tmp_path / "damaged.zip"), "--env", "CartPole-v1"], capsys, "not a readable SB3 model file")
    fails_with([str(sb3_file), "--env", "NoSuchEnv-v0"], capsys, "no such env")
    fails_with(["--env", "NoSuchEnv-v0"], capsys, "no such env")
    fails_with([str(sb3_file)], capsys, "Give --env")  # a bare file: which env?
    fails_with([], capsys, "give PATH")
    (tmp_path / "empty").mkdir()
    fails_with([str(tmp_path / "empty")], capsys, "no saved model")
    # control: the same file with its env is diagnosed
    main(["diagnose", str(sb3_file), "--env", "CartPole-v1"])
    assert capsys.readouterr().out.splitlines()[-1].startswith("Next: ")


#: gym 0.26 (the package gymnasium replaced), installed apart by `make install` for the test of SB3 1.x files: not
#: importable in this environment, where SB3 and gymnasium run as they do for most users
GYM = ROOT / ".venv" / "gym-0.26"

#: writes a copy of an SB3 file (argv 1) with its spaces pickled as real ``gym.spaces`` objects (argv 2), as SB3 1.x
#: saved them; then loads it with SB3's own DQN.load (which converts them through shimmy) and prints its spaces
GYM_COPY = """
import json, sys, zipfile
import gym, numpy as np
from stable_baselines3 import DQN
from stable_baselines3.common.save_util import data_to_json
spaces = {"observation_space": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), "action_space": gym.spaces.Discrete(2)}
with zipfile.ZipFile(sys.argv[1]) as old, zipfile.ZipFile(sys.argv[2], "w") as new:
    for item in old.infolist():
        content = old.read(item.filename)
        if item.filename == "data":
            content = json.dumps({**json.loads(content), **json.loads(data_to_json(spaces))}).encode()
        new.writestr(item, content)
data = json.loads(zipfile.ZipFile(sys.argv[2]).read("data"))
print(data["action_space"][":type:"], DQN.load(sys.argv[2], device="cpu").action_space)
"""


def with_gym(*command: str) -> subprocess.CompletedProcess:
    """``python COMMAND`` where ``gym`` 0.26 is importable, as it is for many RL Zoo users."""
    assert (GYM / "gym").is_dir(), f"gym 0.26 is not in {GYM}: `make install` puts it there for this test"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(GYM), str(ROOT)]))
    return subprocess.run([sys.executable, *command], env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.ci  # moved out of `make test` to keep it under ten minutes; .ci/run runs it after `make test`
def test_an_sb3_1x_file_with_gym_spaces_where_gym_is_installed(sb3_file, tmp_path, capsys):
    """RL Zoo's published DQN agents (SB3 1.x) pickled their spaces with `gym`. Where gym is installed they unpickle
    as gym spaces: diagnosed (SB3 converts them, as its own DQN.load does), with the held-out max Q of the same
    parameters. Control: the file's spaces are gym's, and SB3's load reads it."""
    old = tmp_path / "dqn_CartPole-v1.zip"
    (tmp_path / "make_gym_copy.py").write_text(GYM_COPY)
    made = with_gym(str(tmp_path / "make_gym_copy.py"), str(sb3_file), str(old))
    assert made.returncode == 0, made.stderr
    assert made.stdout.split() == ["<class", "'gym.spaces.discrete.Discrete'>", "Discrete(2)"], made.stdout
    diagnosed = with_gym("-m", "sb3_tedqn", "diagnose", str(old), "--env", "CartPole-v1", "--json")
    assert diagnosed.returncode == 0, diagnosed.stderr
    [run] = json.loads(diagnosed.stdout)["runs"]
    [same] = diagnose_json([str(sb3_file), "--env", "CartPole-v1"], capsys)["runs"]
    assert run["heldout_q"] == same["heldout_q"] and run["run"]["algo"] == "sb3_dqn"
    wrong = with_gym("-m", "sb3_tedqn", "diagnose", str(old), "--env", "Acrobot-v1")  # its spaces are read, not --env's
    assert wrong.returncode == 2 and "are not --env Acrobot-v1's" in wrong.stderr.strip().splitlines()[-1]


def unreadable_copy(source: Path, target: Path, schedules: bool = True) -> Path:
    """``source`` with its spaces, and its schedules, pickled as objects of a module this Python cannot import, as
    SB3 1.x files read where ``gym`` is not installed (RL Zoo's published DQN files)."""
    import base64
    import zipfile

    def pickled(module: str, name: str) -> dict[str, str]:
        payload = base64.b64encode(f"\x80\x02c{module}\n{name}\nq\x00)\x81q\x01.".encode("latin-1")).decode()
        return {":type:": f"<class '{module}.{name}'>", ":serialized:": payload}

    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for item in old.infolist():
            content = old.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                data["observation_space"] = pickled("gym_not_installed.spaces.box", "Box")
                data["action_space"] = pickled("gym_not_installed.spaces.discrete", "Discrete")
                if schedules:
                    for key in ("lr_schedule", "exploration_schedule"):
                        data[key] = pickled("schedules_not_installed", "Schedule")
                content = json.dumps(data).encode()
            new.writestr(item, content)
    return target


def test_an_sb3_1x_file_read_where_gym_is_not_installed(sb3_file, tmp_path, capsys):
    """Where `gym` is missing, an SB3 1.x file's spaces and schedules cannot be unpickled: diagnosed with --env's
    spaces and stand-in schedules, with the held-out max Q of the same parameters. Controls: SB3's own load fails
    on such a file, and --env's spaces alone (without the stand-in schedules) do not read it."""
    from stable_baselines3.common.save_util import load_from_zip_file

    old = unreadable_copy(sb3_file, tmp_path / "dqn_CartPole-v1.zip")
    with pytest.raises(ModuleNotFoundError, match="gym_not_installed"):
        SB3DQN.load(old, device="cpu")
    env = gym.make("CartPole-v1")
    with pytest.raises(ModuleNotFoundError, match="schedules_not_installed"):
        load_from_zip_file(old, custom_objects={"observation_space": env.observation_space,
                                                "action_space": env.action_space})  # fmt: skip
    [run] = diagnose_json([str(old), "--env", "CartPole-v1"], capsys)["runs"]
    [same] = diagnose_json([str(sb3_file), "--env", "CartPole-v1"], capsys)["runs"]
    assert run["heldout_q"] == same["heldout_q"] and run["run"]["algo"] == "sb3_dqn"
    # its spaces come from --env: a network for 4 observations and 2 actions does not fit Acrobot-v1's 6 and 3
    fails_with([str(old), "--env", "Acrobot-v1"], capsys, str(old), "does not fit --env Acrobot-v1")
    fails_with([str(old), "--env", "Pendulum-v1"], capsys, str(old), "discrete actions")


def test_more_bad_input_gets_one_line(sb3_file, tmp_path, capsys):
    """An empty file, a file that is not a .zip, an empty .zip, a file of other spaces than --env's: one line, exit 2."""
    import zipfile

    (tmp_path / "empty.zip").write_bytes(b"")
    fails_with([str(tmp_path / "empty.zip"), "--env", "CartPole-v1"], capsys, "empty.zip", "not a readable SB3 model")
    (tmp_path / "notes.txt").write_text("not a model")
    fails_with([str(tmp_path / "notes.txt"), "--env", "CartPole-v1"], capsys, "notes.txt", "not a model .zip")
    zipfile.ZipFile(tmp_path / "hollow.zip", "w").close()
    fails_with([str(tmp_path / "hollow.zip"), "--env", "CartPole-v1"], capsys, "hollow.zip", "(no saved data)")
    fails_with([str(sb3_file), "--env", "Acrobot-v1"], capsys, "are not --env Acrobot-v1's", "shape (4,)")
    fails_with([str(sb3_file), "--env", "Pendulum-v1"], capsys, "discrete actions")


@pytest.fixture(scope="module")
def recommended_file(tmp_path_factory) -> Path:
    """A short run of the recommended setting (TEDQN, LayerNorm, λ = 0.2), saved."""
    from sb3_tedqn import TEDQN

    path = tmp_path_factory.mktemp("recommended") / "model.zip"
    model = TEDQN("MlpPolicy", "CartPole-v1", target_decay=0.2, policy_kwargs=dict(layer_norm=True),
                  learning_starts=100, buffer_size=2_000, seed=0)  # fmt: skip
    model.learn(400).save(path)
    return path


def test_the_advice_fits_the_runs_algorithm(recommended_file, tmp_path, capsys):
    """A recommended-setting run is told what it is and never to keep (or switch to) DQN; DQN + LayerNorm over the
    bound is told TEDQN; a DQN run keeps the guide's advice (control)."""
    from sb3_tedqn import DQN

    out = diagnose_json([str(recommended_file), "--env", "CartPole-v1"], capsys)
    assert out["run"] == "TEDQN (K = 3, λ = 0.2, LayerNorm: the recommended setting)"
    assert out["verdict"] == "stable" and "keep it" in out["advice"] and "--algo dqn" not in out["next"]
    assert out["next"] == "sb3-tedqn diagnose --env CartPole-v1 --seeds 3" and out["guide_row"] is None
    over = diagnose_json([str(recommended_file), "--env", "CartPole-v1", "--r-max", "0"], capsys)  # a bound of 0
    assert over["runs"][0]["heldout_q"] > 0 and over["verdict"] == "over_bound"
    assert over["next"].startswith("sb3-tedqn compare --env CartPole-v1 --algos dqn dqn@layer_norm=true")
    assert "keep" not in over["advice"].split(";")[0]
    main(["diagnose", str(recommended_file), "--env", "CartPole-v1"])
    assert capsys.readouterr().out.splitlines()[0] == "Runs of TEDQN (K = 3, λ = 0.2, LayerNorm: the recommended setting):"
    ln = tmp_path / "dqn_ln.zip"
    DQN("MlpPolicy", "CartPole-v1", policy_kwargs=dict(layer_norm=True), learning_starts=100, seed=0).learn(300).save(ln)
    ln_out = diagnose_json([str(ln), "--env", "CartPole-v1", "--r-max", "0"], capsys)
    assert ln_out["run"] == "DQN + LayerNorm" and ln_out["verdict"] == "over_bound"
    assert ln_out["next"] == "sb3-tedqn train --algo tedqn --env CartPole-v1"
    plain = tmp_path / "dqn.zip"
    DQN("MlpPolicy", "CartPole-v1", learning_starts=100, seed=0).learn(300).save(plain)
    plain_out = diagnose_json([str(plain), "--env", "CartPole-v1"], capsys)
    assert plain_out["run"] == "DQN" and plain_out["guide_row"] == instability.ADVICE[plain_out["verdict"]].row


class Forever(gym.Env):
    """CartPole-v1's spaces and an episode that never ends (as a MinAtar game's greedy episode may not)."""

    observation_space = gym.make("CartPole-v1").observation_space
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(4, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(4, dtype=np.float32), 1.0, False, False, {}


def test_greedy_episodes_of_an_env_with_no_time_limit_are_cut_and_said_so(sb3_file, capsys):
    from sb3_tedqn.diagnose import EPISODE_CAP, episode_limit

    gym.register("NeverEnds-v0", entry_point=Forever)  # no max_episode_steps
    assert episode_limit("NeverEnds-v0", None) == EPISODE_CAP and episode_limit("CartPole-v1", None) is None
    out = diagnose_json([str(sb3_file), "--env", "NeverEnds-v0", "--max-episode-steps", "300", "--r-max", "1"], capsys)
    [run] = out["runs"]
    assert run["episodes_cut"] == 5 and run["episode_limit"] == 300
    main(["diagnose", str(sb3_file), "--env", "NeverEnds-v0", "--max-episode-steps", "300", "--r-max", "1"])
    assert "5 of 5 greedy episodes cut at 300 steps (--max-episode-steps)" in capsys.readouterr().out
    # control: CartPole-v1's episodes end by its own limit or earlier, and none is said to be cut
    [own] = diagnose_json([str(sb3_file), "--env", "CartPole-v1"], capsys)["runs"]
    assert own["episodes_cut"] == 0 and own["episode_limit"] is None
    fails_with([str(sb3_file), "--env", "CartPole-v1", "--max-episode-steps", "0"], capsys, "must be a positive")


def test_a_bug_shows_as_a_bug_not_as_bad_input(sb3_file, capsys, monkeypatch):
    """A fault of the package (here a TypeError inside the diagnosis) is not told as bad input: exit 3, its type and
    how to report it; control: bad input still gets its one line and exit 2."""
    import sb3_tedqn.diagnose as diagnose

    def broken(*args, **kwargs):
        found = None
        return found["heldout_q"]  # a bug: TypeError (written through a name: a literal None warns when compiled)

    monkeypatch.setattr(diagnose, "diagnose_model", broken)
    with pytest.raises(SystemExit) as exit_info:
        main(["diagnose", str(sb3_file), "--env", "CartPole-v1"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 3 and "internal error (TypeError" in err and "bug of sb3-tedqn" in err
    fails_with([str(sb3_file), "--env", "NoSuchEnv-v0"], capsys, "no such env")
