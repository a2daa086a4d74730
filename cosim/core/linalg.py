"""Matrix-vector products summed in a fixed order, the order the FMUs' C binary uses."""

from __future__ import annotations

import operator

import numpy as np

__all__ = ["ordered_matvec", "matvec"]


def ordered_matvec(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``M @ x`` with every row summed left to right, ``((m0 x0 + m1 x1) + m2 x2) + ...``.

    BLAS sums in an order of its own (blocked, vectorised, machine dependent), so
    two implementations of one product agree only to rounding, and a closed loop
    amplifies that over a long run. This order is the one a plain C loop without
    FMA contraction takes, so that the FMUs' native steps and their Python steps
    agree bit for bit: the products are rounded one by one (``M * x``) and
    accumulated in sequence (``np.add.accumulate`` is sequential by definition).

    Parameters
    ----------
    M : numpy.ndarray, shape (m, n)
        The matrix, ``n >= 1``.
    x : numpy.ndarray, shape (n,)
        The vector.
    """
    p = M * x
    np.add.accumulate(p, axis=1, out=p)
    return p[:, -1].copy()


def matvec(ordered: bool):
    """The product to use: :func:`ordered_matvec` when ``ordered``, else ``@`` (BLAS).

    Parameters
    ----------
    ordered : bool
        Whether the summation order must be the fixed one.
    """
    return ordered_matvec if ordered else operator.matmul
