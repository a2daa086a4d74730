"""Noninteracting (decoupling) control structure of paper Sec. 3: Eq. (12)-(26)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import DesignError, ParameterError
from ..core.model import AvisModel

__all__ = ["DecouplingStructure", "decoupling_structure", "relative_degrees",
           "ground_feedforward"]


def relative_degrees(A, B, C, rtol: float = 1e-9) -> np.ndarray:
    """Relative degree of each output row, Eq. (12).

    ``r_i = min{ j : C_i A^(j-1) B != 0 }`` and ``n`` if no such ``j``; a row
    counts as zero when its norm is below ``rtol`` times ``|C_i| |A|^(j-1) |B|``.

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The plant.
    rtol : float
        Relative tolerance of "zero" in the Markov parameters.
    """
    A, B, C = (np.asarray(x, float) for x in (A, B, C))
    n = A.shape[0]
    nA, nB = np.linalg.norm(A, 2), np.linalg.norm(B, 2)
    out = []
    for Ci in C:
        row, scale, deg = Ci.copy(), np.linalg.norm(Ci) * nB, n
        for j in range(1, n + 1):
            if np.linalg.norm(row @ B) > rtol * scale:
                deg = j
                break
            row, scale = row @ A, scale * nA
        out.append(deg)
    return np.array(out, dtype=int)


@dataclass(frozen=True)
class DecouplingStructure:
    """``Δ``, ``A*`` and ``S_a`` of Eq. (15) and (19) for a square plant.

    ``S_a`` stacks ``C_i A^k`` for ``k < r_i``, output by output; ``blocks[i]``
    holds the rows of ``S_a`` that belong to output ``i``.

    Parameters
    ----------
    degrees : numpy.ndarray
        Relative degree of each output.
    Delta : numpy.ndarray
        Decoupling matrix ``Δ`` (Eq. 12).
    A_star : numpy.ndarray
        ``A*`` of Eq. (13).
    S_a : numpy.ndarray
        Output-derivative map ``S_a``.
    blocks : tuple
        Index arrays of the decoupled chains.
    """

    degrees: np.ndarray
    Delta: np.ndarray
    A_star: np.ndarray
    S_a: np.ndarray
    blocks: tuple

    def F_from_Fbar(self, Fbar) -> np.ndarray:
        """State feedback of Eq. (18): ``F = Δ^-1 (A* + F̄ S_a)``."""
        return np.linalg.solve(self.Delta, self.A_star + np.asarray(Fbar) @ self.S_a)

    def G_from_Gbar(self, Gbar) -> np.ndarray:
        """Integral gain of Eq. (26): ``G = Δ^-1 Ḡ``."""
        return np.linalg.solve(self.Delta, np.asarray(Gbar))

    def Fbar_from_F(self, F) -> np.ndarray:
        """Inverse of :meth:`F_from_Fbar` (``S_a`` is square here)."""
        return (self.Delta @ np.asarray(F) - self.A_star) @ np.linalg.inv(self.S_a)

    def Fbar_from_blocks(self, rows) -> np.ndarray:
        """Assemble ``F̄`` from per-output rows ``[f_i0 .. f_i(r_i-1)]`` (Eq. 24)."""
        m = len(self.blocks)
        Fbar = np.zeros((m, self.S_a.shape[0]))
        for i, (blk, row) in enumerate(zip(self.blocks, rows, strict=True)):
            row = np.asarray(row, float)
            if row.shape != (len(blk),):
                raise ParameterError(
                    f"row {i} of F̄ must have {len(blk)} entries, got shape {row.shape}")
            Fbar[i, blk] = row
        return Fbar


def decoupling_structure(A, B, C, rtol: float = 1e-9) -> DecouplingStructure:
    """Compute ``Δ``, ``A*`` and ``S_a`` (Eq. 12, 15, 19).

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The plant.
    rtol : float
        Relative tolerance of "zero" in the Markov parameters.

    Raises
    ------
    DesignError
        If ``Δ`` is singular (the plant cannot be decoupled by static state
        feedback) or the relative degrees do not add up to ``n`` (``S_a`` would
        need the extra rows ``W`` of Eq. 19, which this design does not build).
    """
    A, B, C = (np.asarray(x, float) for x in (A, B, C))
    deg = relative_degrees(A, B, C, rtol)
    n, m = A.shape[0], C.shape[0]
    powers = [np.linalg.matrix_power(A, k) for k in range(n + 1)]
    Delta = np.vstack([C[i] @ powers[deg[i] - 1] @ B for i in range(m)])
    if np.linalg.cond(Delta) > 1e12:
        raise DesignError(f"Δ is singular (cond {np.linalg.cond(Delta):.3g}): "
                          "the plant cannot be decoupled by static state feedback")
    A_star = np.vstack([C[i] @ powers[deg[i]] for i in range(m)])
    rows, blocks, start = [], [], 0
    for i in range(m):
        rows += [C[i] @ powers[k] for k in range(deg[i])]
        blocks.append(np.arange(start, start + deg[i]))
        start += deg[i]
    if start != n:
        raise DesignError(f"relative degrees {deg.tolist()} add up to {start}, not n = {n}: "
                          "S_a needs extra rows W (Eq. 19), which this design does not build")
    S_a = np.vstack(rows)
    return DecouplingStructure(deg, Delta, A_star, S_a, tuple(blocks))


def ground_feedforward(model: AvisModel) -> np.ndarray:
    """Feedforward ``Kff`` (6x12) on ``[q_b; dq_b]`` cancelling cross-axis ground forces.

    The ground acts on the plate through ``K q_b + D dq_b``. Adding
    ``U_ff = Kff [q_b; dq_b]`` with ``Kff = -[K - diag K, D - diag D]`` leaves
    each axis driven by its own ground coordinate only (docs/theory.md). It is
    disturbance decoupling, not isolation: the diagonal part is left to the
    feedback loop.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    K, D = np.array(model.K), np.array(model.D)
    return -np.hstack([K - np.diag(np.diag(K)), D - np.diag(np.diag(D))])
