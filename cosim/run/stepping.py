"""The master's steps in segments: events, progress, chunks and divergence checks between them."""

from __future__ import annotations

import math

import numpy as np

from .exchange import Events
from .fmi import fmi2Warning

__all__ = ["Stepper", "Fail", "Diverged", "MAX_SEGMENT"]

#: Steps of one segment at most: Python takes control back (Ctrl-C, progress) this often.
MAX_SEGMENT = 1 << 16


class Fail(Exception):
    """A failed call in the loop: the FMI function and status (or the exception), the
    instance's slot, the step and the time.

    Parameters
    ----------
    function : str or None
        The FMI function.
    status : int or None
        Its status.
    slot : object
        The instance's slot (``None``: unknown).
    k : int
        The step.
    t : float
        The time [s].
    exc : BaseException, optional
        The exception behind it.
    """

    def __init__(self, function, status, slot, k, t, exc=None):
        super().__init__(function, status, k, t)
        self.function, self.status, self.slot, self.k, self.t = function, status, slot, k, t
        self.exc = exc


class Diverged(Exception):
    """The recorded pose left its bound: ``column`` = ``value`` at step ``k``, time ``t``.

    Parameters
    ----------
    column : str
        The recorded variable.
    value : float
        Its value.
    k : int
        The step.
    t : float
        The time [s].
    """

    def __init__(self, column, value, k, t):
        super().__init__(column, value, k, t)
        self.column, self.value, self.k, self.t = column, value, k, t


class Stepper:
    """Runs the steps ``0..n_steps`` of a plan in segments, each in the C loop (``native``)
    or in the Python loop, with the same calls in the same order.

    Between segments, Python fires the input events due, updates the progress bar,
    hands full chunks of rows to the ``sink`` and checks the new rows for divergence
    (``diverge``, a bound on the pose [m or rad], or ``None``). A segment ends before
    an event's step, at a progress mark, when the recording buffer is full, and after
    :data:`MAX_SEGMENT` steps.

    Parameters
    ----------
    spec : SystemSpec
        The system (step, start, steps, recording interval, events).
    plan : Plan
        The call lists.
    vals : numpy.ndarray
        The output vector.
    rec : Recorder
        The recording buffer.
    slots : dict
        The instances' slots by name.
    at : list
        ``[slot, k, t]``: where the loop is, for a failure's message.
    native : NativeLoop or None
        The C loop, or ``None`` for the Python loop.
    pacer : Pacer or None
        Real-time pacing (Python loop only).
    bar : progress bar or None
        Updated with the steps done.
    sink : ResultWriter or None
        Takes the rows in chunks.
    keep : bool
        Keep every row in memory as well (the buffer holds the whole run).
    diverge : float or None
        Stop when the recorded pose leaves this bound.
    chunk_rows : int
        Rows per chunk handed to the sink.
    """

    def __init__(self, spec, plan, vals, rec, slots, at, native=None, pacer=None, bar=None,
                 sink=None, keep=False, diverge=None, chunk_rows=1 << 14):
        self.spec, self.plan, self.vals, self.rec, self.at = spec, plan, vals, rec, at
        self.events = Events(spec.events, slots, spec.step)
        self.native, self.pacer, self.bar = native, pacer, bar
        self.sink, self.keep, self.diverge = sink, keep, diverge
        self.chunk_rows = max(1, int(chunk_rows))
        self._dtype = None              # the rows' structured view, for divergence checks

    # --- where segments end ------------------------------------------------------------
    def _due(self, time_: float, k: int) -> bool:
        s = self.spec
        return time_ <= s.start + k * s.step + self.events.tol

    def _event_step(self, k_from: int):
        """The first step ``>= k_from`` at which the next event is due (the Python
        loop's test, ``t_next <= t_k + tol``), or ``None``."""
        s, time_ = self.spec, self.events.next_time
        if math.isinf(time_):
            return None
        k = max(k_from, math.ceil((time_ - s.start) / s.step) - 1)
        while k > k_from and self._due(time_, k - 1):
            k -= 1
        while k <= s.n_steps and not self._due(time_, k):
            k += 1
        return k if k <= s.n_steps else None

    def run(self) -> None:
        s, rec, at = self.spec, self.rec, self.at
        n, h, t0, every = s.n_steps, s.step, s.start, rec.every
        next_ev = self._event_step(0)
        mark = max(1, n // 100) if self.bar is not None else None
        k = 0
        while k <= n:
            if k == next_ev:
                at[0], at[1], at[2] = None, k, t0 + k * h
                self.events.fire(t0 + k * h, at)
                next_ev = self._event_step(k + 1)
            k1 = min(n + 1, k + MAX_SEGMENT)
            if next_ev is not None:
                k1 = min(k1, next_ev)
            if mark is not None:
                k1 = min(k1, (k // mark + 1) * mark)
            first = -(-k // every) * every            # the first recorded step >= k
            if first <= n:                           # room for the rows of the segment
                if rec.rows == len(rec.buf):
                    self.flush()
                k1 = min(k1, first + (len(rec.buf) - rec.rows - 1) * every + 1)
            before = rec.rows
            if self.native is not None:
                self._native(k, k1)
            else:
                self._python(k, k1)
            if self.diverge is not None:
                self._check(before, rec.rows)
            if self.sink is not None and rec.rows - rec.flushed >= self.chunk_rows:
                self.flush()
            if self.bar is not None:
                self.bar.update(min(k1, n) - min(k, n))
            k = k1

    # --- recording ---------------------------------------------------------------------
    def flush(self) -> None:
        """Hand the rows not yet written to the sink (all of them kept when ``keep``)."""
        rec = self.rec
        if self.sink is None:
            return
        if rec.rows > rec.flushed:
            self.sink.write(rec.buf[rec.flushed:rec.rows])
        if self.keep:
            rec.flushed = rec.rows
        else:
            rec.total += rec.rows
            rec.rows = rec.flushed = 0

    def _check(self, a: int, b: int) -> None:
        from .metrics import divergence
        from .results import Result
        if b <= a:
            return
        if self._dtype is None:
            self._dtype = np.dtype([("time", "f8")] + [(r, "f8") for r in self.rec.record])
        block = Result(self.rec.buf[a:b].view(self._dtype).reshape(-1))
        bad = divergence(block, self.diverge)
        if bad is not None:
            row, col, value = bad
            self.rec.rows = a + row + 1            # the rows up to the divergent one
            k = (self.rec.total + a + row) * self.rec.every
            raise Diverged(col, value, k, float(self.rec.buf[a + row, 0]))

    # --- the two loops -----------------------------------------------------------------
    def _native(self, k0: int, k1: int) -> None:
        rows, fail = self.native.run(k0, k1, self.rec.buf, self.rec.rows)
        self.rec.rows = rows
        if fail is not None:
            call, name, status, k, t = fail
            self.at[0], self.at[1], self.at[2] = call.slot, k, t
            raise Fail(name, status, call.slot, k, t)
        self.at[1] = k1 - 1

    def _python(self, k0: int, k1: int) -> None:
        """The flat hot loop: no dict lookups or list building per step."""
        s, rec, pacer = self.spec, self.rec, self.pacer
        n_steps, h, t0 = s.n_steps, s.step, s.start
        reads, writes, steps = self.plan
        buf, rec_idx, every = rec.buf, rec.idx, rec.every
        vals = self.vals
        take = vals.take                # the bound method: np.take adds a Python wrapper
        ndarray = np.ndarray
        worst_ok = fmi2Warning          # a status above it ends the run
        at = self.at
        j = rec.rows
        for k in range(k0, k1):
            t = t0 + k * h
            at[1], at[2] = k, t
            if pacer is not None:
                pacer.wait(k)
            for ops in (reads, writes):
                for fn, comp, vr, n, cbuf, src, dst, slot, fname in ops:
                    if src is not None:
                        if src.__class__ is ndarray:
                            take(src, out=dst)
                        else:                 # delayed or combined inputs
                            src.push(vals, k)
                    st = fn(comp, vr, n, cbuf)
                    if st > worst_ok:
                        raise Fail(fname, st, slot, k, t)
            if k % every == 0:
                row = buf[j]
                row[0] = t
                take(rec_idx, out=row[1:])
                j += 1
                rec.rows = j
            if k == n_steps:
                break
            for fn, comp, slot in steps:
                st = fn(comp, t, h, 1)
                if st > worst_ok:
                    raise Fail("fmi2DoStep", st, slot, k, t)
