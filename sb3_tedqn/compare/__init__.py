"""Like-for-like comparison grids (local processes or Ray) and their report."""

from sb3_tedqn.compare.grid import GridSpec, RunSpec, run_grid

__all__ = ["GridSpec", "RunSpec", "run_grid"]
