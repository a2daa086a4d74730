"""The sampled loop as the FMUs run it, with its inputs and outputs: responses and decoupling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.discretize import PlantDiscretizer
from ..core.gains import GainSet
from ..core.model import AvisModel
from .defaults import FAST_POLE_RADIUS

__all__ = ["SampledSystem", "sampled_system", "sampled_poles", "sampled_freqresp", "lever_arms",
           "normalised", "worst_sampled_decoupling", "sampled_transmissibility"]


@dataclass(frozen=True)
class SampledSystem:
    """The co-simulated loop at step ``h`` as one discrete-time system.

    State ``s = [z; q_e; v; U_1 .. U_N]``: the plant FMU's ``z = [q; w]``
    (``w = dq - M^-1 D q_b``) and ``q_e``, the ground pose at the end of its last
    ramp; the integrators; the commands in flight, newest first. At ``t_k`` the
    controller reads ``Ŷ = q`` and ``V̂ = w + M^-1 D q_e`` (``R⁺ R = I``) and the
    ground ``(q_b, v_b)`` of ``t_k``, and computes ``U = -F [Ŷ; V̂] + G v + Kff [q_b;
    v_b]``, which the plant holds over ``[t_k+N, t_k+N+1)``::

        s+ = A s + Br r + Bq q_b + Bv v_b,   Y = Cy s,   U_applied = Cu s

    Parameters
    ----------
    h : float
        Step [s].
    delay : int
        Steps ``N`` from a sample to its force.
    A, Br, Bq, Bv : numpy.ndarray
        Transition and input matrices.
    Cy, Cu : numpy.ndarray
        Outputs: the pose and the generalised force the plant holds.
    """

    h: float
    delay: int
    A: np.ndarray
    Br: np.ndarray
    Bq: np.ndarray
    Bv: np.ndarray
    Cy: np.ndarray
    Cu: np.ndarray


def sampled_system(model: AvisModel, gains: GainSet, h: float, delay: int = 1,
                   gain: float = 1.0, feedforward: bool | None = None,
                   discretizer: PlantDiscretizer | None = None) -> SampledSystem:
    """Build :class:`SampledSystem` from the plant FMU's own step maps.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The controller.
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to the force it gives (>= 1; the controller FMU has 1).
    gain : float
        Uniform actuator gain (the gain margin's factor).
    feedforward : bool, optional
        Whether ``Kff`` acts (default: the set's own).
    discretizer : PlantDiscretizer, optional
        A cache of step maps.
    """
    if int(delay) != delay or delay < 1:
        raise ValueError(f"delay must be an integer >= 1 [steps], got {delay!r}")
    delay = int(delay)
    d = (discretizer or PlantDiscretizer(model))(h)
    GU = d.Gf @ np.array(model.Ba_pinv)              # generalised force -> plant
    Lw = np.array(model.ground_velocity_gain)
    ff = gains.feedforward if feedforward is None else feedforward
    Kff = gains.Kff if ff else np.zeros((6, 12))
    F, G = gains.F, gains.G
    n = 24 + 6 * delay
    iz, ie, iv, iu = slice(0, 12), slice(12, 18), slice(18, 24), slice(24, 30)
    A = np.zeros((n, n))
    A[iz, iz] = d.Phi
    A[iz, n - 6:] = gain * GU
    A[iv, :6] = -h * np.eye(6)
    A[iv, iv] = np.eye(6)
    # U_1+ = -Fq q - Fv (w + Lw q_e) + G v + Kff [q_b; v_b]
    A[iu, :6] = -F[:, :6]
    A[iu, 6:12] = -F[:, 6:]
    A[iu, ie] = -F[:, 6:] @ Lw
    A[iu, iv] = G
    for i in range(1, delay):
        A[24 + 6 * i:30 + 6 * i, 18 + 6 * i:24 + 6 * i] = np.eye(6)
    Br = np.zeros((n, 6))
    Br[iv] = h * np.eye(6)
    Bq = np.zeros((n, 6))
    Bq[iz], Bq[ie], Bq[iu] = d.Gq, np.eye(6), Kff[:, :6]
    Bv = np.zeros((n, 6))
    Bv[iz], Bv[ie], Bv[iu] = d.Gv, h * np.eye(6), Kff[:, 6:]
    Cy = np.zeros((6, n))
    Cy[:, :6] = np.eye(6)
    Cu = np.zeros((6, n))
    Cu[:, n - 6:] = np.eye(6)
    return SampledSystem(float(h), delay, A, Br, Bq, Bv, Cy, Cu)


def sampled_poles(sys: SampledSystem):
    """``(z, decay, damping)``: the loop's eigenvalues, the smallest decay rate
    ``-ln|z| / h`` [rad/s] over all of them, and the least equivalent damping
    ``-Re s / |s|``, ``s = ln(z) / h``, over those outside
    :data:`~cosim.design.defaults.FAST_POLE_RADIUS` (1 if none is).

    Parameters
    ----------
    sys : SampledSystem
        The loop.
    """
    z = np.linalg.eigvals(sys.A)
    r = np.abs(z)
    decay = float(-np.log(r.max()) / sys.h) if r.max() > 0 else float("inf")
    slow = z[r > FAST_POLE_RADIUS]
    s = np.log(slow.astype(complex)) / sys.h
    return z, decay, float(np.min(-s.real / np.abs(s), initial=1.0))


def sampled_freqresp(sys: SampledSystem, freqs_hz, channel: str = "ground",
                     output: str = "Y") -> np.ndarray:
    """Frequency response at the samples, shape ``(nf, 6, 6)``, ``z = exp(j w h)``.

    It is the steady state only of a stable loop (check its spectral radius first).

    ``channel="ground"``: from the ground pose with ``v_b = j w q_b`` (the FMUs'
    ramp); ``"r"``: from the references. ``output`` is ``"Y"`` (pose) or ``"U"``
    (the generalised force the plant holds).

    Parameters
    ----------
    sys : SampledSystem
        The loop.
    freqs_hz : array_like
        Frequencies [Hz], up to the Nyquist frequency ``1 / (2 h)``.
    channel : str
        ``"ground"`` or ``"r"``.
    output : str
        ``"Y"`` or ``"U"``.
    """
    w = 2 * np.pi * np.asarray(freqs_hz, float)
    z = np.exp(1j * w * sys.h)
    n = sys.A.shape[0]
    if channel == "ground":
        rhs = sys.Bq[None] + 1j * w[:, None, None] * sys.Bv[None]
    elif channel == "r":
        rhs = np.broadcast_to(sys.Br.astype(complex), (w.size, n, 6))
    else:
        raise ValueError(f"channel must be 'ground' or 'r', got {channel!r}")
    C = {"Y": sys.Cy, "U": sys.Cu}[output]
    X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - sys.A[None], rhs)
    return C[None] @ X


def lever_arms(model: AvisModel) -> np.ndarray:
    """Characteristic length per axis [m]: 1 for the translations, the radius of
    gyration ``sqrt(J_ii / m)`` for the rotations.

    A rotation times its lever arm is the motion of a point at the radius of
    gyration, in metres: the unit in which the decoupling ratios compare a tilt with
    a translation.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    M = np.diag(model.M)
    return np.concatenate([np.ones(3), np.sqrt(M[3:] / M[0])])


def normalised(H, arms) -> np.ndarray:
    """``H_ij L_i / L_j``: outputs and inputs in metres at the lever arms ``L``.

    Parameters
    ----------
    H : numpy.ndarray, shape (nf, 6, 6)
        A response from pose-like inputs to pose outputs (m or rad each).
    arms : array_like, shape (6,)
        :func:`lever_arms`.
    """
    L = np.asarray(arms, float)
    return H * (L[:, None] / L[None, :])[None]


def _ratio(H) -> np.ndarray:
    """Worst off-diagonal over the diagonal of its column, per frequency."""
    mag = np.abs(H)
    diag = np.diagonal(mag, axis1=1, axis2=2)
    off = mag.copy()
    idx = np.arange(mag.shape[1])
    off[:, idx, idx] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return (off.max(axis=1) / diag).max(axis=1)


def worst_sampled_decoupling(sys: SampledSystem, arms, channel: str, f_max: float,
                             f_min: float = 0.01, n: int = 400,
                             peaks: int = 4) -> tuple[float, float]:
    """Worst unit-normalised off-diagonal/diagonal ratio over ``[f_min, f_max]``.

    A log grid of ``n`` points, then a bounded scalar search between the grid
    neighbours of each of the ``peaks`` largest local maxima (a narrow peak
    between two points is not missed). Returns ``(ratio, frequency_hz)``.

    Parameters
    ----------
    sys : SampledSystem
        The loop.
    arms : array_like
        :func:`lever_arms`.
    channel : str
        ``"ground"`` or ``"r"``.
    f_max, f_min : float
        The band [Hz] (``f_max`` at most the Nyquist frequency).
    n : int
        Grid points.
    peaks : int
        Local maxima refined.
    """
    from scipy.optimize import minimize_scalar

    def ratio(f):
        return _ratio(normalised(sampled_freqresp(sys, f, channel), arms))

    f = np.geomspace(f_min, f_max, n)
    r = ratio(f)
    if not np.all(np.isfinite(r)):
        k = int(np.argmax(~np.isfinite(r)))
        return float("inf"), float(f[k])
    is_peak = np.r_[r[0] >= r[1], (r[1:-1] >= r[:-2]) & (r[1:-1] >= r[2:]), r[-1] >= r[-2]]
    cand = np.flatnonzero(is_peak)
    cand = cand[np.argsort(r[cand])[::-1][:peaks]]
    best, f_best = float(r.max()), float(f[np.argmax(r)])
    lf = np.log10(f)
    for k in cand:
        lo, hi = lf[max(k - 1, 0)], lf[min(k + 1, n - 1)]
        res = minimize_scalar(lambda x: -ratio([10.0 ** x])[0], bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-9})
        if -res.fun > best:
            best, f_best = float(-res.fun), float(10.0 ** res.x)
    return best, f_best


def sampled_transmissibility(model: AvisModel, gains: GainSet, h: float, freqs_hz,
                             delay: int = 1) -> np.ndarray:
    """``q_b -> Y`` of the sampled loop, shape ``(nf, 6, 6)`` (m/m, rad/rad, ...).

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The controller (its feedforward as set).
    h : float
        Controller step [s].
    freqs_hz : array_like
        Frequencies [Hz].
    delay : int
        Steps of delay.
    """
    return sampled_freqresp(sampled_system(model, gains, h, delay), freqs_hz, "ground")
