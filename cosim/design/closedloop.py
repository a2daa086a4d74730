"""Closed-loop state-space models (continuous and sampled-data) and their frequency responses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.gains import GainSet
from ..core.model import AvisModel

__all__ = ["worst_decoupling", "ClosedLoop", "closed_loop", "open_loop", "performance_channel",
           "ground_disturbance", "freqresp", "decoupling_ratio", "time_scaled"]


@dataclass(frozen=True)
class ClosedLoop:
    """Continuous closed loop with state ``[X; v]`` (18) or ``X`` (12, open loop).

    ``dx/dt = A x + Br r + Bq q_b + Bv dq_b``, ``Y = Cy x``,
    ``U = Cu x + Du_q q_b + Du_v dq_b``.

    Parameters
    ----------
    A : numpy.ndarray
        State matrix of the loop.
    Br, Bq, Bv : numpy.ndarray
        Input matrices of the references, the ground pose and the ground rate.
    Cy, Cu : numpy.ndarray
        Output matrices of the pose and of the generalised forces.
    Du_q, Du_v : numpy.ndarray
        Feedthrough of the ground pose and rate into the forces (feedforward).
    """

    A: np.ndarray
    Br: np.ndarray
    Bq: np.ndarray
    Bv: np.ndarray
    Cy: np.ndarray
    Cu: np.ndarray
    Du_q: np.ndarray
    Du_v: np.ndarray

    def ground_ss(self):
        """Proper realisation from ``q_b`` (with ``dq_b = s q_b``) to ``Y``.

        ``(sI-A)^-1 (Bq + s Bv) = (sI-A)^-1 (Bq + A Bv) + Bv``, and ``Cy Bv = 0``.
        """
        return self.A, self.Bq + self.A @ self.Bv, self.Cy, self.Cy @ self.Bv


def open_loop(model: AvisModel) -> ClosedLoop:
    """The passive table (``U = 0``) in the same form.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    Bg = np.array(model.Bg)
    z = np.zeros((6, 12))
    return ClosedLoop(np.array(model.A), np.zeros((12, 6)), Bg[:, :6], Bg[:, 6:],
                      np.array(model.C), z, np.zeros((6, 6)), np.zeros((6, 6)))


def closed_loop(model: AvisModel, gains: GainSet, feedforward: bool = True) -> ClosedLoop:
    """Plant with ``U = -F X + G v + Kff [q_b; dq_b]`` and ``dv/dt = r - Y``.

    ``feedforward=False`` drops ``Kff`` (the controller is then Eq. 10).

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    feedforward : bool
        Whether the ground feedforward acts.
    """
    A, B, C, Bg = (np.array(x) for x in (model.A, model.B, model.C, model.Bg))
    F, G = gains.F, gains.G
    Kff = gains.Kff if feedforward else np.zeros((6, 12))
    Acl = np.block([[A - B @ F, B @ G], [-C, np.zeros((6, 6))]])
    Br = np.vstack([np.zeros((12, 6)), np.eye(6)])
    Bgc = np.vstack([Bg + B @ Kff, np.zeros((6, 12))])
    Cy = np.hstack([C, np.zeros((6, 6))])
    Cu = np.hstack([-F, G])
    return ClosedLoop(Acl, Br, Bgc[:, :6], Bgc[:, 6:], Cy, Cu, Kff[:, :6], Kff[:, 6:])


def ground_disturbance(model: AvisModel) -> np.ndarray:
    """``Bw`` (12x12) of ``dX/dt`` for the ground disturbance ``w = [e; Ω⁻¹ de]``.

    The ground acts through the springs and the dampers, ``M ddq = ... + K e +
    D de``, cross terms included (``x_b -> phi_y``, ``y_b -> phi_x``). The rate enters
    scaled by ``Ω = diag(K_ii / D_ii)``, each axis's damper corner (22.6 Hz with
    Table 1): below it the spring path dominates, above it the damper path, which
    drives the force peak of an ideal ground step. Both parts are treated as
    independent inputs, so a bound on this channel bounds the response to any
    ground motion with ``|e|^2 + |de / Ω|^2`` bounded.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    K, D, Minv = np.array(model.K), np.array(model.D), np.array(model.Minv)
    dK, dD = np.diag(K), np.diag(D)
    corner = np.where(dD > 0, dK / np.where(dD > 0, dD, 1.0), 1.0)
    return np.vstack([np.zeros((6, 12)), np.hstack([Minv @ K, Minv @ D @ np.diag(corner)])])


def performance_channel(model: AvisModel, gains: GainSet, effort_weight: float,
                        effort_corner: float):
    """Continuous closed loop from the ground disturbance ``w`` to ``z`` (the LMI's channel).

    ``w = [e; Ω⁻¹ de]`` is the ground motion through the springs and the dampers
    (:func:`ground_disturbance`). ``z = [Y; rho W(s) diag(K)^-1 U]`` with the
    high-pass ``W(s) = s / (s + a)``, ``a = effort_corner`` [rad/s]: the pose and the
    transient actuator effort in units of the passive stiffness. The static force that
    integral action needs against a constant ``e`` is the same for every design, so
    it is not weighed; weighed, it would decide the norm at DC for all of them alike.
    Feedforward does not enter. The state is ``[X; v; zeta]`` with the filter
    ``zeta' = -a zeta + diag(K)^-1 U``. Returns ``(A, Bw, Cz)``.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    effort_weight : float
        ``rho``, the weight on the effort.
    effort_corner : float
        Corner of the effort's high-pass [rad/s].
    """
    Kdi = np.diag(1.0 / np.diag(model.K))
    cl = closed_loop(model, gains, feedforward=False)
    a = float(effort_corner)
    A = np.block([[cl.A, np.zeros((18, 6))], [Kdi @ cl.Cu, -a * np.eye(6)]])
    Bw = np.vstack([ground_disturbance(model), np.zeros((12, 12))])
    Cz = np.block([[cl.Cy, np.zeros((6, 6))],
                   [effort_weight * Kdi @ cl.Cu, -effort_weight * a * np.eye(6)]])
    return A, Bw, Cz


def time_scaled(A, B, C, T, omega_s):
    """Realisation in scaled state ``T x`` and time ``omega_s t``; same H-inf norm.

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The state space.
    T : numpy.ndarray
        State scaling.
    omega_s : float
        Time scale [rad/s].
    """
    Ti = np.linalg.inv(T)
    return T @ A @ Ti / omega_s, T @ B / omega_s, C @ Ti


def freqresp(A, B, C, D=None, freqs_hz=None, B1=None) -> np.ndarray:
    """Frequency response ``C (jwI - A)^-1 (B + jw B1) + D``, shape (nf, ny, nu).

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The state space.
    D : numpy.ndarray, optional
        Feedthrough.
    freqs_hz : array_like
        Frequencies [Hz].
    B1 : numpy.ndarray, optional
        Input matrix of the derivative of the input.
    """
    w = 2j * np.pi * np.asarray(freqs_hz, float)
    n = A.shape[0]
    rhs = B[None, :, :] + (0 if B1 is None else w[:, None, None] * B1[None, :, :])
    X = np.linalg.solve(w[:, None, None] * np.eye(n)[None] - A[None], rhs)
    H = C[None] @ X
    if D is not None:
        H = H + D[None]
    return H


def decoupling_ratio(H) -> tuple[float, float]:
    """Worst ``max_{i!=j} |H_ij| / |H_jj|`` over frequency and input column ``j``.

    Returns ``(ratio, frequency_index)``.

    Parameters
    ----------
    H : numpy.ndarray, shape (nf, n, n)
        A frequency response.
    """
    mag = np.abs(H)
    diag = np.diagonal(mag, axis1=1, axis2=2)           # (nf, n)
    off = mag.copy()
    idx = np.arange(mag.shape[1])
    off[:, idx, idx] = 0.0
    ratio = off.max(axis=1) / diag                       # per column j
    k = np.unravel_index(np.argmax(ratio), ratio.shape)
    return float(ratio[k]), int(k[0])


def _ratio_at(A, B, C, D, B1, f) -> float:
    return decoupling_ratio(freqresp(A, B, C, D, freqs_hz=[f], B1=B1))[0]


def worst_decoupling(A, B, C, D=None, band=(0.01, 1000.0), n=600, B1=None,
                     peaks=6) -> tuple[float, float]:
    """The worst :func:`decoupling_ratio` over the band, refined at its peaks.

    A log grid of ``n`` points finds the local maxima; each of the ``peaks`` largest
    is then refined by a bounded scalar search between its grid neighbours, so that
    a narrow resonance between two grid points is not missed. Returns
    ``(ratio, frequency_hz)``.

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The state space.
    D : numpy.ndarray, optional
        Feedthrough.
    band : (float, float)
        Frequency band [Hz].
    n : int
        Points of the log grid.
    B1 : numpy.ndarray, optional
        Input matrix of the derivative of the input.
    peaks : int
        How many of the grid's largest local maxima are refined.
    """
    from scipy.optimize import minimize_scalar

    f = np.logspace(np.log10(band[0]), np.log10(band[1]), n)
    H = freqresp(A, B, C, D, freqs_hz=f, B1=B1)
    mag = np.abs(H)
    diag = np.diagonal(mag, axis1=1, axis2=2)
    off = mag.copy()
    idx = np.arange(mag.shape[1])
    off[:, idx, idx] = 0.0
    r = (off.max(axis=1) / diag).max(axis=1)            # worst column, per frequency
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
        res = minimize_scalar(lambda x: -_ratio_at(A, B, C, D, B1, 10.0 ** x),
                              bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        if -res.fun > best:
            best, f_best = float(-res.fun), float(10.0 ** res.x)
    return best, f_best
