"""Ground-motion signals for the source FMU: steps, sine, chirp, VC-class floor, table."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .parameters import GROUND_POSE, GROUND_RATE
from .program import StepProgram, region, value

__all__ = ["PAPER_STEPS", "step_schedule", "GroundSignal", "Steps", "Sine", "Chirp",
           "VCFloor", "Table", "VC_CLASSES", "GROUND_NAMES", "third_octave_bands",
           "make_ground_signal", "MODES"]

#: Fig. 4: 0.01 m or 0.01 rad in x, y, z, phi_x, phi_y, phi_z at t = 1..6 s.
PAPER_STEPS = tuple((float(i + 1), i, 0.01) for i in range(6))

#: Output names of the ground source, pose then rates (docs/fmus.md).
GROUND_NAMES = GROUND_POSE + GROUND_RATE

#: Vibration criteria: RMS velocity per one-third-octave band, 1-80 Hz [m/s].
VC_CLASSES = {"VC-A": 50e-6, "VC-B": 25e-6, "VC-C": 12.5e-6, "VC-D": 6.25e-6,
              "VC-E": 3.12e-6, "VC-F": 1.56e-6, "VC-G": 0.78e-6, "ISO-OR": 100e-6}

MODES = ("steps", "sine", "chirp", "vc", "table")


def third_octave_bands(f_lo: float = 1.0, f_hi: float = 80.0):
    """Base-10 one-third-octave bands: ``(centres, lower edges, upper edges)`` [Hz].

    Parameters
    ----------
    f_lo, f_hi : float
        Band range [Hz].
    """
    k = np.arange(np.round(10 * np.log10(f_lo)), np.round(10 * np.log10(f_hi)) + 1)
    return 10 ** (k / 10), 10 ** ((k - 0.5) / 10), 10 ** ((k + 0.5) / 10)


#: An ideal step is on at a communication point within this of its time [s]: hosts
#: compute ``t_k + h`` in floating point, which may land an ulp before ``t_on``.
STEP_TIME_TOL = 1e-9


def _raised_cosine(t, t_on, rise):
    """Unit raised-cosine step and its exact derivative (ideal step when rise == 0)."""
    if rise == 0.0:
        return (t >= t_on - STEP_TIME_TOL) * 1.0, 0.0 * t
    s = np.clip((t - t_on) / rise, 0.0, 1.0)
    inside = (t > t_on) & (t < t_on + rise)
    return 0.5 * (1.0 - np.cos(np.pi * s)), np.where(
        inside, 0.5 * np.pi / rise * np.sin(np.pi * s), 0.0)


def step_schedule(t, steps=PAPER_STEPS, rise_time: float = 0.0):
    """Ground pose ``q_b(t)`` and rate ``dq_b(t)`` for a list of steps.

    Each step ``(t_on, axis, amplitude)`` is a raised cosine of duration
    ``rise_time`` starting at ``t_on``; ``rise_time = 0`` is an ideal step
    (rate zero, the impulse is left to the plant, docs/theory.md). The rate is the
    exact derivative of the pose. Returns two arrays of shape ``(len(t), 6)``.

    Parameters
    ----------
    t : array_like
        Times [s].
    steps : sequence of (time, axis, size)
        The steps.
    rise_time : float
        Raised-cosine rise time [s].
    """
    if not (np.isfinite(rise_time) and rise_time >= 0):
        raise ParameterError(f"rise_time must be >= 0, got {rise_time!r}")
    t = np.atleast_1d(np.asarray(t, float))
    q = np.zeros((t.size, 6))
    dq = np.zeros((t.size, 6))
    for t_on, axis, amp in steps:
        u, du = _raised_cosine(t, t_on, rise_time)
        q[:, axis] += amp * u
        dq[:, axis] += amp * du
    return q, dq


class GroundSignal:
    """A ground motion ``(q_b(t), dq_b(t))`` with ``dq_b`` the exact derivative."""

    #: The native block of :meth:`program`: at most 6 thresholds, their 7 rows, the output.
    PROGRAM_REGIONS = {"thr": 6, "rows": 7 * 12, "y": 12}
    #: The value range of :meth:`program`: ``[q_b; dq_b]``.
    PROGRAM_VALUES = {"y": 12}

    def __call__(self, t: float):
        """Return ``(q_b, dq_b)`` at time ``t``, two arrays of shape (6,)."""
        raise NotImplementedError

    def tabulated(self):
        """The signal as a piecewise-constant table, or None if it is not one.

        Returns ``(thresholds, rows)``: ``m`` increasing times and ``m + 1`` rows
        ``[q_b; dq_b]`` (12), such that the signal at ``t`` is ``rows[k]`` with
        ``k`` the number of thresholds ``<= t``, bit for bit.
        """
        return None

    def program(self, h: float) -> StepProgram | None:
        """The signal at the time after a step, looked up in :meth:`tabulated`, as a
        program for any step (None when the signal is not a table).

        Parameters
        ----------
        h : float
            The step size it is built at [s].
        """
        table = self.tabulated()
        if table is None:
            return None
        thr, rows = table
        ops = (("TABLE", region("y"), region("thr"), thr.size, region("rows"), rows.shape[1]),
               ("STORE", value("y"), region("y"), rows.shape[1]))
        return StepProgram(ops, {"thr": thr, "rows": rows}, float(h), np.inf)


class Steps(GroundSignal):
    """One step per axis: ``amplitude[i]`` at ``time[i]``, raised cosine of ``rise_time``.

    Parameters
    ----------
    time : array_like, shape (6,)
        Step time per axis [s].
    amplitude : array_like, shape (6,)
        Step size per axis [m or rad].
    rise_time : float
        Raised-cosine rise time [s] (0: ideal steps).
    """

    def __init__(self, time=(1, 2, 3, 4, 5, 6), amplitude=(0.01,) * 6, rise_time=0.0):
        self.time = _vec6("step_time", time)
        self.amplitude = _vec6("step_amplitude", amplitude)
        if not (np.isfinite(rise_time) and rise_time >= 0):
            raise ParameterError(f"rise_time must be >= 0 s, got {rise_time!r}")
        self.rise_time = float(rise_time)
        self._zero = np.zeros(6)
        self._zero.setflags(write=False)

    def __call__(self, t):
        if self.rise_time == 0.0:      # the common, ideal case without temporaries
            return self.amplitude * (t >= self.time - STEP_TIME_TOL), self._zero
        u, du = _raised_cosine(np.full(6, float(t)), self.time, self.rise_time)
        return self.amplitude * u, self.amplitude * du

    def tabulated(self):
        """Ideal steps as a table (see :meth:`GroundSignal.tabulated`); None with a rise."""
        if self.rise_time != 0.0:
            return None
        # the signal's own comparisons, t >= time - tol, switch exactly at these doubles
        thr = np.unique(self.time - STEP_TIME_TOL)
        at = np.concatenate([[np.nextafter(thr[0], -np.inf)], thr])
        rows = np.array([np.concatenate(self(t)) for t in at])
        return thr, rows


class Sine(GroundSignal):
    """``q_b,i = A_i sin(2 pi f_i t + phase_i)`` per axis.

    Parameters
    ----------
    amplitude, frequency : array_like, shape (6,)
        Amplitude [m or rad] and frequency [Hz] per axis.
    phase : array_like, shape (6,)
        Phase per axis [rad].
    """

    def __init__(self, amplitude, frequency, phase=(0.0,) * 6):
        self.A = _vec6("amplitude", amplitude)
        self.f = _vec6("frequency", frequency, nonneg=True)
        self.phase = _vec6("phase", phase)

    def __call__(self, t):
        w = 2 * np.pi * self.f
        arg = w * t + self.phase
        return self.A * np.sin(arg), self.A * w * np.cos(arg)


class Chirp(GroundSignal):
    """Linear chirp from ``f0`` to ``f1`` over ``duration``, then constant ``f1``.

    Parameters
    ----------
    amplitude : array_like, shape (6,)
        Amplitude per axis [m or rad].
    f0, f1 : float
        Start and end frequency of the sweep [Hz].
    duration : float
        Sweep duration [s].
    """

    def __init__(self, amplitude, f0=0.5, f1=100.0, duration=10.0):
        self.A = _vec6("amplitude", amplitude)
        for name, v in (("chirp_f0", f0), ("chirp_f1", f1)):
            if not (np.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} must be >= 0 Hz, got {v!r}")
        if not (np.isfinite(duration) and duration > 0):
            raise ParameterError(f"chirp_duration must be > 0 s, got {duration!r}")
        self.f0, self.f1, self.T = float(f0), float(f1), float(duration)

    def __call__(self, t):
        t = float(t)
        k = (self.f1 - self.f0) / self.T
        tc = min(t, self.T)
        theta = 2 * np.pi * (self.f0 * tc + 0.5 * k * tc * tc + self.f1 * max(t - self.T, 0.0))
        freq = self.f0 + k * tc
        return self.A * np.sin(theta), self.A * 2 * np.pi * freq * np.cos(theta)


class VCFloor(GroundSignal):
    """Floor vibration at a vibration-criterion class, synthesised per band.

    In each one-third-octave band from 1 to 80 Hz, ``n_per_band`` sinusoids
    at log-uniform random frequencies inside the band with random phases
    carry together the class's RMS velocity (flat in velocity). Vertical
    ``z_b`` gets the full level, ``x_b`` and ``y_b`` the ``horizontal_fraction``
    of it, the rotations none. A raised-cosine fade-in over ``fade_time``
    avoids a start-up transient; the rate is the exact derivative throughout.

    Parameters
    ----------
    vc_class : str
        Vibration criterion class of the floor (VC-A ... VC-G, ISO-OR).
    horizontal_fraction : float
        Horizontal level as a fraction of the vertical one.
    seed : int
        Seed of the random phases.
    n_per_band : int
        Sinusoids per one-third-octave band.
    fade_time : float
        Fade-in time [s].
    """

    def __init__(self, vc_class="VC-A", horizontal_fraction=0.3, seed=0, n_per_band=4,
                 fade_time=1.0):
        if vc_class not in VC_CLASSES:
            raise ParameterError(f"vc_class must be one of {sorted(VC_CLASSES)}, "
                                 f"got {vc_class!r}")
        if not (np.isfinite(horizontal_fraction) and horizontal_fraction >= 0):
            raise ParameterError(
                f"horizontal_fraction must be >= 0, got {horizontal_fraction!r}")
        if not (np.isfinite(fade_time) and fade_time >= 0):
            raise ParameterError(f"fade_time must be >= 0 s, got {fade_time!r}")
        self.vc_class, self.fade = vc_class, float(fade_time)
        rng = np.random.default_rng(int(seed))
        _, lo, hi = third_octave_bands()
        n = int(n_per_band)
        f = np.exp(rng.uniform(np.log(np.repeat(lo, n)), np.log(np.repeat(hi, n))))
        self.w = 2 * np.pi * f                                  # (nb*n,)
        self.phase = rng.uniform(0, 2 * np.pi, size=(3, f.size))
        vel = VC_CLASSES[vc_class] * np.sqrt(2.0 / n)            # per-sinusoid amplitude
        self.vamp = vel * np.array([horizontal_fraction, horizontal_fraction, 1.0])

    def __call__(self, t):
        t = float(t)
        arg = self.w * t + self.phase                            # (3, m)
        q3 = (self.vamp[:, None] / self.w * np.sin(arg)).sum(axis=1)
        v3 = (self.vamp[:, None] * np.cos(arg)).sum(axis=1)
        if self.fade > 0.0:
            u, du = _raised_cosine(np.array(t), 0.0, self.fade)
            q3, v3 = u * q3, u * v3 + du * q3
        q, dq = np.zeros(6), np.zeros(6)
        q[:3], dq[:3] = q3, v3
        return q, dq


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

    def __call__(self, t):
        t = float(t)
        tk = self.t
        # a knot within STEP_TIME_TOL counts as reached, as an ideal step does: masters
        # compute t_k + h in floating point, and the rate jumps at a knot
        if t < tk[0] - STEP_TIME_TOL or t >= tk[-1] - STEP_TIME_TOL:
            k = 0 if t < tk[0] else tk.size - 1
            q = self.q[k].copy()
            dq = np.where(self.rate_only, self.vel[k], 0.0)
            return q, dq
        j = int(np.searchsorted(tk, t + STEP_TIME_TOL, side="right")) - 1
        tau = t - tk[j]
        h = tk[j + 1] - tk[j]
        q = self.q[j] + self.slope[j] * tau
        dq = self.slope[j].copy()
        if self.rate_only.any():
            v0, v1 = self.vel[j], self.vel[j + 1]
            a = (v1 - v0) / h
            qr = self.q[j] + v0 * tau + 0.5 * a * tau * tau
            q = np.where(self.rate_only, qr, q)
            dq = np.where(self.rate_only, v0 + a * tau, dq)
        return q, dq


def _vec6(name, value, nonneg=False):
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ParameterError(f"{name} must have 6 entries (one per axis), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    if nonneg and np.any(arr < 0):
        raise ParameterError(f"{name} must be >= 0, got {arr.tolist()}")
    return arr


def make_ground_signal(mode: str, **p) -> GroundSignal:
    """Build the signal of a source ``mode`` from the source FMU's parameter values.

    Parameters
    ----------
    mode : str
        ``steps``, ``sine``, ``chirp``, ``vc`` or ``table``.
    """
    if mode == "steps":
        return Steps(p["step_time"], p["step_amplitude"], p["rise_time"])
    if mode == "sine":
        return Sine(p["amplitude"], p["frequency"], p["phase"])
    if mode == "chirp":
        return Chirp(p["amplitude"], p["chirp_f0"], p["chirp_f1"], p["chirp_duration"])
    if mode == "vc":
        return VCFloor(p["vc_class"], p["horizontal_fraction"], p["seed"])
    if mode == "table":
        return Table(p["table_file"])
    raise ParameterError(f"mode must be one of {list(MODES)}, got {mode!r}")
