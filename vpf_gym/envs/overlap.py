"""How a vector step shares its work between two threads while finished rows reset.

A step of the vector env observes its stepped rows (draws their images, runs the vision
estimate: compiled code that releases the GIL) and resets the rows that finished
(paths, placement: mostly Python). On more than one thread a worker observes some of
the stepped rows meanwhile (:meth:`TaskCore.start_observing`), then the rest are
observed with the new episodes' first frames on all threads. :class:`ResetOverlap`
picks the worker's share: as many rows as it observes in the time the resets take,
from running means of both over the last steps, so that the split follows the path (a
random path per reset makes resets dear), the observation type and the machine. Only
the split depends on timing: each row's observation is the same whoever makes it.
"""

from __future__ import annotations

SMOOTHING = 0.2  # [-] weight of the newest timing in the running means
# [-] the fewest rows worth handing to the worker (below, its hand-over costs about
# what it saves); also the fewest whose timing measures the time per row
MIN_ROWS = 16


class ResetOverlap:
    """Running means of a step's reset time [s] and the worker's time per observed row
    [s], and the worker's share of the stepped rows from them."""

    def __init__(self) -> None:
        self.reset_time: float | None = None  # [s] the resets of a step
        self.row_time: float | None = None  # [s] one row observed by the worker

    def worker_rows(self, pending: int) -> int:
        """Rows of the ``pending`` stepped rows for the worker to observe: all of them
        until its time per row is known, then those it observes in the time the resets
        take, none if that is fewer than ``MIN_ROWS``."""
        if self.reset_time is None or self.row_time is None:
            return pending
        rows = int(self.reset_time / self.row_time)
        return min(pending, rows) if rows >= MIN_ROWS else 0

    def record(self, reset_time: float, observed: int, observe_time: float) -> None:
        """A step's resets took ``reset_time`` [s]; the worker observed ``observed`` rows
        in ``observe_time`` [s]."""
        self.reset_time = _mean(self.reset_time, reset_time)
        if observed >= MIN_ROWS:
            self.row_time = _mean(self.row_time, observe_time / observed)


def _mean(mean: float | None, value: float) -> float:
    return value if mean is None else mean + SMOOTHING * (value - mean)
