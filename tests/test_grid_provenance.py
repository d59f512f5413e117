"""
Every committed grid names the code behind its runs: its ``report.md`` carries a ``Code:`` line whose counts are
those of the runs' ``status.json`` files, and its ``grid.json`` lists the same codes. A report rendered before
runs were added or replaced (or before the recording of code versions) fails here.
"""

import json
import re
from collections import Counter
from pathlib import Path

import pytest


RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
GRIDS = sorted(p.parent for p in RESULTS.glob("*/report.md"))


def run_codes(grid: Path) -> Counter:
    """How many finished runs each code trained: ``"<commit[:12]>"`` or ``"unrecorded"``, from status.json."""
    counts: Counter = Counter()
    for status_file in grid.glob("runs/*/seed*/status.json"):
        status = json.loads(status_file.read_text())
        if status.get("state") != "done":
            continue
        commit = (status.get("code") or {}).get("commit")
        counts[commit[:12] if commit else "unrecorded"] += 1
    return counts


def code_line_counts(report: str) -> Counter:
    """The ``Code:`` line of a report, read back as the same counts."""
    line = next((ln for ln in report.splitlines() if ln.startswith("Code: ")), None)
    assert line is not None, "the report has no Code: line"
    counts: Counter = Counter()
    for part in re.findall(r"(at [0-9a-f]{12}|unrecorded)[^,]*?\((\d+) runs?\)", line):
        counts[part[0].removeprefix("at ")] += int(part[1])
    return counts


def test_grids_found():
    assert len(GRIDS) >= 10


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: g.name)
def test_report_names_the_code_of_its_runs(grid):
    expected = run_codes(grid)
    assert expected, f"{grid.name}: no finished run"
    assert code_line_counts((grid / "report.md").read_text()) == expected
    listed = json.loads((grid / "grid.json").read_text()).get("code")
    assert listed is not None, f"{grid.name}/grid.json has no code list"
    assert {(c.get("commit") or "")[:12] or "unrecorded" for c in listed} == set(expected)


def test_control_stale_report_fails():
    """A Code line whose counts differ from the runs' files, or a report without one, fails."""
    grid = next(g for g in GRIDS if len(run_codes(g)) >= 2)
    report = (grid / "report.md").read_text()
    assert code_line_counts(report) == run_codes(grid)
    one_more = re.sub(r"\((\d+) runs?\)", lambda m: f"({int(m.group(1)) + 1} runs)", report, count=1)
    assert code_line_counts(one_more) != run_codes(grid)
    with pytest.raises(AssertionError, match="no Code: line"):
        code_line_counts(report.replace("Code: ", "Kode: "))
