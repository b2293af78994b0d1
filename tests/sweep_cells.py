"""Cell functions of tests/test_sweep.py, run on Ray workers.

This module imports neither vpf_gym nor the test module: whatever registers the env
ids on a worker is the sweep's doing, not an import of this file.
"""

from __future__ import annotations

import os
import signal
import time


def where(x: int) -> dict:
    """The worker's pid, whether the env id is registered there, and one env step."""
    import gymnasium as gym

    registered = "VisualPathFollow-v1" in gym.registry
    env = gym.make("VisualPathFollow-v1", obs_type="state")
    obs, _ = env.reset(seed=x)
    env.close()
    return {"x": x, "pid": os.getpid(), "registered": registered, "obs_len": len(obs)}


def square(x: int) -> int:
    return x * x


def fail_on(x: int, bad: int) -> int:
    """``x * x``, or ``ValueError`` for ``x == bad``."""
    if x == bad:
        raise ValueError(f"cell {x} is broken")
    return x * x


def wait_for_line(results_file: str, count: int, timeout: float = 120.0) -> int:
    """Block until ``results_file`` has ``count`` lines (a file, not a sleep, is the
    signal); return the lines seen. Raises ``TimeoutError`` past ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if os.path.exists(results_file):
            with open(results_file, encoding="utf-8") as f:
                lines = sum(1 for _ in f)
            if lines >= count:
                return lines
        time.sleep(0.02)  # polling the file; the file is what synchronises
    raise RuntimeError(f"{results_file} never reached {count} lines")


def counted(x: int, folder: str) -> int:
    """``x * x``, appending one line to ``folder/runs_<x>`` per execution."""
    with open(os.path.join(folder, f"runs_{x}"), "a", encoding="utf-8") as f:
        f.write("ran\n")
    return x * x


def after_first(x: int, results_file: str) -> int:
    """Cell 1 returns the number of lines of the results file once the other cell's
    line is there: that line was written while this cell still ran."""
    if x == 1:
        return wait_for_line(results_file, 1)
    return 0


def die_once(x: int, folder: str, results_file: str) -> dict:
    """Cell ``x == 0`` kills its own worker process on its first attempt (a marker file
    says which attempt this is), after another cell has finished and been saved; the
    retry returns. Every other cell returns at once."""
    marker = os.path.join(folder, f"killed_{x}")
    if x == 0 and not os.path.exists(marker):
        wait_for_line(results_file, 1)  # in the middle of the sweep: a cell is saved
        with open(marker, "w", encoding="utf-8") as f:
            f.write(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return {"x": x, "pid": os.getpid()}


def always_die(x: int) -> int:
    """Kill the worker on every attempt."""
    os.kill(os.getpid(), signal.SIGKILL)
    return x
