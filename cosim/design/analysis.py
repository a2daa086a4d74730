"""Frequency and time responses behind the paper's Fig. 3, 4 and 5."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..core.ground import PAPER_STEPS
from ..core.model import AvisModel
from .closedloop import ClosedLoop, closed_loop, freqresp, open_loop

__all__ = ["transmissibility", "positioning", "ground_step_response", "loops"]


def loops(model: AvisModel, gain_sets) -> dict[str, ClosedLoop]:
    """``{"uncontrolled": ..., name: closed loop}`` for the given gain sets.

    Parameters
    ----------
    model : AvisModel
        The table.
    gain_sets : iterable of GainSet
        The sets; the open loop is added as ``uncontrolled``.
    """
    out = {"uncontrolled": open_loop(model)}
    for g in gain_sets:
        out[g.name] = closed_loop(model, g)
    return out


def transmissibility(loop: ClosedLoop, freqs_hz) -> np.ndarray:
    """``q_b -> Y`` (Fig. 3), shape ``(nf, 6, 6)``; ``dq_b = jw q_b``.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    freqs_hz : array_like
        Frequencies [Hz].
    """
    return freqresp(loop.A, loop.Bq, loop.Cy, freqs_hz=freqs_hz, B1=loop.Bv)


def positioning(loop: ClosedLoop, freqs_hz) -> np.ndarray:
    """``r -> Y`` (Fig. 5, complementary sensitivity), shape ``(nf, 6, 6)``.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    freqs_hz : array_like
        Frequencies [Hz].
    """
    return freqresp(loop.A, loop.Br, loop.Cy, freqs_hz=freqs_hz)


def ground_step_response(loop: ClosedLoop, h: float = 1e-4, stop: float = 7.0,
                         steps=PAPER_STEPS):
    """Continuous-loop response to ideal ground steps (Fig. 4), exact on the grid.

    The steps are piecewise constant in ``q_b``; the proper realisation of
    :meth:`ClosedLoop.ground_ss` turns the damper impulse into a jump, so a
    hold on ``q_b`` is exact. Returns ``(t, q_b, Y)``.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    h : float
        Output interval [s].
    stop : float
        Duration [s].
    steps : sequence of (time, axis, size)
        The ground steps.
    """
    A, B, C, D = loop.ground_ss()
    n = int(round(stop / h))
    t = np.arange(n + 1) * h
    qb = np.zeros((t.size, 6))
    for t_on, axis, amp in steps:      # switch on integer indices, not float compares
        qb[int(round(t_on / h)):, axis] += amp
    nx = A.shape[0]
    S = np.zeros((nx + 6, nx + 6))
    S[:nx, :nx], S[:nx, nx:] = A, B
    E = expm(S * h)
    Phi, Gam = E[:nx, :nx], E[:nx, nx:]
    x = np.zeros(nx)
    Y = np.empty((t.size, 6))
    for k in range(t.size):
        Y[k] = C @ x + D @ qb[k]
        x = Phi @ x + Gam @ qb[k]
    return t, qb, Y
