"""Runs of autonomous linear recursions ``x+ = A x``, a block of steps per matrix product."""

from __future__ import annotations

import numpy as np

__all__ = ["trajectory_blocks"]

#: Largest number of floats the stacked powers of a block may hold (32 MB).
POWERS_BUDGET = 1 << 22
#: Number of recursions run at once from which a block is filled step by step.
STEPWISE_FROM = 32


def trajectory_blocks(A, x0, n_steps: int, max_block: int = 64):
    """Yield ``(start, X)`` with ``X[j] = A^(start + j) x0``, ``start`` from 0 in blocks,
    until ``n_steps`` states are given; the last state is ``A^(n_steps - 1) x0``.

    For a few recursions the powers ``A^0 .. A^(B-1)`` are formed once, so a block of
    ``B`` steps is one batched product instead of ``B`` small ones (the states agree
    with step-by-step recursion to round-off: each power is a product of at most ``B``
    factors); for more than :data:`STEPWISE_FROM` at once, where numpy's batched
    products no longer win, the block is filled step by step. ``A`` of shape ``(b, n,
    n)`` runs ``b`` recursions at once, ``x0`` then ``(b, n)``; ``X`` has shape ``(B,
    b, n)``. ``B`` is ``max_block`` or fewer, so that the powers stay within
    :data:`POWERS_BUDGET` floats.

    Parameters
    ----------
    A : array_like, shape (n, n) or (b, n, n)
        Transition matrices.
    x0 : array_like, shape (n,) or (b, n)
        Initial states.
    n_steps : int
        Number of states given, ``x0`` included.
    max_block : int
        Largest block of steps.
    """
    A = np.asarray(A, float)
    single = A.ndim == 2
    A = A[None] if single else A
    x = np.asarray(x0, float).reshape(A.shape[0], A.shape[1])
    b, n = A.shape[0], A.shape[1]
    B = int(max(1, min(max_block, n_steps, POWERS_BUDGET // max(1, b * n * n))))
    if b >= STEPWISE_FROM:
        X = np.empty((B, b, n))
        for start in range(0, n_steps, B):
            m = min(B, n_steps - start)
            for j in range(m):
                X[j] = x
                x = (A @ x[..., None])[..., 0]
            yield start, (X[:m, 0] if single else X[:m])
        return
    P = np.empty((B, b, n, n))
    P[0] = np.eye(n)
    for j in range(1, B):
        P[j] = A @ P[j - 1]
    AB = A @ P[B - 1]
    for start in range(0, n_steps, B):
        m = min(B, n_steps - start)
        X = (P[:m] @ x[None, :, :, None])[..., 0]
        yield start, (X[:, 0] if single else X)
        x = (AB @ x[..., None])[..., 0]
