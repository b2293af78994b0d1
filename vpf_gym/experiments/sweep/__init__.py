"""Sweeps: benchmark cells as Ray tasks (or local processes), saved as they finish.

:func:`run_cells` runs any module-level cell function over a list of cells
(:mod:`vpf_gym.experiments.sweep.runner`, Ray backend in
:mod:`vpf_gym.experiments.sweep.ray_backend`);
:mod:`vpf_gym.experiments.sweep.grid` is the grid of agents, paths, speeds, seeds, platforms and
observation types behind ``vpf-gym sweep``.
"""

from vpf_gym.experiments.sweep.runner import (
    BACKENDS,
    CellFailure,
    SweepError,
    cell_key,
    default_workers,
    ray_available,
    read_results,
    run_cells,
    write_runs_csv,
)

__all__ = [
    "BACKENDS",
    "CellFailure",
    "SweepError",
    "cell_key",
    "default_workers",
    "ray_available",
    "read_results",
    "run_cells",
    "write_runs_csv",
]
