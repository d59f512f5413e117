"""
SB3's own DQN tests, with every sb3_tedqn class in place of ``stable_baselines3.DQN`` (tests/sb3/run_sb3_tests.py;
the exclusions and their reasons are in tests/sb3/plugin.py). SB3's test files come from its source
distribution on the package index, for the installed SB3 version.
"""

from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.sb3.run_sb3_tests import CLASSES, run_class, sb3_tests


@pytest.fixture(scope="module")
def sb3_runs():
    """One pytest process per class, two at a time (each with one torch thread), started on first use."""
    source = sb3_tests()
    with ThreadPoolExecutor(max_workers=2) as pool:
        yield {name: pool.submit(run_class, name, source) for name in CLASSES}


@pytest.mark.parametrize("name", CLASSES)
def test_sb3_dqn_tests_pass(sb3_runs, name):
    result = sb3_runs[name].result()
    lines = result.stdout.strip().splitlines()
    assert result.returncode == 0, "\n".join(lines[-60:]) + result.stderr[-3000:]
    assert " passed" in lines[-1] and " failed" not in lines[-1], lines[-1]
