"""The paper's LMI (29) as printed, to show why it cannot be used (docs/theory.md)."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from ..core.gains import GainSet
from ..core.model import AvisModel
from .closedloop import time_scaled
from .lmi import SolverOptions
from .noninteracting import decoupling_structure

__all__ = ["paper_lmi29_matrices", "vv_block", "solve_paper_lmi29", "dc_gain_r_to_Y"]


def paper_lmi29_matrices(model: AvisModel, gains: GainSet):
    """``(Ã, B̃, C̃)`` of Eq. (27) for the ``F`` of a noninteracting gain set.

    ``Ã = [[A - B F, 0], [-C, 0]]``, ``B̃ = [B Δ^-1; 0]``, ``C̃ = [C 0]``.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    """
    st = decoupling_structure(model.A, model.B, model.C)
    A, B, C = (np.array(x) for x in (model.A, model.B, model.C))
    At = np.block([[A - B @ gains.F, np.zeros((12, 6))], [-C, np.zeros((6, 6))]])
    Bt = np.vstack([B @ np.linalg.inv(st.Delta), np.zeros((6, 6))])
    Ct = np.hstack([C, np.zeros((6, 6))])
    return At, Bt, Ct


def vv_block(At, Bt, Q, Z) -> np.ndarray:
    """The integrator (v, v) block of ``Ã Q + Q Ã' + B̃ Z + Z' B̃' + I``.

    Parameters
    ----------
    At, Bt : numpy.ndarray
        The augmented plant of LMI (29).
    Q, Z : cvxpy expressions
        The LMI's variables.
    """
    L = At @ Q + Q @ At.T + Bt @ Z + Z.T @ Bt.T + np.eye(At.shape[0])
    return L[12:, 12:]


def solve_paper_lmi29(model: AvisModel, gains: GainSet,
                      options: SolverOptions = SolverOptions()):
    """Minimise ``gamma`` in LMI (29) with the structure (28); return ``(status, gamma)``.

    The structure (28) is: ``Q`` symmetric with zero (v, X)
    blocks and diagonal ``Q33``, ``Z = [0 Z3]`` with diagonal ``Z3``. The
    (1,1) term ``+ I`` of (29) means every state, the integrators included,
    is disturbed: ``d = [D_x; r]``. Solved in time-scaled coordinates; the
    (v, v) block argument does not depend on the scaling.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    options : SolverOptions
        Solver and tolerances.
    """
    At, Bt, Ct = paper_lmi29_matrices(model, gains)
    ws = 110.0
    T = np.diag(np.concatenate([np.ones(6), np.full(6, 1 / ws), np.full(6, ws)]))
    Ah, Bwh, Ch = time_scaled(At, np.eye(18), Ct, T, ws)
    Bh = T @ Bt / ws
    n = 18
    Q = cp.Variable((n, n), symmetric=True)
    Z = cp.Variable((6, n))
    mu = cp.Variable(nonneg=True)
    eps = options.margin
    cons = [Q >> eps * np.eye(n)]
    cons += [Q[12:, :12] == 0, Z[:, :12] == 0]
    off = ~np.eye(6, dtype=bool)
    cons += [Q[12:, 12:][off] == 0, Z[:, 12:][off] == 0]
    L11 = Ah @ Q + Q @ Ah.T + Bh @ Z + Z.T @ Bh.T + Bwh @ Bwh.T
    lmi = cp.bmat([[L11, Q @ Ch.T], [Ch @ Q, -mu * np.eye(6)]])
    cons.append((lmi + lmi.T) / 2 << -eps * np.eye(n + 6))
    prob = cp.Problem(cp.Minimize(mu), cons)
    prob.solve(solver=options.solver, **options.kwargs())
    gamma = float(np.sqrt(mu.value)) if prob.status == cp.OPTIMAL else None
    return prob.status, gamma


def dc_gain_r_to_Y(model: AvisModel, gains: GainSet) -> np.ndarray:
    """``T_rY(0) = -Cy A_cl^-1 Br``; ``I`` for every stabilising integral controller.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    """
    from .closedloop import closed_loop
    cl = closed_loop(model, gains)
    return -cl.Cy @ np.linalg.solve(cl.A, cl.Br)
