"""The per-axis search of the discrete design: the best isolation that meets every requirement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import DesignError
from .defaults import (
    DELAY_MARGIN_TARGET,
    FAST_POLE_RADIUS,
    GAIN_MARGIN_TARGET,
    REFERENCE_SETTLING_BAND,
    REFERENCE_SPACING,
)
from .discrete import (
    Chain,
    _margins_hold,
    chain_checks,
    chain_plant,
    chain_reference_step,
    chain_response,
    chain_step_peak,
)

__all__ = ["ChainDesign", "search_chain", "FIRST_GRID", "VERIFY_CHUNK"]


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
    reference_peak : float
        Peak ``|U|`` per unit reference step over the reference window
        (:func:`~cosim.design.discrete.chain_reference_step`) [N/m or N m/rad].
    reference_settling : float
        Its settling time [s].
    """

    gains: np.ndarray
    objective_db: float
    effort: float
    evaluated: int
    reference_peak: float = float("nan")
    reference_settling: float = float("nan")


#: Points of the first search grid in ``(log w, log p1, log p0)``.
FIRST_GRID = (24, 14, 14)
#: Candidates whose reference step is run over the whole window at once, best first.
VERIFY_CHUNK = 8


def _to_gains(chain: Chain, p: np.ndarray) -> np.ndarray:
    """``(log w, log p1, log p0)`` -> ``(Fq, Fv, G)``: the loop's ``s^3 + a2 s^2 + a1 s + a0``
    with ``a2 = w``, ``a1 = p1 w^2``, ``a0 = p0 w^3`` (the coefficients of the
    undelayed loop), so that ``w`` sets the speed and ``p1``, ``p0`` the shape."""
    w, p1, p0 = np.exp(p[:, 0]), np.exp(p[:, 1]), np.exp(p[:, 2])
    m = chain.m
    return np.column_stack([m * p1 * w ** 2 - chain.k, m * w - chain.c, m * p0 * w ** 3])


def search_chain(chain: Chain, h: float, delay: int, *, alpha: float, zeta_min: float,
                 margin_decay: float, effort_limit: float, reference_limit: float = np.inf,
                 settling_time: float = np.inf, settling_band: float = REFERENCE_SETTLING_BAND,
                 reference_window: float = REFERENCE_SPACING, band_hz=(1.0, 100.0),
                 levels: int = 7, name: str = "axis", step_duration: float = 0.05,
                 fast_radius: float = FAST_POLE_RADIUS, also_at=()) -> ChainDesign:
    """The chain's gains with the best isolation that meet every requirement.

    Minimises the mean of ``20 log10 |T(f)|`` over 21 log-spaced frequencies of
    ``band_hz`` (capped at 0.9 Nyquist), subject to :func:`chain_checks`, to
    a peak force of at most ``effort_limit`` times the spring force ``k`` after a
    unit ideal ground step (:func:`chain_step_peak` over ``step_duration``: the
    damper's impulse is what an ideal step adds), and, for a unit step of the
    reference, to a peak force of at most ``reference_limit`` and a settling time to
    ``settling_band`` of at most ``settling_time`` within ``reference_window``
    (:func:`~cosim.design.discrete.chain_reference_step`). The search runs in
    ``(log w, log p1, log p0)`` (:func:`_to_gains`): a grid of 24 x 14 x 14
    points (``w`` from ``alpha`` to ``4/h``, ``p1`` from 0.05 to 2, ``p0`` from 0.002
    to 1), then ``levels`` grids of 7 x 7 x 7 points, each centred on the best
    candidate so far and 2.5 times narrower. Every candidate is evaluated
    exactly (eigenvalues, frequency responses and step responses of its loop); the
    reference step is first run over ``step_duration`` for all of them (its peak
    there is a lower bound), and the chosen gains over the whole window; should they
    miss there, the search is run again with every level's choice checked over the
    whole window. The gains are certified afterwards on the full loop, not by these
    figures.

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
    reference_limit : float
        Largest force after a unit reference step [N/m or N m/rad]; ``inf``: none.
    settling_time : float
        Longest settling time of the unit reference step [s]; ``inf``: none.
    settling_band : float
        Half-width of its settling band, relative to the step.
    reference_window : float
        Length of the reference step's run [s] (the bench's steps are 1 s apart).
    band_hz : (float, float)
        The isolation band [Hz].
    levels : int
        Refinement levels after the first grid.
    name : str
        The axis's name, for messages.
    step_duration : float
        Length of the step responses searched for the peak forces [s].
    fast_radius : float
        Poles within it need not meet ``zeta_min`` (:func:`chain_checks`).
    also_at : sequence of float
        Other steps [s] at which the margins must hold (:func:`chain_checks`).
    """
    plant = chain_plant(chain, h)
    referenced = bool(np.isfinite(reference_limit) or np.isfinite(settling_time))

    def whole_window(g):
        peak, ts = chain_reference_step(chain, h, g, delay, reference_window, settling_band,
                                        plant)
        return peak, ts, (peak <= reference_limit) & (ts <= settling_time)

    args = (chain, h, delay, plant, alpha, zeta_min, margin_decay, effort_limit,
            reference_limit if referenced else np.inf, band_hz, levels, step_duration,
            fast_radius, also_at)
    found = _search(*args, whole_window if referenced else None, verify_all=False)
    if found is not None and referenced:
        figures = whole_window(found[0][None])
        if not figures[2][0]:
            found = _search(*args, whole_window, verify_all=True)
            figures = None if found is None else whole_window(found[0][None])
    if found is None:
        ref = (f", reference step force <= {reference_limit:.4g} per unit step and settling "
               f"<= {settling_time:g} s" if referenced else "")
        raise DesignError(
            f"noninteracting chain {name}: no gains meet the requirements at "
            f"h = {h:g} s with {delay} step(s) of delay (decay >= {alpha:g} rad/s, "
            f"damping >= {zeta_min:g}, delay margin {DELAY_MARGIN_TARGET} step, gain "
            f"margin {GAIN_MARGIN_TARGET}, effort <= {effort_limit:g}{ref}); relax the "
            "pole region, raise the effort or reference force limit or shorten the step")
    gains, best, eff, evaluated = found
    if referenced:
        return ChainDesign(gains, best, eff, evaluated, float(figures[0][0]),
                           float(figures[1][0]))
    return ChainDesign(gains, best, eff, evaluated)


def _search(chain, h, delay, plant, alpha, zeta_min, margin_decay, effort_limit,
            reference_limit, band_hz, levels, step_duration, fast_radius, also_at,
            whole_window, verify_all):
    """The grid search of :func:`search_chain`: ``(gains, objective, effort, evaluated)``,
    or None when the first grid has no candidate that meets the requirements."""
    nyq = 0.5 / h
    fb = np.geomspace(band_hz[0], min(band_hz[1], 0.9 * nyq), 21)
    # log w from the decay rate to beyond Nyquist; the shape around a well-damped cubic
    lo = np.array([np.log(alpha), np.log(0.05), np.log(2e-3)])
    hi = np.array([np.log(4.0 / h), np.log(2.0), np.log(1.0)])
    axes = [np.linspace(lo[i], hi[i], n) for i, n in enumerate(FIRST_GRID)]
    best, best_p, best_eff, evaluated = np.inf, None, np.nan, 0
    span = hi - lo
    others = [(h2, chain_plant(chain, h2)) for h2 in also_at]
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
            if np.isfinite(reference_limit):      # a lower bound of the window's peak
                ref, _ = chain_reference_step(chain, h, gi, delay, step_duration,
                                              plant=plant)
                J[ref > reference_limit] = np.inf
            # the other steps' margins, for the candidates that would improve
            idx = np.flatnonzero(np.isfinite(J) & (J < best))
            for h2, plant2 in others:
                idx = _margins_hold(chain, h2, gi, idx, delay, margin_decay, plant2)
            idx = idx[np.argsort(J[idx], kind="stable")]
            if verify_all:                        # the best whose whole window passes
                for s in range(0, idx.size, VERIFY_CHUNK):
                    rows = idx[s:s + VERIFY_CHUNK]
                    passed = rows[whole_window(gi[rows])[2]]
                    if passed.size:
                        idx = passed[:1]
                        break
                else:
                    idx = idx[:0]
            if idx.size:
                j = idx[0]
                best, best_p, best_eff = float(J[j]), Pi[j], float(eff[j])
        if best_p is None:                        # only at the first grid
            return None
        span = span / 2.5 if level else (hi - lo) / 4.0
        axes = [np.linspace(best_p[i] - span[i] / 2, best_p[i] + span[i] / 2, 7)
                for i in range(3)]
    return _to_gains(chain, best_p[None])[0], best, best_eff, evaluated
