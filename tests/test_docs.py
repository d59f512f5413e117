"""The documentation: the Sphinx site builds without a warning, and every Python example in it (and in the
README) runs, so that none can rot. Examples run as written, with ``learn()`` capped at 1,000 steps."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [
    *sorted(p for p in (ROOT / "docs").rglob("*.md") if p.relative_to(ROOT / "docs").parts[0] not in ("results", "_build")),
    ROOT / "README.md",
]
EXAMPLES = [(page, block) for page in PAGES for block in re.findall(r"```python\n(.*?)```", page.read_text(), re.S)]


def test_docs_build_without_warnings(tmp_path):
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(ROOT / "docs"), str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-5000:]
    assert (tmp_path / "modules" / "tedqn.html").exists()
    assert "target_decay" in (tmp_path / "modules" / "tedqn.html").read_text()  # autodoc found the docstrings


def test_there_are_examples():
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize(("page", "code"), EXAMPLES, ids=[f"{p.relative_to(ROOT)}-{i}" for i, (p, _) in enumerate(EXAMPLES)])
def test_example_runs(tmp_path, monkeypatch, page, code):
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    learn = OffPolicyAlgorithm.learn

    def short_learn(self, total_timesteps, *args, **kwargs):
        return learn(self, min(total_timesteps, 1_000), *args, **kwargs)

    monkeypatch.setattr(OffPolicyAlgorithm, "learn", short_learn)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{page.name} example", "exec"), {"__name__": "__doc_example__"})


def test_the_performance_table_is_the_committed_outputs(tmp_path):
    """docs/performance.md opens with the table that benchmarks/performance_table.py renders from the JSON outputs
    in benchmarks/results/; a changed output renders another table (the control), so a stale page fails."""
    import json
    import shutil

    from benchmarks import performance_table

    assert performance_table.page_table() == performance_table.render()
    changed = tmp_path / "results"
    shutil.copytree(performance_table.RESULTS, changed)
    data = json.loads((changed / "learn_ratio.json").read_text())
    data["learn"]["CartPole-v1"]["variants"]["dqn"]["ratio_to_sb3_dqn"] += 0.1
    (changed / "learn_ratio.json").write_text(json.dumps(data))
    assert performance_table.render(changed) != performance_table.page_table()


def test_the_guides_picture_is_drawn_from_the_diagnosis_rules(tmp_path):
    """docs/_static/diagnosis.png is what docs/figures/diagnosis_flow.py draws (same size), and the script draws
    each answer's command from the rules (a changed command changes the picture's text)."""
    import importlib.util

    import matplotlib.image

    spec = importlib.util.spec_from_file_location("diagnosis_flow", ROOT / "docs" / "figures" / "diagnosis_flow.py")
    flow = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(flow)
    drawn = matplotlib.image.imread(flow.draw(tmp_path / "diagnosis.png"))
    committed = matplotlib.image.imread(ROOT / "docs" / "_static" / "diagnosis.png")
    assert drawn.shape == committed.shape and drawn.std() > 0.01  # not blank
    from sb3_tedqn.instability import ADVICE

    text = flow.labels()
    for verdict, advice in ADVICE.items():  # each answer's box holds its command, as the rules write it
        shown = text[verdict].split("$ ", 1)[1].replace("\\", "").split()  # the words, without the line break
        assert shown == advice.command("ENV").split(), verdict
    # and the box for a user who will not diagnose names a setting the hyperparameter files hold for each env
    from sb3_tedqn.zoo.hyperparams import hyperparams_file, load_entry

    *shown, flag, setting = text["recommended"].split("$ ", 1)[1].replace("\\", "").split()
    assert shown == ["sb3-tedqn", "train", "--algo", "tedqn", "--env", "ENV"] and flag == "--setting"
    for env in ("CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3"):
        assert load_entry(hyperparams_file("tedqn"), env, setting)["target_decay"] == 0.2


def prose_paragraphs(text: str) -> list[str]:
    """The paragraphs of a Markdown page outside its code blocks, tables and pictures."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    blocks = [block.strip() for block in re.split(r"\n\s*\n", text)]
    return [b for b in blocks if b and not b.startswith(("|", "![", "#"))]


def test_no_readme_paragraph_runs_over_100_words():
    long = [p[:60] for p in prose_paragraphs((ROOT / "README.md").read_text()) if len(p.split()) > 100]
    assert not long, long
    # control: two paragraphs run together are caught
    joined = "\n\n".join(prose_paragraphs((ROOT / "README.md").read_text())[:6]).replace("\n\n", " ")
    assert any(len(p.split()) > 100 for p in prose_paragraphs(joined))


def test_the_readmes_first_screen_holds_the_answer():
    """Within its first 50 lines: the three commands, the recommended setting in code, the three-way choice and the
    picture."""
    top = "\n".join((ROOT / "README.md").read_text().splitlines()[:50])
    for needed in ("make install", "make test", "python examples/quickstart.py", "target_decay=0.2",
                   "layer_norm=True", "sb3-tedqn diagnose", "docs/_static/diagnosis.png"):  # fmt: skip
        assert needed in top, needed
    assert len(re.findall(r"^- \*\*", top, re.M)) == 3  # the three ways to choose


def short_answer(text: str) -> str:
    """The guide's short answer: from its bold lead to the commands."""
    return text.split("**Short answer.**", 1)[1].split("```", 1)[0].strip()


def test_the_guides_short_answer_is_three_sentences_and_at_most_80_words():
    text = (ROOT / "docs" / "when.md").read_text()
    answer = short_answer(text)
    sentences = re.split(r"(?<=[.)])\s+(?=[A-Z])", answer)
    assert len(sentences) == 3, sentences
    assert len(answer.split()) <= 80, len(answer.split())
    # control: a 120-word answer, in the page's own form, is caught
    long = "**Short answer.** " + " ".join(["word"] * 119) + " end.\n\n```bash\nsb3-tedqn diagnose\n```"
    assert len(short_answer(long).split()) == 120 > 80
    commands = text.split("**Short answer.**", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    assert commands.count("sb3-tedqn diagnose") == 2
