"""
SB3's own DQN tests, with every sb3_tedqn class in place of ``stable_baselines3.DQN`` (tests/sb3/run_sb3_tests.py;
the exclusions and their reasons are in tests/sb3/plugin.py). SB3's test files come from its source
distribution on the package index, for the installed SB3 version.

``make test`` runs them for ``DQN`` (the drop-in); ``TEDQN``'s (the ensemble, the blend and the next-action buffer,
every path the other classes take) is marked ``ci``: CI runs it after ``make test`` (``make test-ci``), which keeps
``make test`` under ten minutes on the slowest machine seen. The thin subclasses that only set other arguments of
the same class (DDQN, DSN, EDQN, ADQN) are marked slow and run in ``make test-all`` (about a minute each on a
2-core machine).
"""

import pytest

from tests.sb3.run_sb3_tests import CLASSES, run_class, sb3_tests


IN_MAKE_TEST, IN_CI = ("DQN",), ("TEDQN",)


def _marks(name: str) -> tuple:
    return () if name in IN_MAKE_TEST else (pytest.mark.ci,) if name in IN_CI else (pytest.mark.slow,)


@pytest.mark.parametrize("name", [pytest.param(name, marks=_marks(name)) for name in CLASSES])
def test_sb3_dqn_tests_pass(name):
    """One pytest process per class (each with one torch thread); ``make test``'s workers run them side by side."""
    result = run_class(name, sb3_tests())
    lines = result.stdout.strip().splitlines()
    assert result.returncode == 0, "\n".join(lines[-60:]) + result.stderr[-3000:]
    assert " passed" in lines[-1] and " failed" not in lines[-1], lines[-1]
