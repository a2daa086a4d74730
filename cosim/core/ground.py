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
    avoids a start-up transient.

    The multisine is sampled at the nodes ``t_j = j NODE_STEP`` (2 kHz; ``j`` any integer),
    pose and exact rate, and between two nodes the signal is the cubic Hermite interpolant
    of those: C1, its rate the interpolant's exact derivative (times the fade, by the
    product rule). Its distance to the multisine, per sinusoid of amplitude ``A`` and
    angular frequency ``w``, is at most ``A (w D)^4 / 384`` in pose and
    ``A w sqrt(3) (w D)^3 / 216`` in rate (``D = NODE_STEP``): at the top band's upper
    edge (89 Hz) 1.6e-5 and 1.8e-4 of that sinusoid (:meth:`hermite_bound`). The nodes
    are evaluated ``NODE_BLOCK`` at a time in blocks aligned at fixed indices, each as
    one complex matrix product, so that a node's value depends on its index only and a
    time's value is the same bits in any block of times.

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

    #: Time between two nodes [s].
    NODE_STEP = 5e-4
    #: Nodes per node block (the blocks start at the node indices ``b NODE_BLOCK``).
    NODE_BLOCK = 1024
    #: Node blocks kept.
    CACHED_BLOCKS = 4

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
        # [sin | cos](w_m k D): a node block's offsets from its first node, multiplied by
        # rows of at most 2^17 / 12 m: OpenBLAS runs a product that small in this thread
        # (a threaded one on a busy machine costs a hundred times more)
        wk = np.outer(np.arange(self.NODE_BLOCK) * self.NODE_STEP, self.w)
        self._SC = np.concatenate([np.sin(wk), np.cos(wk)], axis=1)        # (B, 2m)
        self._rows = 1 << max(0, (2 ** 17 // (12 * f.size)).bit_length() - 1)
        self._cache = ()                       # ((b, intervals), ...), replaced whole (threads)
        self._node_cache = ()

    def hermite_bound(self):
        """The bound of the distance to the multisine, per axis x, y, z: ``(pose, rate)``
        [m, m/s], the sums over the sinusoids of the class docstring's bounds."""
        wd = self.w * self.NODE_STEP
        return ((self._qamp * wd ** 4 / 384).sum(axis=1),
                (self.vamp[:, None] * np.sqrt(3) / 216 * wd ** 3).sum(axis=1))

    def nodes(self, b: int) -> np.ndarray:
        """Node block ``b``: pose and rate x, y, z (``NODE_BLOCK x 6``) of the multisine at
        the nodes ``j = b NODE_BLOCK ... (b + 1) NODE_BLOCK - 1``, the same bits each time.

        Parameters
        ----------
        b : int
            The block's index (negative before 0).
        """
        t0 = float(b * self.NODE_BLOCK) * self.NODE_STEP
        psi = self.w * t0 + self.phase                                      # (3, m)
        c, sn = np.cos(psi), np.sin(psi)
        qa, va = self._qamp, self.vamp[:, None]
        M = np.concatenate([np.concatenate([qa * c, qa * sn], axis=1),
                            np.concatenate([-va * sn, va * c], axis=1)]).T   # (2m, 6)
        r = self._rows
        return np.concatenate([self._SC[i:i + r] @ M for i in range(0, self.NODE_BLOCK, r)])

    def _nodes_cached(self, b: int) -> np.ndarray:
        """:meth:`nodes`, the last two blocks kept (an interval block needs the next's
        first node)."""
        for bb, arr in self._node_cache:
            if bb == b:
                return arr
        arr = self.nodes(b)
        self._node_cache = ((b, arr),) + self._node_cache[:1]
        return arr

    def _intervals(self, b: int) -> np.ndarray:
        """The Hermite polynomials of the intervals ``[t_j, t_j+1]`` of node block ``b``
        (``NODE_BLOCK x 24``): the coefficients of ``s^0 ... s^3`` (``t = t_j + s D``), six
        columns each, pose x, y, z then rate x, y, z: ``q0, D v0, c2, c3`` and ``v0,
        2 c2 / D, 3 c3 / D, 0``; the last interval's end is the next block's first node."""
        for bb, arr in self._cache:
            if bb == b:
                return arr
        D = self.NODE_STEP
        n = self._nodes_cached(b)
        n1 = np.concatenate([n[1:], self._nodes_cached(b + 1)[:1]])
        q0, v0 = n[:, :3], n[:, 3:]
        d, a1, v1 = n1[:, :3] - q0, D * v0, D * n1[:, 3:]
        c2, c3 = 3.0 * d - (2.0 * a1 + v1), (a1 + v1) - 2.0 * d
        arr = np.concatenate([q0, v0, a1, 2.0 * c2 / D, c2, 3.0 * c3 / D, c3,
                              np.zeros_like(c3)], axis=1)
        self._cache = ((b, arr),) + self._cache[:self.CACHED_BLOCKS - 1]
        return arr

    def stream_rows(self, keys) -> np.ndarray:
        t = np.asarray(keys, dtype=float)
        B = self.NODE_BLOCK
        x = t / self.NODE_STEP
        j = np.floor(x)
        s = (x - j)[:, None]
        j = j.astype(np.int64)
        jb = j // B
        lo, hi = (int(jb.min()), int(jb.max())) if t.size else (0, 0)
        if hi - lo < self.CACHED_BLOCKS:
            blocks, at = range(lo, hi + 1), jb - lo
        else:                                  # far apart times: only the blocks used
            blocks = np.unique(jb)
            at = np.searchsorted(blocks, jb)
        c = self._intervals(lo) if hi == lo else np.concatenate(
            [self._intervals(int(b)) for b in blocks])
        c = c[at * B + (j - jb * B)]
        y = c[:, 0:6] + s * (c[:, 6:12] + s * (c[:, 12:18] + s * c[:, 18:24]))
        rows = np.zeros((t.size, 12))
        rows[:, 0:3], rows[:, 6:9] = y[:, :3], y[:, 3:]
        fading = t < self.fade                 # the fade-in (product rule), a point at a time
        if self.fade > 0.0 and fading.any():
            u, du = _raised_cosine(t[fading], 0.0, self.fade)
            u, du = u[:, None], du[:, None]
            q3, v3 = y[fading, :3], y[fading, 3:]
            rows[fading, 0:3], rows[fading, 6:9] = u * q3, u * v3 + du * q3
        return rows

    def block(self, t):
        rows = self.stream_rows(t)
        return rows[:, :6], rows[:, 6:]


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
