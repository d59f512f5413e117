"""
The off-tune study's rule (docs/off-tune.md, "The rule (written first)"), applied to its committed reports: for
each of the page's three pairs, whether (a), (b) and (c) hold and what the guide may say.

    python -m benchmarks.off_tune_rule docs/results     # after `python -m benchmarks.off_tune --report docs/results`

It reads the aggregate (``docs/results/off-tune/sensitivity.json``) and each task's ``sensitivity.json`` and
``sides.json``, and writes ``docs/results/off-tune/decision.md`` (and ``decision.json``):

- (a) over every (task, configuration) cell, P(A > B) on the final score has its 95% interval wholly above 0.5;
- (b) no task's P(A > B) over its own configurations has an interval wholly below 0.5;
- (c) on every task, A works on at least as many configurations as B.

All three: the guide may say that A keeps B working off its tuned values. (b) fails: it says where A lost (the
task, the side, the configurations). (b) holds and (a) fails: A is as safe as B off the tuned values, not safer.
The page does not word the case where (a) and (b) hold and (c) fails; the decision then withholds the claim and
names the tasks where A works on fewer configurations.
"""

import argparse
import json
from pathlib import Path
from typing import Any

from benchmarks.off_tune import NAMES, PAIRS, TASKS
from benchmarks.off_tune_tables import above, below, p_text


def apply_rule(aggregate: dict[str, Any], grids: dict[str, dict[str, Any]], sides: dict[str, dict[str, Any]],
               a: str, b: str) -> dict[str, Any]:  # fmt: skip
    """The rule for the pair (a, b): ``aggregate`` is the aggregate report's json, ``grids`` and ``sides`` each
    task's (env -> json). Returns (a), (b), (c), where each failed, and the wording the page gives."""
    key = f"{a} > {b}"
    over = aggregate["over_cells"][key]["finals"]
    lost = []
    for task in aggregate["tasks"]:
        if not below(task["p"][key]):
            continue
        env = task["env"]
        cells = grids[env]["per_cell"][key]
        lost.append({
            "env": env, "p": task["p"][key],
            "sides": [name for name, side in sides[env].items() if below(side[key]["finals"])],
            "configs": [config for config, p in cells.items() if below(p["finals"])],
        })  # fmt: skip
    fewer = [{"env": t["env"], a: t["works"][a], b: t["works"][b], "configs": t["configs"]}
             for t in aggregate["tasks"] if t["works"][a] < t["works"][b]]  # fmt: skip
    holds = {"a": above(over), "b": not lost, "c": not fewer}
    name_a, name_b = NAMES.get(a, a), NAMES.get(b, b)
    if all(holds.values()):
        says = f"{name_a} keeps {name_b} working off its tuned values"
    elif lost:
        says = f"{name_a} lost to {name_b} off the tuned values on " + "; ".join(
            f"{t['env']} ({', '.join(t['sides']) or 'no one side'} side; "
            f"configurations {', '.join(t['configs']) or 'none alone'})" for t in lost)  # fmt: skip
    elif not holds["c"]:
        where = ", ".join(t["env"] for t in fewer)
        says = f"no claim: (c) fails, {name_a} works on fewer configurations than {name_b} on {where}"
        says += " (a case the page's rule does not word)"
    else:
        says = f"{name_a} is as safe as {name_b} off the tuned values, not safer"
    return {"pair": key, "over_cells": over, "holds": holds, "lost": lost, "fewer": fewer, "says": says}


def decide(results: Path) -> list[dict[str, Any]]:
    """The rule for each of the page's pairs, from the committed reports under ``results``."""
    aggregate = json.loads((results / "off-tune" / "sensitivity.json").read_text())
    envs = [task["env"] for task in aggregate["tasks"]]
    names = {task.env: task.name for task in TASKS.values()}
    missing = sorted(set(names) - set(envs))
    if missing:
        raise ValueError(f"the aggregate lacks {', '.join(missing)}: the rule waits for every task")
    grids = {env: json.loads((results / names[env] / "sensitivity.json").read_text()) for env in envs}
    sides = {env: json.loads((results / names[env] / "sides.json").read_text()) for env in envs}
    return [apply_rule(aggregate, grids, sides, a, b) for a, b in PAIRS]


def write(decisions: list[dict[str, Any]], out: Path) -> str:
    lines = ["# The off-tune study's rule, applied", "",
             "(a) over every cell, P(A > B) on the final score wholly above 0.5; (b) no task's P wholly below 0.5; "
             "(c) on every task, A works on at least as many configurations as B.", "",
             "| pair | P over every cell, final | (a) | (b) | (c) | the guide may say |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for d in decisions:
        a, b = d["pair"].split(" > ")
        marks = " | ".join("holds" if d["holds"][k] else "fails" for k in "abc")
        lines.append(f"| {NAMES.get(a, a)} > {NAMES.get(b, b)} | {p_text(d['over_cells'])} | {marks} | {d['says']} |")
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "decision.md").write_text(text)
    (out / "decision.json").write_text(json.dumps(decisions, indent=1))
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("results", type=Path, help="the committed grids (docs/results)")
    args = parser.parse_args()
    print(write(decide(args.results), args.results / "off-tune"))


if __name__ == "__main__":
    main()
