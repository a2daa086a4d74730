"""What the numerical core shares with the FMUs' C binary: a summation order, state buffers."""

from __future__ import annotations

import operator

import numpy as np

from .errors import ParameterError

__all__ = ["ordered_matvec", "matvec", "state_buffer"]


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
        The matrix (``n = 0`` gives zeros, as the C loop does).
    x : numpy.ndarray, shape (n,)
        The vector.
    """
    if M.shape[1] == 0:
        return np.zeros(M.shape[0])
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


def state_buffer(state, size: int) -> np.ndarray:
    """``state`` checked as a buffer the core may update in place, or new zeros if None.

    The FMUs keep a core's state in memory their C binary reads and writes, so the core
    must write into the buffer it was given, never rebind it.

    Parameters
    ----------
    state : numpy.ndarray or None
        A C-contiguous float64 array of shape ``(size,)``.
    size : int
        Its length.
    """
    if state is None:
        return np.zeros(size)
    if not (isinstance(state, np.ndarray) and state.shape == (size,)
            and state.dtype == np.float64 and state.flags.c_contiguous):
        raise ParameterError(f"state must be a contiguous float64 array of shape ({size},), "
                             f"got {getattr(state, 'shape', state)!r}")
    return state
