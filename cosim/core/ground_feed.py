"""The source's stream of coming rows: built ahead, and backed off for a master off the grid."""

from __future__ import annotations

import threading

from .ground_base import GroundSignal, coming_times

__all__ = ["StreamFeed", "MAX_SKIP"]

#: Longest run of Python steps between two tries of a stream that missed [steps].
MAX_SKIP = 1024


class StreamFeed:
    """The step programs of a source whose signal is not a table: each a stream of the
    signal at the times a master on the grid ``t0 + k h`` reaches next
    (:func:`~cosim.core.ground_base.coming_times`), the block after it evaluated
    meanwhile in a thread (the rows are the same numbers whenever they are computed and
    are used only for the same keys).

    A master whose times miss the keys (one that adds ``h`` step after step, or counts
    in integer nanoseconds) takes every step in Python. Building a block of rows for
    each of those steps would cost the block each step; so a stream whose first step
    was taken in Python and ended off its next key is not built again for 1, 2, 4, …
    up to :data:`MAX_SKIP` steps, and a stream that served a step, or whose keys the
    master met, resets that.

    Parameters
    ----------
    t0 : float
        The experiment's start time [s].
    """

    def __init__(self, t0: float = 0.0):
        self.t0, self._ahead, self._last, self._skip, self._wait = float(t0), None, None, 0, 0

    def program(self, signal: GroundSignal, t: float, h: float):
        """The stream program for the steps from ``t`` (None while backing off).

        Parameters
        ----------
        signal : GroundSignal
            The source's signal.
        t, h : float
            The current point and the step size [s].
        """
        if self._last is not None:
            # one step since, in Python, that did not end on the next key
            missed = t != self._last[1] and abs(t - self._last[1]) < 0.5 * h
            self._skip = min(max(2 * self._skip, 1), MAX_SKIP) if missed else 0
            self._wait, self._last = self._skip, None
        if self._wait > 0:
            self._wait -= 1
            return None
        keys = coming_times(self.t0, t, h)
        program = signal.program(h, keys, self._prefetched(signal, keys))
        self._last = keys
        after = coming_times(self.t0, keys[-1], h, 2)[1]
        self._prefetch(signal, coming_times(self.t0, after, h))
        return program

    def _prefetch(self, signal, keys):
        box = {"keys": keys, "signal": signal}

        def work():
            box["rows"] = signal.stream_rows(keys)
        box["thread"] = threading.Thread(target=work, name="avis-ground-prefetch",
                                         daemon=True)
        self._ahead = box
        box["thread"].start()

    def _prefetched(self, signal, keys):
        """The rows computed ahead for exactly these keys and this signal, or None."""
        box, self._ahead = self._ahead, None
        if box is None or box["signal"] is not signal or \
                box["keys"].tobytes() != keys.tobytes():
            return None
        box["thread"].join()
        return box.get("rows")
