"""
The opening table of docs/performance.md, rendered from the committed benchmark outputs in benchmarks/results/.

    python -m benchmarks.performance_table            # print the table
    python -m benchmarks.performance_table --write    # put it into docs/performance.md, between its markers

Every figure in the table is read from an output file that a benchmark script wrote (named in the last column);
nothing is typed by hand, and a test checks that the page holds what this script renders.
"""

import argparse
import json
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "performance.md"
START, END = "<!-- performance-table: start -->", "<!-- performance-table: end -->"


def _load(results: Path, name: str) -> dict[str, Any]:
    return json.loads((results / name).read_text())


def _row(setting: str, variant: str, base: str, ours: str, ratio: float, source: str) -> str:
    return f"| {setting} | {variant} | {base} | {ours} | **{ratio:.2f}×** | `{source}` |"


def rows(results: Path = RESULTS) -> list[str]:
    out = []
    learn = _load(results, "learn_ratio.json")
    for env_id, run in learn["learn"].items():
        variants, setting = run["variants"], f"{env_id}, package entry, `learn({run['timesteps']:,})`"
        base = f"{variants['sb3_dqn']['best_s']:.2f} s"
        for name, label in (("dqn", "`sb3_tedqn.DQN` (K = 1)"), ("tedqn_k3", "TEDQN (K = 3)")):
            v = variants[name]
            out.append(_row(setting, label, base, f"{v['best_s']:.2f} s", v["ratio_to_sb3_dqn"], "learn_ratio.json"))
        if "tedqn_k3_per" in variants:
            v, uniform = variants["tedqn_k3_per"], variants["tedqn_k3"]
            out.append(_row(setting, "TEDQN (K = 3), prioritized, against uniform replay", f"{uniform['best_s']:.2f} s",
                            f"{v['best_s']:.2f} s", v["ratio_to_uniform"], "learn_ratio.json"))  # fmt: skip
    add = learn["buffer_add"]
    base, ours = f"{add['sb3_us']:.2f} µs", f"{add['next_action_us']:.2f} µs"
    label = "next-action buffer, against SB3's `ReplayBuffer`"
    out.append(_row("replay buffer `add()`, one CartPole-v1 row", label, base, ours, add["ratio"], "learn_ratio.json"))
    step = _load(results, "train_step.json")["train_step"]
    for net, label in (("64x64", "[64, 64]"), ("256x256", "[256, 256]")):
        base = f"{step[net]['sb3_dqn']['us_per_step']:.0f} µs"
        for name, variant in (("tedqn_k6", "TEDQN (K = 6), eager"), ("tedqn_k6_compiled", "TEDQN (K = 6), compiled")):
            v = step[net][name]
            out.append(_row(f"one gradient step, {label}, batch 64", variant, base, f"{v['us_per_step']:.0f} µs",
                            v["ratio_to_sb3_dqn"], "train_step.json"))  # fmt: skip
    for source in ZOO_SOURCES:
        for env_id, run in _load(results, source)["runs"].items():
            variants = run["variants"]
            base = _seconds(variants["sb3_dqn"]["wall_s"])
            for name, v in variants.items():
                if name == "sb3_dqn":
                    continue
                out.append(_row(f"{env_id}, package entry, full budget ({run['timesteps']:,} steps)", _variant_label(name),
                                base, _seconds(v["wall_s"]), v["ratio_to_sb3_dqn"], source))  # fmt: skip
    return out


#: whole runs at the entries' full budgets, newest first
ZOO_SOURCES = ("zoo_runs_cartpole.json", "zoo_runs_acrobot.json", "zoo_runs_lunarlander_mountaincar.json")
SOURCES = ("learn_ratio.json", "train_step.json", *ZOO_SOURCES)


def _seconds(wall: float) -> str:
    return f"{wall:.1f} s" if wall < 100 else f"{wall:.0f} s"


def _variant_label(name: str) -> str:
    """``dqn``, ``tedqn_k3``, ``tedqn_k6_compiled`` -> the table's words."""
    if name == "dqn":
        return "`sb3_tedqn.DQN` (K = 1)"
    k = name.split("_")[1].removeprefix("k")
    return f"TEDQN (K = {k}), " + ("compiled" if name.endswith("_compiled") else "eager")


def provenance(results: Path = RESULTS) -> list[str]:
    """One line per output: the code it measured (where it recorded it) and the machine."""
    lines = []
    for source in SOURCES:
        data = _load(results, source)
        code = data.get("code") or {}
        commit = f"commit {code['commit'][:7]}" if code.get("commit") else "no commit recorded"
        where = data["machine"].get("cpu") or data["machine"].get("platform", "")
        lines.append(f"- `{source}`: {commit}; {where}, torch {data['machine'].get('torch', 'not recorded')}")
    return lines


def render(results: Path = RESULTS) -> str:
    header = [
        "| setting | what | SB3's DQN | this package | ratio | output (`benchmarks/results/`) |",
        "|---|---|---|---|---|---|",
    ]
    return "\n".join([*header, *rows(results), "", "Outputs:", "", *provenance(results)])


_BLOCK = re.compile(re.escape(START) + r"\n(.*?)" + re.escape(END), flags=re.S)


def page_table(page: Path = PAGE) -> str:
    """The table between the page's markers."""
    match = _BLOCK.search(page.read_text())
    if match is None:
        raise ValueError(f"{page} has no {START} ... {END} block")
    return match.group(1).rstrip("\n")


def write(table: str, page: Path = PAGE) -> None:
    """Put ``table`` between the page's markers."""
    page_table(page)  # the markers are there
    page.write_text(_BLOCK.sub(lambda _: f"{START}\n{table}\n{END}", page.read_text(), count=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help=f"replace the table in {PAGE.relative_to(ROOT)}")
    args = parser.parse_args()
    table = render()
    if args.write:
        write(table)
    print(table)


if __name__ == "__main__":
    main()
