"""What every ground signal shares: its evaluation over a block of times, its step program."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .parameters import GROUND_POSE, GROUND_RATE
from .program import StepProgram, region, value

__all__ = ["GroundSignal", "GROUND_NAMES", "STEP_TIME_TOL", "SOURCE_ROWS", "raised_cosine",
           "vec6", "coming_times"]

#: Output names of the ground source, pose then rates (docs/fmus.md).
GROUND_NAMES = GROUND_POSE + GROUND_RATE

#: An ideal step is on at a communication point within this of its time [s]: hosts
#: compute ``t_k + h`` in floating point, which may land an ulp before ``t_on``.
STEP_TIME_TOL = 1e-9

#: Rows of a signal's stream in the source FMU's native block at most: the signal at the
#: coming points, evaluated ahead in one block (a feed starts with fewer and doubles them,
#: :class:`~cosim.core.ground_feed.StreamFeed`).
SOURCE_ROWS = 8192


def coming_times(t0: float, t: float, h: float, n: int = SOURCE_ROWS) -> np.ndarray:
    """The current time ``t`` and the times after the next ``n - 1`` steps of ``h`` [s], as
    a master computes them: ``(t0 + j h) + h`` for the grid index ``j`` of each step's
    start (the grid ``t0 + k h`` of the masters here), or, when ``t`` is not the end of a
    step on that grid, by adding ``h`` step after step. A master that computes its times
    otherwise misses the keys, and its steps run in Python (the same numbers).

    Parameters
    ----------
    t0 : float
        The experiment's start time [s].
    t : float
        The current point [s].
    h : float
        The step size [s].
    n : int
        How many times.
    """
    k = round((t - t0) / h)
    out = np.empty(n)
    out[0] = t
    if k == 0 or (t0 + (k - 1) * h) + h == t:
        out[1:] = (t0 + np.arange(k, k + n - 1, dtype=float) * h) + h
    else:
        out[1:] = h
        np.add.accumulate(out, out=out)
    return out


def raised_cosine(t, t_on, rise):
    """Unit raised-cosine step and its exact derivative (ideal step when rise == 0).

    Parameters
    ----------
    t, t_on : array_like
        Times and step times [s] (broadcast together).
    rise : float
        Rise time [s].
    """
    if rise == 0.0:
        return (t >= t_on - STEP_TIME_TOL) * 1.0, 0.0 * t
    s = np.clip((t - t_on) / rise, 0.0, 1.0)
    inside = (t > t_on) & (t < t_on + rise)
    return 0.5 * (1.0 - np.cos(np.pi * s)), np.where(
        inside, 0.5 * np.pi / rise * np.sin(np.pi * s), 0.0)


def vec6(name, value, nonneg=False):
    """``value`` as a finite vector of 6 (one per axis), or :class:`ParameterError`.

    Parameters
    ----------
    name : str
        The parameter, for the message.
    value : array_like
        Its value.
    nonneg : bool
        Whether it must be >= 0.
    """
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ParameterError(f"{name} must have 6 entries (one per axis), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    if nonneg and np.any(arr < 0):
        raise ParameterError(f"{name} must be >= 0, got {arr.tolist()}")
    return arr


class GroundSignal:
    """A ground motion ``(q_b(t), dq_b(t))`` with ``dq_b`` the exact derivative.

    A signal is evaluated over a block of times (:meth:`block`), every time element by
    element in the same floating-point operations whatever the block, so that a time's
    values are the same bit for bit in any block; :meth:`__call__` is a block of one.
    """

    #: The native block of :meth:`program`: at most 6 thresholds, their 7 rows, the
    #: output; the stream's keys (times) and rows ``[q_b; dq_b]``.
    PROGRAM_REGIONS = {"thr": 6, "rows": 7 * 12, "y": 12, "keys": SOURCE_ROWS,
                       "srows": SOURCE_ROWS * 12}
    #: The value range of :meth:`program`: ``[q_b; dq_b]``.
    PROGRAM_VALUES = {"y": 12}

    def block(self, t: np.ndarray):
        """``(q_b, dq_b)`` at the times ``t`` (n), two arrays of shape (n, 6).

        Parameters
        ----------
        t : numpy.ndarray
            Times [s], float64.
        """
        raise NotImplementedError

    def __call__(self, t: float):
        """Return ``(q_b, dq_b)`` at time ``t``, two arrays of shape (6,)."""
        q, dq = self.block(np.array([float(t)]))
        return q[0], dq[0]

    def tabulated(self):
        """The signal as a piecewise-constant table, or None if it is not one.

        Returns ``(thresholds, rows)``: ``m`` increasing times and ``m + 1`` rows
        ``[q_b; dq_b]`` (12), such that the signal at ``t`` is ``rows[k]`` with
        ``k`` the number of thresholds ``<= t``, bit for bit.
        """
        return None

    def program(self, h: float, keys=None, rows=None) -> StepProgram | None:
        """The signal at the time after a step, as a program for any step: looked up in
        :meth:`tabulated` if it is a table, else read from a stream of the signal at the
        times ``keys`` (the current point's first, then the times after the coming
        steps), evaluated now by :meth:`block`; a step that ends at a time other than the
        next key goes to Python (None without keys, for a signal that is not a table).

        Parameters
        ----------
        h : float
            The step size it is built at [s].
        keys : array_like, optional
            At most :data:`SOURCE_ROWS` times [s].
        rows : numpy.ndarray, optional
            ``[q_b, dq_b]`` at ``keys`` (``len(keys) x 12``), if evaluated already by
            :meth:`stream_rows` (else evaluated here).
        """
        table = self.tabulated()
        if table is not None:
            thr, rows = table
            ops = (("TABLE", region("y"), region("thr"), thr.size, region("rows"),
                    rows.shape[1]),
                   ("STORE", value("y"), region("y"), rows.shape[1]))
            return StepProgram(ops, {"thr": thr, "rows": rows}, float(h), np.inf)
        if keys is None:
            return None
        keys = np.array(keys, dtype=float).reshape(-1)
        rows = self.stream_rows(keys) if rows is None else rows
        ops = (("STREAM_AT", region("y"), region("keys"), region("srows"), 12, keys.size),
               ("STORE", value("y"), region("y"), 12))
        return StepProgram(ops, {"keys": keys, "srows": rows}, float(h), np.inf,
                           cursor=(0, keys.size))

    def stream_rows(self, keys) -> np.ndarray:
        """``[q_b, dq_b]`` at the times ``keys``, one row each (the stream of
        :meth:`program`).

        Parameters
        ----------
        keys : numpy.ndarray
            Times [s].
        """
        q, dq = self.block(np.asarray(keys, dtype=float))
        return np.hstack([q, dq])
