"""Sensor noise and faults of the plant FMU (stuck, biased, dropped out, noisy), in numpy."""

from __future__ import annotations

import numpy as np

from .parameters import N_CHANNELS

__all__ = ["SensorFaults", "FAULT_MODES", "NoiseStream", "NONE", "STUCK", "BIAS", "DROPOUT",
           "NOISE", "FAULT_ON_TOL"]

#: Sensor fault modes, as the plant FMU's ``sensor_fault[i]`` Integer parameters.
FAULT_MODES = {0: "none", 1: "stuck", 2: "bias", 3: "dropout", 4: "noise"}
NONE, STUCK, BIAS, DROPOUT, NOISE = range(5)
#: A fault acts at a point within this of its time [s] (hosts compute ``t_k + h`` in
#: floating point).
FAULT_ON_TOL = 1e-9


class NoiseStream:
    """Seeded white noise, one row per point, drawn from its generators in blocks ahead.

    Each source ``(rng, scale, offset)`` fills 16 columns of a row: row ``p`` (point
    ``p``) is ``scale * rng.standard_normal(16)``, its draw number ``p - offset`` (a row
    before the first draw is zeros). The draws are those of one ``standard_normal(16)``
    call per point, in order, bit for bit: a block of ``cap`` rows is one
    ``standard_normal((cap, 16))`` call, the same numbers. Point 0's row is drawn (or
    zeros) at construction; the rows of later points come in blocks of ``cap``, drawn
    when the point before the block's first is left (:meth:`advance`).

    The rows live in ``rows`` (``cap x width``, the FMU's native block) and the cursor in
    ``cursor`` (``[row, filled]``: the row of the current point, ``-1`` for the point held
    apart in :attr:`held`, and the rows filled), so that the FMU's C binary can read the
    rows and advance the row itself. The generators' state as one step at a time would
    leave it (:meth:`state`) is replayed from the state at the block's start.

    Parameters
    ----------
    sources : sequence of (numpy.random.Generator, numpy.ndarray, int)
        Per 16 columns: the generator, the scale (16) and the offset (0: point ``p`` uses
        draw ``p``; 1: point 0 is zeros and point ``p`` uses draw ``p - 1``); None: the
        columns are zeros, nothing is drawn.
    rows : numpy.ndarray, optional
        The buffer of the block (a multiple of ``16 * len(sources)`` doubles), used in
        place; default: a new one of ``cap`` rows.
    cursor : numpy.ndarray, optional
        Two doubles ``[row, filled]``, used in place; default: a new one.
    cap : int
        Rows of a new buffer.
    """

    def __init__(self, sources, rows=None, cursor=None, cap: int = 256):
        self.sources = list(sources)
        self.width = N_CHANNELS * len(self.sources)
        rows = np.zeros(cap * self.width) if rows is None else rows
        self.rows = rows[:rows.size // self.width * self.width].reshape(-1, self.width)
        self.cap = self.rows.shape[0]
        self.cursor = np.zeros(2) if cursor is None else cursor
        self.held = np.zeros(self.width)
        for i, src in enumerate(self.sources):
            if src is not None and src[2] == 0:
                self.held[self._cols(i)] = src[1] * src[0].standard_normal(N_CHANNELS)
        self._start = [None] * len(self.sources)
        self.cursor[:] = (-1.0, 0.0)

    def _cols(self, i: int) -> slice:
        return slice(N_CHANNELS * i, N_CHANNELS * (i + 1))

    def current(self) -> np.ndarray:
        """The row of the current point (a view; do not change it)."""
        k = int(self.cursor[0])
        return self.held if k < 0 else self.rows[k]

    def advance(self) -> None:
        """Move to the next point: the next row of the block, or a new block."""
        k = self.cursor[0] + 1.0
        if k < self.cursor[1]:
            self.cursor[0] = k
            return
        for i, src in enumerate(self.sources):
            if src is None:
                continue
            rng, scale, _ = src
            self._start[i] = rng.bit_generator.state
            self.rows[:, self._cols(i)] = scale * rng.standard_normal((self.cap, N_CHANNELS))
        self.cursor[:] = (0.0, float(self.cap))

    def state(self) -> list:
        """Per source: the current point's 16 values and its generator's state, as one
        draw per point would have left it (None for a source that is off)."""
        k = int(self.cursor[0])
        out = []
        for i, src in enumerate(self.sources):
            if src is None:
                out.append(None)
                continue
            rng = src[0]
            if k >= 0:         # replay the block's first k + 1 draws on a copy
                twin = np.random.Generator(type(rng.bit_generator)())
                twin.bit_generator.state = self._start[i]
                twin.standard_normal((k + 1, N_CHANNELS))
                rng = twin
            out.append((self.current()[self._cols(i)].copy(), rng.bit_generator.state))
        return out

    def set_state(self, state) -> None:
        """Restore what :meth:`state` returned: the point is held apart, the block empty.

        Parameters
        ----------
        state : list
            As :meth:`state` returned it.
        """
        for i, (src, s) in enumerate(zip(self.sources, state, strict=True)):
            if src is not None:
                self.held[self._cols(i)] = s[0]
                src[0].bit_generator.state = s[1]
        self.cursor[:] = (-1.0, 0.0)


class SensorFaults:
    """Faults on the 16 sensor channels (``d_x1 .. d_z4``, ``s_x1 .. s_z4``) from ``t_fault``.

    ``stuck`` holds the channel's value of the first point at or after
    ``t_fault``; ``bias`` adds ``value``; ``dropout`` reads 0; ``noise`` adds
    white noise of standard deviation ``value`` (seeded, per point: the rows of
    :meth:`noise_source` in a :class:`NoiseStream`, zero at point 0).

    Parameters
    ----------
    modes : array_like of int, shape (16,)
        Fault mode per sensor channel (:data:`FAULT_MODES`).
    values : array_like, shape (16,)
        Bias (mode 2) or noise standard deviation (mode 4) per channel [m or m/s].
    t_fault : float
        Time from which the faults act [s].
    seed : int
        Seed of the fault noise.
    """

    def __init__(self, modes, values, t_fault: float, seed: int = 0):
        self.modes = np.asarray(modes, dtype=int)
        self.values = np.asarray(values, dtype=float)
        self.t_fault = float(t_fault)
        self.active = bool(np.any(self.modes))
        self.noisy = self.active and bool(np.any(self.modes == NOISE))
        self.held = np.full(N_CHANNELS, np.nan)
        self.rng = np.random.default_rng(int(seed) + 7919)
        #: Per mode, 1.0 on the channels in that mode.
        self.masks = {m: (self.modes == m).astype(float) for m in (STUCK, BIAS, DROPOUT, NOISE)}

    def acting(self, t: float) -> bool:
        """Whether the faults act at a point at ``t`` [s].

        Parameters
        ----------
        t : float
            The point's time [s].
        """
        return self.active and not t < self.t_fault - FAULT_ON_TOL

    def noise_source(self):
        """The fault noise as a :class:`NoiseStream` source (None without a noisy channel)."""
        return (self.rng, self.values, 1) if self.noisy else None

    def apply(self, t: float, y, noise) -> None:
        """Fault the sensor vector ``y`` (:data:`N_CHANNELS`) in place at time ``t``.

        Parameters
        ----------
        t : float
            The point's time [s].
        y : numpy.ndarray
            The sensor values.
        noise : numpy.ndarray or None
            The point's fault noise (16), if a channel is noisy.
        """
        if not self.active or t < self.t_fault - FAULT_ON_TOL:
            return
        m = self.modes
        stuck = m == STUCK
        new = stuck & np.isnan(self.held)
        self.held[new] = y[new]
        y[stuck] = self.held[stuck]
        y[m == BIAS] += self.values[m == BIAS]
        y[m == DROPOUT] = 0.0
        if noise is not None:
            y[m == NOISE] += noise[m == NOISE]

    def state(self) -> dict:
        """The held values and whether they are: finite numbers only (a channel not held
        yet is ``holding = False``, where :attr:`held` has NaN), so that an FMU state can
        refuse every non-finite value."""
        holding = ~np.isnan(self.held)
        return {"held": np.where(holding, self.held, 0.0), "holding": holding}

    def set_state(self, s: dict) -> None:
        """Restore the held values of :meth:`state`.

        Parameters
        ----------
        s : dict
            As :meth:`state` returned it.
        """
        self.held = np.where(s["holding"], s["held"], np.nan)
