"""Run independent benchmark cells on several processes, in a reproducible order.

A *cell* is one seeded episode description (a small picklable tuple); the function
that runs it is a module-level function, so worker processes can import it. Results
come back in the order of the cells whatever the number of workers, so a sweep gives
the same numbers on 1 or N cores.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

T = TypeVar("T")


def write_runs_csv(runs: Sequence[dict[str, Any]], filename: str) -> None:
    """One CSV row per finished cell (columns of the first; a ``trace`` is left out)."""
    keys = [k for k in runs[0] if k != "trace"]
    with open(filename, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(runs)


def default_workers() -> int:
    """The machine's cores (at least 1)."""
    return max(1, os.cpu_count() or 1)


def run_cells(
    fn: Callable[..., T],
    cells: Sequence[tuple[Any, ...]],
    workers: int | None = None,
    desc: str = "cells",
) -> list[T]:
    """``[fn(*cell) for cell in cells]`` on ``workers`` processes, with a progress bar.

    ``workers=1`` runs in this process (no pickling, easiest to debug). A cell that
    raises stops the sweep with its exception (cells that finished are returned only
    when all do).
    """
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    bar = _bar(len(cells), desc)
    results: list[Any] = [None] * len(cells)
    try:
        if workers == 1 or len(cells) <= 1:
            for i, cell in enumerate(cells):
                results[i] = fn(*cell)
                bar.update(1)
            return results
        with ProcessPoolExecutor(max_workers=min(workers, len(cells))) as pool:
            futures = {pool.submit(fn, *cell): i for i, cell in enumerate(cells)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update(1)
        return results
    finally:
        bar.close()


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, desc: str) -> Any:
    """A tqdm progress bar (stderr) when tqdm is installed, else nothing."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=desc, leave=False)
