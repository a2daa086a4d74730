"""One noninteracting chain on its sampled loop: step maps, responses, steps and requirements."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .defaults import DELAY_MARGIN_TARGET, FAST_POLE_RADIUS, GAIN_PROBES
from .propagate import trajectory_blocks

__all__ = ["Chain", "chain_plant", "chain_loop", "chain_response", "chain_step_peak",
           "chain_reference_step", "chain_checks"]


@dataclass(frozen=True)
class Chain:
    """One decoupled axis: ``m ddy = -k (y - e) - c (dy - de) + U``.

    Parameters
    ----------
    m : float
        Mass or inertia of the axis [kg or kg m^2].
    k : float
        Its stiffness to the ground [N/m or N m/rad].
    c : float
        Its damping to the ground [N s/m or N m s/rad].
    """

    m: float
    k: float
    c: float


def chain_plant(chain: Chain, h: float):
    """``(Phi, Gam, Gq, Gv)`` of one step of the axis in ``[y; w]``, ``w = dy - (c/m) e``.

    Exact for the force ``U`` held and the ground ramped, ``e(t) = e_k + de_k t``
    (the plant FMU's discretisation, one axis): ``x+ = Phi x + Gam U + Gq e_k +
    Gv de_k``.

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    """
    m, k, c = chain.m, chain.k, chain.c
    S = np.zeros((5, 5))
    S[:2, :2] = [[0.0, 1.0], [-k / m, -c / m]]
    S[1, 2] = 1.0 / m
    S[:2, 3] = [c / m, k / m - (c / m) ** 2]
    S[3, 4] = 1.0
    T = expm(S * h)
    return T[:2, :2], T[:2, 2], T[:2, 3], T[:2, 4]


def chain_loop(chain: Chain, h: float, gains, delay: int, beta: float = 1.0,
               plant=None) -> np.ndarray:
    """Transition matrices of the sampled axis loop, one per row of ``gains``.

    State ``[y; w; v; u_1 .. u_N]`` (``N = delay`` >= 1, ``u_1`` the newest command):
    the controller samples ``y``, ``dy`` and ``v`` at ``t_k`` and computes
    ``u = -Fq y - Fv dy + G v``, which the plant holds over ``[t_k+N, t_k+N+1)``
    times ``beta``; ``v+ = v - h y`` (forward Euler, ``r = 0``).

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    gains : array_like, shape (b, 3) or (3,)
        ``(Fq, Fv, G)`` per candidate.
    delay : int
        Steps from a sample to the force it gives (>= 1).
    beta : float
        Uniform actuator gain.
    plant : tuple, optional
        :func:`chain_plant` at ``h``, if already computed.
    """
    g = np.atleast_2d(np.asarray(gains, float))
    Phi, Gam, _, _ = chain_plant(chain, h) if plant is None else plant
    n = 3 + delay
    M = np.zeros((g.shape[0], n, n))
    M[:, :2, :2] = Phi
    M[:, :2, n - 1] = beta * Gam
    M[:, 2, 0] = -h
    M[:, 2, 2] = 1.0
    M[:, 3, 0], M[:, 3, 1], M[:, 3, 2] = -g[:, 0], -g[:, 1], g[:, 2]
    for i in range(1, delay):
        M[:, 3 + i, 2 + i] = 1.0
    return M


def chain_response(chain: Chain, h: float, gains, delay: int, freqs_hz, plant=None):
    """``(T, U)``: the sampled axis loop's response to its own ground motion.

    ``T = y / e`` (the transmissibility) and ``U / e`` (the applied force), at the
    samples, for ``e_k = exp(j w t_k)`` and ``de_k = j w e_k`` ramped between them as
    the plant FMU does; the rate the controller reads is ``w + (c/m) e_end`` with
    ``e_end = e_k-1 + h de_k-1``, the ground pose at the end of the last ramp.
    Shapes ``(b, nf)``.

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    gains : array_like, shape (b, 3) or (3,)
        ``(Fq, Fv, G)`` per candidate.
    delay : int
        Steps of delay (>= 1).
    freqs_hz : array_like
        Frequencies [Hz].
    plant : tuple, optional
        :func:`chain_plant` at ``h``.
    """
    g = np.atleast_2d(np.asarray(gains, float))
    plant = chain_plant(chain, h) if plant is None else plant
    _, _, Gq, Gv = plant
    M = chain_loop(chain, h, g, delay, plant=plant)
    n = M.shape[1]
    w = 2 * np.pi * np.asarray(freqs_hz, float)
    z = np.exp(1j * w * h)
    rhs = np.zeros((g.shape[0], w.size, n), complex)
    rhs[:, :, :2] = (Gq[None, :] + 1j * w[:, None] * Gv[None, :])[None]
    rhs[:, :, 3] = -g[:, [1]] * (chain.c / chain.m) * ((1 + 1j * w * h) / z)[None]
    A = z[None, :, None, None] * np.eye(n) - M[:, None]
    x = np.linalg.solve(A, rhs[..., None])[..., 0]
    return x[:, :, 0], x[:, :, n - 1]


def chain_step_peak(chain: Chain, h: float, gains, delay: int, duration: float,
                    plant=None) -> np.ndarray:
    """Peak ``|U| / k`` of the sampled axis loop for a unit ideal ground step, per candidate.

    The ground steps from 0 to 1 at ``t_0`` (``de = 0``): the plant's state is
    continuous and the damper's impulse acts over the first step; the rate the
    controller reads jumps at ``t_1`` (``e_end``). Simulated for ``duration`` [s].

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    gains : array_like, shape (b, 3)
        ``(Fq, Fv, G)`` per candidate.
    delay : int
        Steps of delay (>= 1).
    duration : float
        Length of the response [s].
    plant : tuple, optional
        :func:`chain_plant` at ``h``.
    """
    g = np.atleast_2d(np.asarray(gains, float))
    plant = chain_plant(chain, h) if plant is None else plant
    M = chain_loop(chain, h, g, delay, plant=plant)
    b, n = M.shape[0], M.shape[1]
    # x_1 = [Gq; 0; 0 ...] (at t_0 the controller read 0), then x+ = M x + kick with
    # kick = [Gq; 0; -Fv (c/m) ...]: from t_1 on the controller reads e_end = 1
    Ma = np.zeros((b, n + 1, n + 1))
    Ma[:, :n, :n] = M
    Ma[:, :2, n] = plant[2]
    Ma[:, 3, n] = -g[:, 1] * chain.c / chain.m
    Ma[:, n, n] = 1.0
    x1 = np.zeros((b, n + 1))
    x1[:, :2] = plant[2]
    x1[:, n] = 1.0
    peak = np.zeros(b)
    for _, X in trajectory_blocks(Ma, x1, int(np.ceil(duration / h)) + delay):
        np.maximum(peak, np.abs(X[:, :, n - 1]).max(axis=0), out=peak)
    return peak / chain.k


def chain_reference_step(chain: Chain, h: float, gains, delay: int, duration: float,
                         band: float = 0.02, plant=None) -> tuple[np.ndarray, np.ndarray]:
    """``(peak, settling)`` of the sampled axis loop for a unit step of its reference.

    The reference steps from 0 to 1 at ``t_0``; the controller samples it there, so
    ``v_1 = h``, and the first force it causes, ``G h``, is held over ``[t_1+N,
    t_2+N)`` (the integrator is the reference's only path, ``u = -Fq y - Fv dy + G v``). ``peak``:
    the largest ``|U|`` over ``[t_0, t_0 + duration)`` [N per m, or N m per rad];
    ``settling``: the time from ``t_0`` to the first sample after the last one at
    which ``|y - 1| > band``, within that window (``inf`` when the last sample is
    outside, the bench's definition), per candidate.

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    gains : array_like, shape (b, 3)
        ``(Fq, Fv, G)`` per candidate.
    delay : int
        Steps of delay (>= 1).
    duration : float
        Length of the window [s].
    band : float
        Half-width of the settling band, relative to the step.
    plant : tuple, optional
        :func:`chain_plant` at ``h``.
    """
    g = np.atleast_2d(np.asarray(gains, float))
    M = chain_loop(chain, h, g, delay, plant=plant)
    b, n = M.shape[0], M.shape[1]
    Ma = np.zeros((b, n + 1, n + 1))                      # the reference as a state: 1
    Ma[:, :n, :n] = M
    Ma[:, 2, n] = h                                       # v+ = v + h (r - y), r = 1
    Ma[:, n, n] = 1.0
    x0 = np.zeros((b, n + 1))
    x0[:, n] = 1.0
    n_steps = int(round(duration / h))
    peak = np.zeros(b)
    last = np.full(b, -1)
    for start, X in trajectory_blocks(Ma, x0, n_steps):
        np.maximum(peak, np.abs(X[:, :, n - 1]).max(axis=0), out=peak)
        outside = np.abs(X[:, :, 0] - 1.0) > band                  # (block, b)
        hit = outside.any(axis=0)
        last[hit] = start + outside.shape[0] - 1 - np.argmax(outside[::-1, hit], axis=0)
    return peak, np.where(last == n_steps - 1, np.inf, (last + 1) * h)


def _spectral_radius(M):
    return np.abs(np.linalg.eigvals(M)).max(axis=-1)


def _margins_hold(chain, h, g, idx, delay, margin_decay, plant):
    """The rows ``idx`` of ``g`` whose loop at ``h`` decays at ``margin_decay`` with one
    more step of delay, with every gain of ``GAIN_PROBES``, and nominally."""
    edge = np.exp(-margin_decay * h)
    checks = [(delay + extra, 1.0) for extra in range(1, DELAY_MARGIN_TARGET + 1)]
    checks += [(delay, beta) for beta in GAIN_PROBES] + [(delay, 1.0)]
    for d, beta in checks:
        if idx.size:
            keep = _spectral_radius(chain_loop(chain, h, g[idx], d, beta, plant=plant)) <= edge
            idx = idx[keep]
    return idx


def chain_checks(chain: Chain, h: float, gains, delay: int, alpha: float, zeta_min: float,
                 margin_decay: float, plant=None, fast_radius: float = FAST_POLE_RADIUS,
                 also_at=()) -> np.ndarray:
    """Which candidates meet the hard requirements (boolean per row of ``gains``).

    Every pole ``z`` of the nominal loop decays at least at ``alpha`` (``|z| <=
    exp(-alpha h)``) with an equivalent damping ``-Re s / |s| >= zeta_min``,
    ``s = ln(z) / h``, unless it lies within ``fast_radius`` (by default
    :data:`~cosim.design.defaults.FAST_POLE_RADIUS`: it decays e-fold per step);
    with one more step of delay, and with every actuator gain of
    :data:`~cosim.design.defaults.GAIN_PROBES`, the loop still decays at
    ``margin_decay`` [rad/s]: the margins hold with room, not at the edge of stability.
    At every step of ``also_at`` the same gains must meet those margins too.

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Step [s].
    gains : array_like, shape (b, 3)
        ``(Fq, Fv, G)`` per candidate.
    delay : int
        Steps of delay (>= 1).
    alpha : float
        Decay rate of the nominal loop [rad/s].
    zeta_min : float
        Equivalent damping of every nominal pole.
    margin_decay : float
        Decay rate of the loop at the margins [rad/s].
    plant : tuple, optional
        :func:`chain_plant` at ``h``.
    fast_radius : float
        Poles within it need not meet ``zeta_min``.
    also_at : sequence of float
        Other steps [s] at which the margins must hold.
    """
    g = np.atleast_2d(np.asarray(gains, float))
    plant = chain_plant(chain, h) if plant is None else plant
    z = np.linalg.eigvals(chain_loop(chain, h, g, delay, plant=plant))
    r = np.abs(z)
    ok = r.max(axis=1) <= np.exp(-alpha * h)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(np.where(r > fast_radius, z, 1.0).astype(complex)) / h
        zeta = np.where(r > fast_radius, -s.real / np.abs(s), 1.0)
    ok &= zeta.min(axis=1) >= zeta_min
    idx = _margins_hold(chain, h, g, np.flatnonzero(ok), delay, margin_decay, plant)
    for h2 in also_at:
        idx = _margins_hold(chain, h2, g, idx, delay, margin_decay, chain_plant(chain, h2))
    out = np.zeros(g.shape[0], bool)
    out[idx] = True
    return out
