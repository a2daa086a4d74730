"""Delay-aware design of the noninteracting chains at the controller step: a search per axis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..core.errors import DesignError
from .defaults import DELAY_MARGIN_TARGET, FAST_POLE_RADIUS, GAIN_MARGIN_TARGET, GAIN_PROBES

__all__ = ["Chain", "ChainDesign", "chain_plant", "chain_loop", "chain_response",
           "chain_step_peak", "chain_checks", "search_chain"]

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
    n = M.shape[1]
    x = np.zeros((g.shape[0], n))
    kick = np.zeros((g.shape[0], n))
    kick[:, :2] = plant[2]
    kick[:, 3] = -g[:, 1] * chain.c / chain.m            # from t_1 on: e_end = 1
    peak = np.zeros(g.shape[0])
    for k in range(int(np.ceil(duration / h)) + delay + 1):
        np.maximum(peak, np.abs(x[:, n - 1]), out=peak)
        x = np.einsum("bij,bj->bi", M, x) + kick
        if k == 0:
            x[:, 3] -= kick[:, 3]                         # at t_0 the controller read 0
    return peak / chain.k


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


@dataclass(frozen=True)
class ChainDesign:
    """The gains the search found for one axis, and its own figures.

    Parameters
    ----------
    gains : numpy.ndarray
        ``(Fq, Fv, G)``: position, rate and integral gain of ``u = -Fq y - Fv dy + G v``.
    objective_db : float
        Mean of ``20 log10 |T|`` over the isolation band [dB].
    effort : float
        Peak ``|U| / k`` after a unit ideal ground step (:func:`chain_step_peak`).
    evaluated : int
        Candidates evaluated.
    """

    gains: np.ndarray
    objective_db: float
    effort: float
    evaluated: int


#: Points of the first search grid in ``(log w, log p1, log p0)``.
FIRST_GRID = (24, 14, 14)


def _to_gains(chain: Chain, p: np.ndarray) -> np.ndarray:
    """``(log w, log p1, log p0)`` -> ``(Fq, Fv, G)``: the loop's ``s^3 + a2 s^2 + a1 s + a0``
    with ``a2 = w``, ``a1 = p1 w^2``, ``a0 = p0 w^3`` (the coefficients of the
    undelayed loop), so that ``w`` sets the speed and ``p1``, ``p0`` the shape."""
    w, p1, p0 = np.exp(p[:, 0]), np.exp(p[:, 1]), np.exp(p[:, 2])
    m = chain.m
    return np.column_stack([m * p1 * w ** 2 - chain.k, m * w - chain.c, m * p0 * w ** 3])


def search_chain(chain: Chain, h: float, delay: int, *, alpha: float, zeta_min: float,
                 margin_decay: float, effort_limit: float, band_hz=(1.0, 100.0),
                 levels: int = 7, name: str = "axis", step_duration: float = 0.05,
                 fast_radius: float = FAST_POLE_RADIUS, also_at=()) -> ChainDesign:
    """The chain's gains with the best isolation that meet every requirement.

    Minimises the mean of ``20 log10 |T(f)|`` over 21 log-spaced frequencies of
    ``band_hz`` (capped at 0.9 Nyquist), subject to :func:`chain_checks` and to
    a peak force of at most ``effort_limit`` times the spring force ``k`` after a
    unit ideal ground step (:func:`chain_step_peak` over ``step_duration``: the
    damper's impulse is what an ideal step adds). The search runs in
    ``(log w, log p1, log p0)`` (:func:`_to_gains`): a grid of 24 x 14 x 14
    points (``w`` from ``alpha`` to ``4/h``, ``p1`` from 0.05 to 2, ``p0`` from 0.002
    to 1), then ``levels`` grids of 7 x 7 x 7 points, each centred on the best
    candidate so far and 2.5 times narrower. Every candidate is evaluated
    exactly (eigenvalues and frequency responses of its loop); the gains are
    certified afterwards on the full loop, not by these figures.

    Parameters
    ----------
    chain : Chain
        The axis.
    h : float
        Controller step [s].
    delay : int
        Steps of delay (>= 1).
    alpha, zeta_min, margin_decay : float
        See :func:`chain_checks`.
    effort_limit : float
        Largest force after a unit ideal ground step, in units of ``k``.
    band_hz : (float, float)
        The isolation band [Hz].
    levels : int
        Refinement levels after the first grid.
    name : str
        The axis's name, for messages.
    step_duration : float
        Length of the step response searched for the peak force [s].
    fast_radius : float
        Poles within it need not meet ``zeta_min`` (:func:`chain_checks`).
    also_at : sequence of float
        Other steps [s] at which the margins must hold (:func:`chain_checks`).
    """
    plant = chain_plant(chain, h)
    nyq = 0.5 / h
    fb = np.geomspace(band_hz[0], min(band_hz[1], 0.9 * nyq), 21)
    # log w from the decay rate to beyond Nyquist; the shape around a well-damped cubic
    lo = np.array([np.log(alpha), np.log(0.05), np.log(2e-3)])
    hi = np.array([np.log(4.0 / h), np.log(2.0), np.log(1.0)])
    axes = [np.linspace(lo[i], hi[i], n) for i, n in enumerate(FIRST_GRID)]
    best, best_p, best_eff, evaluated = np.inf, None, np.nan, 0
    span = hi - lo
    for level in range(levels + 1):
        P = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        g = _to_gains(chain, P)
        evaluated += len(g)
        ok = chain_checks(chain, h, g, delay, alpha, zeta_min, margin_decay, plant,
                          fast_radius)
        if ok.any():
            gi, Pi = g[ok], P[ok]
            T, _ = chain_response(chain, h, gi, delay, fb, plant)
            eff = chain_step_peak(chain, h, gi, delay, step_duration, plant)
            J = np.mean(20 * np.log10(np.abs(T)), axis=1)
            J[eff > effort_limit] = np.inf
            # the other steps' margins, for the candidates that would improve
            idx = np.flatnonzero(np.isfinite(J) & (J < best))
            for h2 in also_at:
                idx = _margins_hold(chain, h2, gi, idx, delay, margin_decay,
                                    chain_plant(chain, h2))
            if idx.size:
                j = idx[np.argmin(J[idx])]
                best, best_p, best_eff = float(J[j]), Pi[j], float(eff[j])
        if best_p is None:
            if level == 0:
                raise DesignError(
                    f"noninteracting chain {name}: no gains meet the requirements at "
                    f"h = {h:g} s with {delay} step(s) of delay (decay >= {alpha:g} rad/s, "
                    f"damping >= {zeta_min:g}, delay margin {DELAY_MARGIN_TARGET} step, gain "
                    f"margin {GAIN_MARGIN_TARGET}, effort <= {effort_limit:g}); relax the "
                    "pole region, raise the effort limit or shorten the step")
        span = span / 2.5 if level else (hi - lo) / 4.0
        axes = [np.linspace(best_p[i] - span[i] / 2, best_p[i] + span[i] / 2, 7)
                for i in range(3)]
    gains = _to_gains(chain, best_p[None])[0]
    return ChainDesign(gains, best, best_eff, evaluated)
