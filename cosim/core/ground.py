"""Ground-motion signals for the source FMU: steps, sine, chirp, VC-class floor, table."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .ground_base import GROUND_NAMES, SOURCE_ROWS, STEP_TIME_TOL, GroundSignal, coming_times
from .ground_base import raised_cosine as _raised_cosine
from .ground_base import vec6 as _vec6
from .ground_table import Table

__all__ = ["PAPER_STEPS", "step_schedule", "GroundSignal", "Steps", "Sine", "Chirp",
           "VCFloor", "Table", "VC_CLASSES", "GROUND_NAMES", "third_octave_bands",
           "make_ground_signal", "MODES", "STEP_TIME_TOL", "SOURCE_ROWS", "coming_times"]

#: Fig. 4: 0.01 m or 0.01 rad in x, y, z, phi_x, phi_y, phi_z at t = 1..6 s.
PAPER_STEPS = tuple((float(i + 1), i, 0.01) for i in range(6))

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

    def block(self, t):
        t = np.asarray(t, dtype=float)[:, None]
        if self.rise_time == 0.0:
            return self.amplitude * (t >= self.time - STEP_TIME_TOL), np.zeros((t.size, 6))
        u, du = _raised_cosine(t, self.time, self.rise_time)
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

    def block(self, t):
        w = 2 * np.pi * self.f
        arg = w * np.asarray(t, dtype=float)[:, None] + self.phase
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

    def block(self, t):
        t = np.asarray(t, dtype=float)
        k = (self.f1 - self.f0) / self.T
        tc = np.minimum(t, self.T)
        theta = 2 * np.pi * (self.f0 * tc + 0.5 * k * tc * tc
                             + self.f1 * np.maximum(t - self.T, 0.0))
        freq = (self.f0 + k * tc)[:, None]
        return (self.A * np.sin(theta)[:, None],
                self.A * 2 * np.pi * freq * np.cos(theta)[:, None])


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
        self._qamp = self.vamp[:, None] / self.w                 # (3, m)

    def block(self, t, chunk: int = 64):
        t = np.asarray(t, dtype=float)
        q, dq = np.zeros((t.size, 6)), np.zeros((t.size, 6))
        for i in range(0, t.size, chunk):      # (chunk, 3, m) at a time: in the cache
            tc = t[i:i + chunk]
            arg = (self.w * tc[:, None])[:, None, :] + self.phase       # (n, 3, m)
            q3 = (self._qamp * np.sin(arg)).sum(axis=2)
            v3 = (self.vamp[:, None] * np.cos(arg)).sum(axis=2)
            if self.fade > 0.0:
                u, du = _raised_cosine(tc, 0.0, self.fade)
                u, du = u[:, None], du[:, None]
                q3, v3 = u * q3, u * v3 + du * q3
            q[i:i + chunk, :3], dq[i:i + chunk, :3] = q3, v3
        return q, dq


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
