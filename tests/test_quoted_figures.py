"""
Every result figure quoted in the README and the docs comes from the committed grid files.

A quoted interval (``0.85 [0.72, 0.96]``: a probability of improvement or an IQM with its 95% interval) or a
``mean ± std`` must be found among the figures that the committed reports hold: ``report.md/json`` of each
grid, its sweep reports, the aggregates over grids (``aggregate.md/json``), and ``report_first<N>.md/json``
where the pages quote how a grid read on its first seeds (``sb3-tedqn report <grid> --first-seeds N``). The
paper's own Table 1 figures are the only others allowed, and they are listed here from the paper. A figure
typed by hand that no committed file gives (a stale 5-seed figure left after a grid grew, a typo) fails the
test. The recommendation page's adopt-blind tables are also checked cell by cell against the pairs of the grid
they name (a figure in the wrong row fails there).
"""

import json
import re
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*/*.md"))]

NUMBER = r"−?-?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?"
DECIMAL = r"−?-?\d+\.\d+"
INTERVAL = re.compile(rf"(?<![\d.,]){DECIMAL} \[{DECIMAL}, {DECIMAL}\]")  # a point estimate and its 95% interval
MEAN_STD = re.compile(rf"(?<![\d.,]){NUMBER} ± {NUMBER}")

#: Chen et al. (2018), Table 1 (best policy, mean ± std): quoted beside this package's results, not produced by it
PAPER_TABLE_1 = {
    "264.9 ± 21.7", "167.1 ± 61.6", "278.2 ± 31.8", "299.1 ± 1.3", "300 ± 0",
    "-148.2 ± 17.4", "-137.7 ± 53.9", "-144.2 ± 16.8", "-115.6 ± 21.4", "-108.4 ± 11.9",
    "159.3 ± 16.7", "153.9 ± 25.2", "135.8 ± 11.8", "186.9 ± 19.1", "204.4 ± 13.5",
}  # fmt: skip


def normal(text: str) -> str:
    """The minus sign as ASCII, thousands commas dropped (the interval's ", " stays)."""
    return re.sub(r"(?<=\d),(?=\d{3})", "", text.replace("−", "-"))


def _intervals_of(obj: object, into: set[str]) -> None:
    if isinstance(obj, dict):
        if "point" in obj and "ci95" in obj:
            point, (low, high) = obj["point"], obj["ci95"]
            for digits in (1, 2):
                into.add(normal(f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"))
        if "mean" in obj and "std" in obj:
            for digits in (0, 1, 2, 3):
                into.add(normal(f"{obj['mean']:.{digits}f} ± {obj['std']:.{digits}f}"))
        for value in obj.values():
            _intervals_of(value, into)
    elif isinstance(obj, list):
        for value in obj:
            _intervals_of(value, into)


def figures_in(text: str) -> list[str]:
    # a thousands comma reads as part of the number ("48,000 ± 7,483"), the interval's comma does not
    return [normal(m) for m in [*INTERVAL.findall(text), *MEAN_STD.findall(text)]]


@pytest.fixture(scope="module")
def known() -> set[str]:
    figures: set[str] = set()
    reports = {p.parent for name in ("grid.json", "aggregate.json") for p in RESULTS.glob(f"*/{name}")}
    for grid in sorted(reports):  # each grid's reports, and the aggregates over grids (report --aggregate)
        for path in [*grid.glob("*.md"), *grid.glob("*.json")]:
            text = path.read_text()
            figures.update(figures_in(text))
            if path.suffix == ".json":
                _intervals_of(json.loads(text), figures)
    return figures


def test_figures_are_extracted():
    """Control: the patterns read the forms the pages use, thousands commas included."""
    text = "P 0.85 [0.72, 0.96], IQM −185.7 [−200.0, −151.2], 48,000 ± 7,483 and −80.2 ± 13.1; list [1, 2]"
    assert figures_in(text) == ["0.85 [0.72, 0.96]", "-185.7 [-200.0, -151.2]", "48000 ± 7483", "-80.2 ± 13.1"]


def test_every_quoted_figure_comes_from_a_committed_report(known):
    assert len(known) > 500  # the committed reports were read
    assert "0.09 [0.00, 0.25]" in known  # P(TEDQN > DQN) on MountainCar-v0, 10 seeds (report.json)
    stale = []
    for page in PAGES:
        for number, line in enumerate(page.read_text().splitlines(), 1):
            for figure in figures_in(line):
                if figure not in known and figure not in {normal(f) for f in PAPER_TABLE_1}:
                    stale.append(f"{page.relative_to(ROOT)}:{number}: {figure}")
    assert not stale, "figures that no committed report gives:\n" + "\n".join(stale)


def test_a_changed_figure_is_caught(known):
    """Control: a figure one digit off the committed one is not accepted."""
    assert "0.09 [0.00, 0.25]" in known and "0.10 [0.00, 0.25]" not in known


def selection_reading(page: str) -> dict[str, tuple[str, ...]]:
    """The adopt-blind selection's reading table: candidate -> (smallest final P, where, smallest area P, mean)."""
    rows = re.findall(r"^\| `([^`]+)` \| \**([0-9.]+)\** \(([^)]+)\) \| ([0-9.]+) \| ([0-9.]+) \|$", page, re.M)
    return {c: (final, where, area, mean) for c, final, where, area, mean in rows}


def test_the_selection_reading_follows_from_the_five_grids():
    prefix = "target_update_interval=10"
    grids = {
        "CartPole-v1": "CartPole-v1-adopt",
        "MountainCar-v0": "MountainCar-v0-adopt",
        "Acrobot-v1 at period 10": "Acrobot-v1-adopt-p10",
        "LunarLander-v3": "LunarLander-v3-adopt",
        "Acrobot-v1": "Acrobot-v1-adopt",
    }
    table = selection_reading((ROOT / "docs" / "recommendation.md").read_text())
    assert len(table) == 3
    for candidate, quoted in table.items():
        final, area = {}, []
        for setting, grid in grids.items():
            a, b = (candidate, "dqn")
            if grid.endswith("p10"):
                algo, _, options = candidate.partition("@")
                a, b = f"{algo}@{prefix},{options}", f"dqn@{prefix}"
            pairs = json.loads((RESULTS / grid / "pairs.json").read_text())["pairs"]
            (pair,) = [p for p in pairs if (p["a"], p["b"]) == (a, b)]
            final[setting] = pair["point"]
            area.append(pair["area_point"])
        where = min(final, key=final.get)
        mean = sum(final.values()) / len(final)
        assert quoted == (f"{final[where]:.2f}", where, f"{min(area):.2f}", f"{mean:.2f}"), candidate


def confirmation_tables(page: str) -> dict[str, list[list[str]]]:
    """The adopt-blind confirmation's tables: grid folder -> the rows (cells) of the table after its paragraph."""
    tables = {}
    for block in re.split(r"\n(?=\*\*Confirmation, )", page)[1:]:
        grid = re.search(r"`docs/results/([^`]+)`", block)
        lines = [line for line in block.split("\n\n| ", 1)[1].split("\n\n", 1)[0].splitlines() if "---|" not in line]
        tables[grid.group(1)] = [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines]
    return tables


def check_confirmation_table(grid: str, rows: list[list[str]]) -> None:
    """Each arm's P(arm > DQN) on the final score and on the area, and its final score, as the grid's pairs.json
    gives them; DQN's own final score from the pairs where it is the second arm."""
    dqn = json.loads((RESULTS / grid / "grid.json").read_text())["algos"][0]
    prefix = dqn.partition("@")[2]
    pairs = json.loads((RESULTS / grid / "pairs.json").read_text())["pairs"]
    header, *arms = rows
    final, area, score = (header.index(name) for name in ("P(arm > DQN), final", "P(arm > DQN), area", "final score"))
    assert len(arms) == 3 and arms[0][0] == "DQN", grid

    def quoted(interval: dict, point: str, ci: str) -> str:
        return f"{interval[point]:.2f} [{interval[ci][0]:.2f}, {interval[ci][1]:.2f}]"

    for arm in arms:
        if arm[0] == "DQN":
            (stats,) = {(p["final_b"]["mean"], p["final_b"]["std"]) for p in pairs if p["b"] == dqn}
            assert arm[score] == f"{stats[0]:.1f} ± {stats[1]:.1f}" and arm[final] == arm[area] == "—", grid
            continue
        algo, _, options = arm[0].strip("`").partition("@")
        label = f"{algo}@{prefix},{options}" if prefix else f"{algo}@{options}"
        (pair,) = [p for p in pairs if (p["a"], p["b"]) == (label, dqn)]
        assert pair["seeds_a"] == pair["seeds_b"] == 10, (grid, arm[0])  # a table is written once its grid is complete
        assert arm[final] == quoted(pair, "point", "ci95"), (grid, arm[0])
        assert arm[area] == quoted(pair, "area_point", "area_ci95"), (grid, arm[0])
        assert arm[score] == f"{pair['final_a']['mean']:.1f} ± {pair['final_a']['std']:.1f}", (grid, arm[0])


def test_the_confirmation_tables_follow_from_their_grids():
    page = (ROOT / "docs" / "recommendation.md").read_text()
    tables = confirmation_tables(page)
    assert set(tables) == set(CONFIRMATION.values())  # one table for each of the five settings
    assert set(tables) <= {p.parent.name for p in RESULTS.glob("*-adopt*confirm/pairs.json")}  # each one rendered
    for grid, rows in tables.items():
        check_confirmation_table(grid, rows)
    # control: the labels of the winner's and DQN + LayerNorm's rows swapped on CartPole-v1 fail
    header, dqn, winner, layer_norm = tables["CartPole-v1-adopt-confirm"]
    swapped = [header, dqn, [layer_norm[0], *winner[1:]], [winner[0], *layer_norm[1:]]]
    with pytest.raises(AssertionError):
        check_confirmation_table("CartPole-v1-adopt-confirm", swapped)


CONFIRMATION = {
    "CartPole-v1": "CartPole-v1-adopt-confirm",
    "Acrobot-v1 at period 10": "Acrobot-v1-adopt-p10-confirm",
    "MountainCar-v0": "MountainCar-v0-adopt-confirm",
    "LunarLander-v3": "LunarLander-v3-adopt-confirm",
    "Acrobot-v1": "Acrobot-v1-adopt-confirm",
}


def confirmation_intervals(arm: int) -> dict[str, tuple[float, float]]:
    """The 95% interval of P(arm > DQN), final score, on each confirmation setting; ``arm`` indexes grid.json's
    algos (0 is DQN): 1 is DQN + LayerNorm, 2 the selected design. Every grid must be complete."""
    intervals = {}
    for setting, grid in CONFIRMATION.items():
        dqn, *arms = json.loads((RESULTS / grid / "grid.json").read_text())["algos"]
        pairs = json.loads((RESULTS / grid / "pairs.json").read_text())["pairs"]
        (pair,) = [p for p in pairs if (p["a"], p["b"]) == (arms[arm - 1], dqn)]
        assert pair["seeds_a"] == pair["seeds_b"] == 10, (grid, arms[arm - 1])
        intervals[setting] = tuple(pair["ci95"])
    return intervals


def adopt_blind_decision(winner: dict, layer_norm: dict) -> tuple[bool, bool]:
    """The page's rule: the winner passes if (a) no interval lies wholly below 0.5 and (b) those of CartPole-v1 and
    Acrobot-v1 at period 10 lie wholly above it; DQN + LayerNorm is advised if no interval lies wholly below 0.5."""
    no_loss = all(high >= 0.5 for _, high in winner.values())
    wins = all(winner[setting][0] > 0.5 for setting in ("CartPole-v1", "Acrobot-v1 at period 10"))
    return no_loss and wins, all(high >= 0.5 for _, high in layer_norm.values())


def test_the_adopt_blind_decision_follows_from_the_confirmation():
    page = (ROOT / "docs" / "recommendation.md").read_text()
    winner, layer_norm = confirmation_intervals(2), confirmation_intervals(1)
    passes, layer_norm_advised = adopt_blind_decision(winner, layer_norm)
    (stated,) = re.findall(r"\*\*Decision, the selected design: (passes|does not pass)\.\*\*", page)
    (stated_layer_norm,) = re.findall(r"\*\*Decision, DQN \+ LayerNorm: (no supported loss|a supported loss)\.\*\*", page)
    assert stated == ("passes" if passes else "does not pass")
    assert stated_layer_norm == ("no supported loss" if layer_norm_advised else "a supported loss")
    # the product follows: the recommended entries exist only for a design that passed
    assert ("recommended/CartPole-v1:" in (ROOT / "hyperparams" / "tedqn.yml").read_text()) == passes
    # controls: one interval wholly below 0.5, or a supported win missing where DQN is unstable, fails the rule
    assert adopt_blind_decision({**winner, "LunarLander-v3": (0.1, 0.49)}, layer_norm) == (False, layer_norm_advised)
    assert not adopt_blind_decision({**winner, "CartPole-v1": (0.5, 0.9)}, layer_norm)[0]
    assert not adopt_blind_decision(winner, {**layer_norm, "MountainCar-v0": (0.0, 0.3)})[1]
