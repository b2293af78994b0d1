"""Run independent benchmark cells on a Ray cluster or local processes, in cell order.

A *cell* is one seeded episode description (a small picklable tuple); the function
that runs it is a module-level function, so worker processes can import it. Results
come back in the order of the cells whatever the backend and the number of workers,
so a sweep gives the same numbers on 1 or N cores.

Backends: ``ray`` (one Ray task per cell: a local Ray started in this process, or a
cluster with ``address=``; a task whose worker process died is retried by Ray),
``process`` (a local process pool), ``serial`` (this process). ``auto`` picks Ray when
it is installed and there are workers > 1, else the process pool (with a one-line note).

With a ``results_file`` each finished cell is appended at once as one JSON line
(``{"key", "status", "result" | "error", "seconds"}``), so a crash or Ctrl-C loses no
finished cell, and ``resume=True`` takes the cells already there (key: a stable JSON of
the function and the cell's arguments, :func:`cell_key`) instead of running them again.
A cell that keeps failing becomes a :class:`CellFailure` with its error; it does not
stop the other cells.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import logging
import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

import numpy as np

from vpf_gym.experiments.sweep.cell import TRANSIENT, Outcome, call_cell

T = TypeVar("T")
log = logging.getLogger(__name__)

BACKENDS = ("auto", "ray", "process", "serial")


@dataclasses.dataclass(frozen=True)
class CellFailure:
    """A cell that kept failing: its position, its key (:func:`cell_key`) and the last
    error (``Type: message`` and, for an exception of the cell, its traceback)."""

    index: int
    key: str
    error: str


class SweepError(RuntimeError):
    """Raised after a sweep (all other cells finished and saved) when cells failed."""

    def __init__(self, failures: Sequence[CellFailure], results_file: str | None = None):
        self.failures = list(failures)
        first = self.failures[0].error.strip().splitlines()
        where = (
            f" (all cells in {results_file}; --resume reruns only these)" if results_file else ""
        )
        super().__init__(
            f"{len(self.failures)} cell(s) failed{where}; first: {self.failures[0].key}: "
            f"{first[-1] if first else '?'}"
        )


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


def ray_available() -> bool:
    """Whether Ray is installed (``pip install -e ".[dist]"``)."""
    return importlib.util.find_spec("ray") is not None


def _plain(value: Any) -> Any:
    """``value`` as JSON types: dataclasses (``as_dict()`` if they have one) as dicts,
    tuples as lists, NumPy scalars and arrays as numbers and lists."""
    if hasattr(value, "as_dict") and callable(value.as_dict):
        return _plain(value.as_dict())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as JSON")


def cell_key(fn: Callable[..., Any], cell: Sequence[Any]) -> str:
    """The stable JSON of ``fn``'s name and the cell's arguments (sorted keys, no
    spaces): the same cell gives the same key in every process and session."""
    name = f"{fn.__module__}.{fn.__qualname__}"
    return json.dumps(
        {"fn": name, "args": _plain(list(cell))}, sort_keys=True, separators=(",", ":")
    )


def read_results(filename: str) -> dict[str, dict[str, Any]]:
    """The last record of each key in a JSON-lines results file ({} if there is none).
    A torn last line (the writer was killed mid-line) is ignored."""
    records: dict[str, dict[str, Any]] = {}
    if not os.path.exists(filename):
        return records
    with open(filename, encoding="utf-8") as f:
        for line in f:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            records[record["key"]] = record
    return records


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def _serial(
    fn: Callable[..., Any], items: Sequence[tuple[int, Any]], retries: int
) -> Iterator[Outcome]:
    for i, cell in items:
        for attempt in range(retries + 1):
            try:
                status, value, seconds = call_cell(fn, cell)
                break
            except TRANSIENT as exc:
                status, value, seconds = "failed", _error_text(exc), math.nan
                log.warning("cell %d: %s (attempt %d)", i, value, attempt + 1)
        yield i, status, value, seconds


def _processes(
    fn: Callable[..., Any], items: Sequence[tuple[int, Any]], workers: int, retries: int
) -> Iterator[Outcome]:
    cells = dict(items)
    attempts = dict.fromkeys(cells, 0)
    with ProcessPoolExecutor(max_workers=min(workers, len(items))) as pool:
        futures: dict[Future[Any], int] = {pool.submit(call_cell, fn, c): i for i, c in items}
        while futures:
            for future in as_completed(list(futures)):
                i = futures.pop(future)
                try:
                    status, value, seconds = future.result()
                except TRANSIENT as exc:
                    attempts[i] += 1
                    if attempts[i] <= retries:
                        futures[pool.submit(call_cell, fn, cells[i])] = i
                        break  # wait on the new set of futures
                    status, value, seconds = "failed", _error_text(exc), math.nan
                except Exception as exc:  # a worker process died (BrokenProcessPool)
                    status, value, seconds = "failed", _error_text(exc), math.nan
                yield i, status, value, seconds


def _choose(backend: str, workers: int, cells: int, address: str | None) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "ray" or (backend == "auto" and address):
        if not ray_available():
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'the Ray backend needs Ray: pip install -e ".[dist]" (or pip install ray)'
            )
        return "ray"
    if backend != "auto":
        return "serial" if backend == "process" and (workers == 1 or cells <= 1) else backend
    if workers == 1 or cells <= 1:
        return "serial"
    if ray_available():
        return "ray"
    log.warning(
        'Ray is not installed (pip install -e ".[dist]"): %d cells on a local process pool', cells
    )
    return "process"


class _Appender:
    """Appends one JSON line per finished cell and flushes it to disk at once."""

    def __init__(self, filename: str | None, resume: bool):
        self.file = None
        if filename:
            os.makedirs(os.path.dirname(os.path.abspath(filename)), exist_ok=True)
            self.file = open(filename, "a" if resume else "w", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        if self.file is None:
            return
        self.file.write(json.dumps(_plain(record), separators=(",", ":")) + "\n")
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        if self.file is not None:
            self.file.close()


def run_cells(
    fn: Callable[..., T],
    cells: Sequence[tuple[Any, ...]],
    workers: int | None = None,
    desc: str = "cells",
    *,
    backend: str = "auto",
    address: str | None = None,
    max_retries: int = 2,
    results_file: str | None = None,
    resume: bool = False,
    on_error: str = "raise",
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``[fn(*cell) for cell in cells]`` on ``workers`` workers, with a progress bar.

    ``backend``: ``auto`` (Ray if installed and ``workers > 1`` or ``address`` is given,
    else a process pool, or this process for one worker), ``ray``, ``process`` or
    ``serial``. Ray runs locally with ``num_cpus=workers`` (started here and shut down
    after, unless Ray was already initialised) or joins the cluster at ``address``
    (``"auto"`` or ``"ray://host:10001"``; every node needs ``vpf_gym`` installed).
    ``max_retries``: reruns of a cell whose worker died or that raised one of
    :data:`TRANSIENT`. ``results_file``: a JSON-lines file that gets each cell as it
    finishes (rewritten unless ``resume``); ``resume=True`` reuses its finished cells
    (their results as read back from JSON) and reruns the failed and missing ones.

    A cell that keeps failing is a :class:`CellFailure` in the returned list; with
    ``on_error="raise"`` (the default) every other cell still runs and is saved, then
    :class:`SweepError` is raised; ``on_error="record"`` returns the list.

    ``on_result(index, result)`` is called in this process for each cell whose result is
    in: the resumed ones first, then each finished one as it finishes (not in cell
    order with workers), e.g. to write a figure once its cells are done while the others
    still run. Failed cells are not passed to it.
    """
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if max_retries < 0:
        raise ValueError(f"max_retries must be >= 0, got {max_retries}")
    if on_error not in ("raise", "record"):
        raise ValueError(f"on_error must be 'raise' or 'record', got {on_error!r}")
    if resume and not results_file:
        raise ValueError("resume=True needs a results_file")
    keys = [cell_key(fn, cell) for cell in cells]
    saved = read_results(results_file) if resume and results_file else {}
    results: list[Any] = [None] * len(cells)
    todo = []
    for i, key in enumerate(keys):
        if saved.get(key, {}).get("status") == "ok":
            results[i] = saved[key]["result"]
            if on_result is not None:
                on_result(i, results[i])
        else:
            todo.append((i, cells[i]))
    chosen = _choose(backend, workers, len(todo), address)
    if len(todo) < len(cells):
        log.info(
            "resume: %d of %d cells already in %s", len(cells) - len(todo), len(cells), results_file
        )
    bar = _bar(len(cells), desc, initial=len(cells) - len(todo))
    out = _Appender(results_file, resume)
    try:
        if not todo:
            outcomes: Iterator[Outcome] = iter(())
        elif chosen == "ray":
            from vpf_gym.experiments.sweep.ray_backend import run_on_ray

            outcomes = run_on_ray(fn, todo, workers, address, max_retries)
        elif chosen == "process":
            outcomes = _processes(fn, todo, workers, max_retries)
        else:
            outcomes = _serial(fn, todo, max_retries)
        for i, status, value, seconds in outcomes:
            record: dict[str, Any] = {"key": keys[i], "status": status, "seconds": seconds}
            if status == "ok":
                results[i] = value
                record["result"] = value
            else:
                results[i] = CellFailure(i, keys[i], value)
                record["error"] = value
            out.write(record)
            bar.update(1)
            if on_result is not None and status == "ok":
                on_result(i, value)
    finally:
        bar.close()
        out.close()
    failures = [r for r in results if isinstance(r, CellFailure)]
    if failures and on_error == "raise":
        raise SweepError(failures, results_file)
    return results


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, desc: str, initial: int = 0) -> Any:
    """A tqdm progress bar (stderr) when tqdm is installed, else nothing."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=desc, leave=False, initial=initial)
