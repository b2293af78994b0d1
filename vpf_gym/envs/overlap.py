"""How a vector step shares its work between threads once the robots have moved.

A step of the vector env moves the robots, then closes the period (ground truth,
rewards, ends), resets the rows that finished (paths, placement: mostly Python) and
observes the stepped rows (draws their images, runs the vision estimate: compiled code
that releases the GIL). On T > 1 threads a worker observes some of the stepped rows
from the moment they have moved (:meth:`TaskCore.start_observing`) while the main
thread does the rest of the step; the other rows, with the new episodes' first frames,
are then observed on the T - 1 other threads (on 2, the main thread alone: no second
hand-over, whose wake-up costs about 0.1 ms). :class:`StepOverlap` picks the worker's
share so that both end together, from running means of the main thread's time from
the move to the pending observations and of the worker's time per row over the last
steps: the split follows the path (a random path per reset makes resets dear), the
observation type and the machine. Only the split depends on timing: each row's
observation is the same whoever makes it.
"""

from __future__ import annotations

import math

SMOOTHING = 0.2  # [-] weight of the newest timing in the running means
# [s] the least of the main thread's time worth handing work over for: a hand-over
# and the worker's wake-up cost about 0.1 ms
MIN_WORK = 0.3e-3
MIN_TIMED = 4  # [-] the fewest rows whose timing measures the time per row


class StepOverlap:
    """Running means of the main thread's time [s] from a step's move to its pending
    observations and of the worker's time per observed row [s], and the worker's share
    of the stepped rows from them, on ``threads`` (> 1) threads."""

    def __init__(self, threads: int) -> None:
        self.threads = threads
        self.main_time: float | None = None  # [s] the main thread's, after the move
        self.row_time: float | None = None  # [s] one row observed by the worker

    def worker_rows(self, pending: int, total: int) -> int:
        """Rows of the ``pending`` stepped rows for the worker to observe, of the
        ``total`` rows the step observes: all ``pending`` until its time per row is
        known, then W such that it ends with the other T - 1 threads, which start on
        the other total - W rows after the main thread's time t (W r = t + (total - W)
        r / (T - 1)); none if t is under ``MIN_WORK``."""
        if self.main_time is None or self.row_time is None:
            return pending
        if self.main_time < MIN_WORK:
            return 0
        others = self.threads - 1
        rows = (others * self.main_time / self.row_time + total) / self.threads
        return min(pending, int(rows))

    def pending_threads(self, early: int, pending: int) -> int:
        """Threads for the rows left after the worker took ``early`` of the ``pending``
        stepped rows: T - 1 while it observes its share (the sizes balance so), all T
        when it took none, or all ``pending`` (then it may end first)."""
        return self.threads - 1 if 0 < early < pending else self.threads

    def record(self, main_time: float, drawn: int, draw_time: float) -> None:
        """The main thread took ``main_time`` [s] from a step's move to its pending
        observations (NaN: the robots did not move on the new command, not counted);
        the worker drew ``drawn`` rows in ``draw_time`` [s]."""
        if math.isfinite(main_time):
            self.main_time = _mean(self.main_time, main_time)
        if drawn >= MIN_TIMED:
            self.row_time = _mean(self.row_time, draw_time / drawn)


def _mean(mean: float | None, value: float) -> float:
    return value if mean is None else mean + SMOOTHING * (value - mean)
