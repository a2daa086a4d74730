"""The source's stream of coming rows: built ahead, and backed off for a master off the grid."""

from __future__ import annotations

import threading

from .ground_base import SOURCE_ROWS, GroundSignal, coming_times

__all__ = ["StreamFeed", "MAX_SKIP", "FIRST_ROWS"]

#: Longest run of Python steps between two tries of a stream that missed [steps].
MAX_SKIP = 1024
#: Rows of a feed's first stream, and of a stream that does not continue the one before;
#: each stream that does has twice the rows of that one, up to
#: :data:`~cosim.core.ground_base.SOURCE_ROWS`.
FIRST_ROWS = 1024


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

    The first stream has :data:`FIRST_ROWS` rows, and each stream that starts where the
    one before ended (the block evaluated ahead) twice the rows of that one, up to
    :data:`~cosim.core.ground_base.SOURCE_ROWS`: a long run hands over a block every
    8192 steps, while a short one, or a master that restores an earlier state, pays for
    no more rows than it uses. A stream that does not continue the one before (a restore,
    a new signal, a back-off) starts again at :data:`FIRST_ROWS`.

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
        box, self._ahead = self._ahead, None
        follows = box is not None and box["signal"] is signal and box["keys"][0] == t
        size = box["keys"].size if follows else FIRST_ROWS
        keys = coming_times(self.t0, t, h, size)
        program = signal.program(h, keys, self._rows_of(box, keys) if follows else None)
        self._last = keys
        # the next block twice as long when this one continues the last (or is the first)
        size = min(2 * size, SOURCE_ROWS) if follows or box is None else FIRST_ROWS
        after = coming_times(self.t0, keys[-1], h, 2)[1]
        self._prefetch(signal, coming_times(self.t0, after, h, size))
        return program

    def _prefetch(self, signal, keys):
        box = {"keys": keys, "signal": signal}

        def work():
            box["rows"] = signal.stream_rows(keys)
        box["thread"] = threading.Thread(target=work, name="avis-ground-prefetch",
                                         daemon=True)
        self._ahead = box
        box["thread"].start()

    @staticmethod
    def _rows_of(box, keys):
        """The rows computed ahead in ``box`` if they are for exactly these keys, or None."""
        if box["keys"].tobytes() != keys.tobytes():
            return None
        box["thread"].join()
        return box.get("rows")
