"""A recorded ground motion for the source FMU: a CSV table, interpolated."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .ground_base import GROUND_NAMES, STEP_TIME_TOL, GroundSignal

__all__ = ["Table"]


class Table(GroundSignal):
    """Recorded motion from a CSV file with a ``time`` column and any ground columns.

    Pose columns are interpolated linearly and their rate is the slope of the
    segment (the exact derivative of the interpolant, right-continuous at the
    knots, a knot counting as reached within ``STEP_TIME_TOL``). A rate column without
    its pose column is interpolated linearly and its pose is the exact integral. Outside
    the table the ends are held.

    Parameters
    ----------
    path : str or Path
        CSV file with a ``time`` column and any of the twelve ground columns.
    """

    def __init__(self, path):
        path = Path(str(path))
        try:
            # utf-8-sig: a byte-order mark (Excel's "CSV UTF-8") is dropped
            with path.open(newline="", encoding="utf-8-sig") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise ParameterError(f"table_file {str(path)!r} cannot be read: {exc}") from None
        except (UnicodeDecodeError, csv.Error) as exc:
            where = f" at byte {exc.start}" if isinstance(exc, UnicodeDecodeError) else ""
            raise ParameterError(f"table_file {str(path)!r} is not a UTF-8 CSV text file "
                                 f"(undecodable{where}); save it as CSV UTF-8") from None
        if not rows or "time" not in [c.strip() for c in rows[0]]:
            raise ParameterError(f"table_file {str(path)!r} must start with a header row "
                                 f"holding 'time' and any of {list(GROUND_NAMES)}")
        header = [c.strip() for c in rows[0]]
        unknown = [c for c in header if c != "time" and c not in GROUND_NAMES]
        if unknown:
            raise ParameterError(f"table_file {str(path)!r} has unknown column(s) {unknown}; "
                                 f"expected 'time' and any of {list(GROUND_NAMES)}")
        try:
            data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
        except ValueError as exc:
            raise ParameterError(f"table_file {str(path)!r} holds a non-numeric value: "
                                 f"{exc}") from None
        if data.ndim != 2 or data.shape[0] < 2 or data.shape[1] != len(header):
            raise ParameterError(f"table_file {str(path)!r} needs at least two rows of "
                                 f"{len(header)} values")
        if not np.all(np.isfinite(data)):
            raise ParameterError(f"table_file {str(path)!r} holds NaN or Inf values")
        t = data[:, header.index("time")]
        if np.any(np.diff(t) <= 0):
            raise ParameterError(f"table_file {str(path)!r}: time must increase strictly")
        self.t = t
        self.q = np.zeros((t.size, 6))
        self.slope = np.zeros((t.size - 1, 6))     # pose slope per segment
        self.vel = np.zeros((t.size, 6))           # rate at knots (rate-only columns)
        self.rate_only = np.zeros(6, bool)
        dt = np.diff(t)
        for i in range(6):
            pos, rate = GROUND_NAMES[i], GROUND_NAMES[i + 6]
            if pos in header:
                self.q[:, i] = data[:, header.index(pos)]
                self.slope[:, i] = np.diff(self.q[:, i]) / dt
            elif rate in header:
                v = data[:, header.index(rate)]
                self.rate_only[i] = True
                self.vel[:, i] = v
                self.q[1:, i] = np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)

    def block(self, t):
        t = np.asarray(t, dtype=float)
        tk, n = self.t, self.t.size
        # a knot within STEP_TIME_TOL counts as reached, as an ideal step does: masters
        # compute t_k + h in floating point, and the rate jumps at a knot
        out = (t < tk[0] - STEP_TIME_TOL) | (t >= tk[-1] - STEP_TIME_TOL)
        k = np.where(t < tk[0], 0, n - 1)                     # the end held, outside
        j = np.clip(np.searchsorted(tk, t + STEP_TIME_TOL, side="right") - 1, 0, n - 2)
        tau = (t - tk[j])[:, None]
        h = (tk[j + 1] - tk[j])[:, None]
        q = self.q[j] + self.slope[j] * tau
        dq = self.slope[j]
        if self.rate_only.any():
            v0, v1 = self.vel[j], self.vel[j + 1]
            a = (v1 - v0) / h
            qr = self.q[j] + v0 * tau + 0.5 * a * tau * tau
            q = np.where(self.rate_only, qr, q)
            dq = np.where(self.rate_only, v0 + a * tau, dq)
        o = out[:, None]
        return (np.where(o, self.q[k], q),
                np.where(o, np.where(self.rate_only, self.vel[k], 0.0), dq))
