"""The master's helpers around the step loop: real-time pacing and recording."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["Pacer", "Recorder"]


class Pacer:
    """Waits before each step until ``k * h`` seconds have passed since :meth:`start`.

    It sleeps most of the wait and spins the last millisecond. ``clock`` (seconds)
    and ``sleep`` can be replaced, for tests. :meth:`stats` gives the deadline misses
    (a step that starts more than one step late) and the lateness.

    Parameters
    ----------
    h : float
        Step [s].
    n_points : int
        Communication points of the run.
    clock, sleep : callable, optional
        Clock [s] and sleep function (default ``time.perf_counter``, ``time.sleep``).
    """

    def __init__(self, h: float, n_points: int, clock=None, sleep=None):
        self.h = h
        self.clock = time.perf_counter if clock is None else clock
        self.sleep = time.sleep if sleep is None else sleep
        self.lateness = np.zeros(n_points)
        self.t0 = 0.0

    def start(self) -> float:
        self.t0 = self.clock()
        return self.t0

    def wait(self, k: int) -> None:
        target = self.t0 + k * self.h
        clock, sleep = self.clock, self.sleep
        now = clock()
        while now < target:
            if target - now > 2e-3:
                sleep(target - now - 1e-3)
            now = clock()
        self.lateness[k] = now - target

    def stats(self, wall_s: float, n_steps: int) -> dict:
        late = self.lateness
        return {"steps": int(late.size), "deadline_misses": int(np.sum(late > self.h)),
                "lateness_mean_s": float(late.mean()), "lateness_max_s": float(late.max()),
                "lateness_p99_s": float(np.quantile(late, 0.99)), "wall_s": float(wall_s),
                "simulated_s": float(n_steps * self.h)}


class Recorder:
    """Rows ``[t, recorded outputs]`` every ``every`` steps into a preallocated array.

    The buffer holds the whole run, or ``capacity`` rows when the rows go to a file
    in chunks: ``rows`` are in the buffer, the first ``flushed`` of them written
    already, and ``total`` rows were written before the buffer's first.

    Parameters
    ----------
    record : list of str
        The ``instance.variable`` outputs to record.
    index : dict
        Index of each output in the output vector.
    n_steps : int
        Steps of the run.
    every : int
        Record every ``every`` steps.
    capacity : int, optional
        Rows of the buffer (default: every row of the run).
    """

    def __init__(self, record: list[str], index: dict, n_steps: int, every: int,
                 capacity: int | None = None):
        missing = [r for r in record if r not in index]
        if missing:
            raise KeyError(missing)
        self.record = list(record)
        self.idx = np.array([index[r] for r in record], dtype=np.intp)
        self.every = every
        n_rows = n_steps // every + 1
        cap = n_rows if capacity is None else max(1, min(int(capacity), n_rows))
        self.buf = np.zeros((cap, 1 + len(record)))
        self.rows = self.flushed = self.total = 0

    def rows_so_far(self) -> np.ndarray:
        return self.buf[:self.rows]
