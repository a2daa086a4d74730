"""LMI building blocks: H-infinity state feedback with a pole region, and the analysis LMI."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..core.errors import DesignError, ParameterError
from .defaults import ALPHA, OMEGA_MAX, ZETA_MIN

__all__ = ["PoleRegion", "SolverOptions", "SynthesisResult", "hinf_state_feedback",
           "hinf_analysis", "pole_region_lmis", "solve"]


@dataclass(frozen=True)
class PoleRegion:
    """LMI region of the s-plane (Chilali & Gahinet 1996).

    Poles satisfy ``Re s <= -alpha``, ``|s| <= omega_max`` and damping
    ``>= zeta_min`` (a sector about the negative real axis). Units rad/s.

    Parameters
    ----------
    alpha : float
        Decay rate: ``Re s <= -alpha`` [rad/s].
    omega_max : float
        Disc radius: ``|s| <= omega_max`` [rad/s].
    zeta_min : float
        Minimum damping ratio.
    """

    alpha: float = ALPHA
    omega_max: float = OMEGA_MAX
    zeta_min: float = ZETA_MIN

    def __post_init__(self):
        for name in ("alpha", "omega_max"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"PoleRegion.{name} must be positive, got {v!r}")
        if not self.omega_max > self.alpha:
            raise ParameterError(
                f"PoleRegion.omega_max ({self.omega_max!r}) must exceed alpha ({self.alpha!r})")
        if not 0.0 <= self.zeta_min < 1.0:
            raise ParameterError(
                f"PoleRegion.zeta_min must be in [0, 1), got {self.zeta_min!r}")

    def scaled(self, omega_s: float) -> PoleRegion:
        """The same region in time scaled by ``omega_s`` (``s -> s / omega_s``)."""
        return PoleRegion(self.alpha / omega_s, self.omega_max / omega_s, self.zeta_min)

    def contains(self, poles, tol: float = 1e-6) -> np.ndarray:
        """Boolean per pole; ``tol`` is relative to ``omega_max``."""
        p = np.asarray(poles, complex)
        slack = tol * self.omega_max
        ok = p.real <= -self.alpha + slack
        ok &= np.abs(p) <= self.omega_max + slack
        ok &= -p.real >= self.zeta_min * np.abs(p) - slack
        return ok

    def margins(self, poles) -> dict:
        """Distance of the worst pole to each boundary (positive inside)."""
        p = np.asarray(poles, complex)
        return {"alpha": float(np.min(-p.real - self.alpha)),
                "omega_max": float(np.min(self.omega_max - np.abs(p))),
                "zeta_min": float(np.min(-p.real / np.abs(p) - self.zeta_min))}


_DEFAULT_TOL = {"CLARABEL": 1e-9, "SCS": 1e-6}


@dataclass(frozen=True)
class SolverOptions:
    """cvxpy solver and tolerances; ``margin`` is the LMI strictness margin.

    ``margin`` must exceed the solver's feasibility tolerance, so that a
    matrix the solver reports as ``<= -margin I`` is negative definite in
    exact arithmetic too. ``None`` picks per-solver defaults: tolerance 1e-9
    for Clarabel and 1e-6 for SCS (a first-order method, inaccurate below
    that here), margin 100 times the tolerance.

    Parameters
    ----------
    solver : str
        ``CLARABEL`` (default) or ``SCS``.
    tol : float, optional
        Solver tolerance (default per solver).
    margin : float, optional
        Strictness margin of the LMIs (default 100 times the tolerance).
    max_iters : int
        Iteration limit.
    """

    solver: str = "CLARABEL"
    tol: float | None = None
    margin: float | None = None
    max_iters: int = 500

    def __post_init__(self):
        if self.solver not in _DEFAULT_TOL:
            raise ParameterError(f"solver must be 'CLARABEL' or 'SCS', got {self.solver!r}")
        if self.tol is None:
            object.__setattr__(self, "tol", _DEFAULT_TOL[self.solver])
        if self.margin is None:
            object.__setattr__(self, "margin", 100 * self.tol)
        if not self.margin > self.tol:
            raise ParameterError(
                f"margin ({self.margin!r}) must exceed the solver tolerance ({self.tol!r})")

    def kwargs(self) -> dict:
        if self.solver == "CLARABEL":
            return {"tol_gap_abs": self.tol, "tol_gap_rel": self.tol, "tol_feas": self.tol,
                    "max_iter": self.max_iters}
        return {"eps_abs": self.tol, "eps_rel": self.tol, "max_iters": 20 * self.max_iters}


def _sym(X):
    return (X + X.T) / 2


def solve(problem: cp.Problem, options: SolverOptions, what: str, relax: str) -> None:
    """Solve ``problem``; raise :class:`DesignError` unless the status is optimal.

    Parameters
    ----------
    problem : cvxpy.Problem
        The problem.
    options : SolverOptions
        Solver and tolerances.
    what : str
        What is solved, for messages.
    relax : str
        What to try when it fails, for messages.
    """
    try:
        with warnings.catch_warnings():
            # an inaccurate solution is reported through the status check below
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=options.solver, **options.kwargs())
    except cp.error.SolverError as exc:
        raise DesignError(f"{what}: solver {options.solver} failed ({exc}); {relax}") from exc
    if problem.status != cp.OPTIMAL:
        raise DesignError(f"{what}: solver {options.solver} returned status "
                          f"{problem.status!r}, not 'optimal'; {relax}")


def pole_region_lmis(Mq, Q, region: PoleRegion, eps: float) -> list:
    """Constraints placing the eigenvalues of ``Mq Q^-1`` in ``region``.

    ``Mq`` is ``A Q + B Z`` (an affine cvxpy expression), ``Q`` the Lyapunov
    variable.

    Parameters
    ----------
    Mq : cvxpy expression
        ``A Q + B Z``, the closed-loop state matrix times ``Q``.
    Q : cvxpy variable
        The Lyapunov matrix.
    region : PoleRegion
        The region.
    eps : float
        Strictness margin.
    """
    n = Q.shape[0]
    I1, I2 = np.eye(n), np.eye(2 * n)
    theta = np.arccos(region.zeta_min)
    s, c = np.sin(theta), np.cos(theta)
    H = Mq + Mq.T
    S = Mq - Mq.T
    cons = [H + 2 * region.alpha * Q << -eps * I1,
            _sym(cp.bmat([[-region.omega_max * Q, Mq], [Mq.T, -region.omega_max * Q]]))
            << -eps * I2]
    if region.zeta_min > 0:
        cons.append(_sym(cp.bmat([[s * H, c * S], [-c * S, s * H]])) << -eps * I2)
    return cons


@dataclass(frozen=True)
class SynthesisResult:
    """The state feedback of :func:`hinf_state_feedback` and what certifies it.

    Parameters
    ----------
    K : numpy.ndarray
        State feedback ``u = K x``.
    gamma : float
        Bound of the synthesis.
    Q : numpy.ndarray
        Lyapunov matrix.
    status : str
        Solver status.
    """

    K: np.ndarray
    gamma: float
    Q: np.ndarray
    status: str


def hinf_state_feedback(A, Bu, Bw, Cz, Dz, region: PoleRegion,
                        options: SolverOptions = SolverOptions(),
                        q_blocks=None, z_blocks=None, what="H-infinity synthesis",
                        n_region=None):
    """State feedback ``u = K x`` minimising the bound ``gamma`` on ``|Tzw|_inf``.

    Solves, in ``Q = Q' > 0`` and ``Z = K Q``::

        [[A Q + Q A' + Bu Z + Z' Bu' + Bw Bw',  (Cz Q + Dz Z)'],
         [Cz Q + Dz Z,                          -gamma^2 I   ]]  <= -margin I

    together with the pole-region LMIs on the same ``Q``. Optional
    ``q_blocks``/``z_blocks`` (lists of index arrays) restrict ``Q`` and ``Z``
    to be block-diagonal. ``n_region`` applies the pole region to the leading
    ``n_region`` states only: for a plant augmented with weighting filters
    that ``Q`` and ``Z`` decouple from it (the filters' own poles are fixed and
    the closed loop is block-triangular, so its poles are those of the leading
    block and of the filters).

    Parameters
    ----------
    A, Bu, Bw : numpy.ndarray
        State matrix and the input matrices of the control and the disturbance.
    Cz, Dz : numpy.ndarray
        Performance output ``z = Cz x + Dz u``.
    region : PoleRegion
        The pole region.
    options : SolverOptions
        Solver and tolerances.
    q_blocks, z_blocks : list of index arrays, optional
        Block-diagonal structure of ``Q`` and ``Z``.
    what : str
        What is solved, for messages.
    n_region : int, optional
        Apply the pole region to the leading ``n_region`` states only.
    """
    A, Bu, Bw, Cz, Dz = (np.asarray(x, float) for x in (A, Bu, Bw, Cz, Dz))
    n, m = Bu.shape
    nz = Cz.shape[0]
    eps = options.margin
    if q_blocks is None:
        Q = cp.Variable((n, n), symmetric=True)
        Z = cp.Variable((m, n))
        cons = []
    else:
        Q = cp.Variable((n, n), symmetric=True)
        Z = cp.Variable((m, n))
        maskQ = np.zeros((n, n), bool)
        for blk in q_blocks:
            maskQ[np.ix_(blk, blk)] = True
        maskZ = np.zeros((m, n), bool)
        for rows, cols in z_blocks:
            maskZ[np.ix_(rows, cols)] = True
        cons = [Q[~maskQ] == 0] if (~maskQ).any() else []
        if (~maskZ).any():
            cons.append(Z[~maskZ] == 0)
    mu = cp.Variable(nonneg=True)
    Mq = A @ Q + Bu @ Z
    CzQ = Cz @ Q + Dz @ Z
    brl = cp.bmat([[Mq + Mq.T + Bw @ Bw.T, CzQ.T], [CzQ, -mu * np.eye(nz)]])
    cons += [Q >> eps * np.eye(n), _sym(brl) << -eps * np.eye(n + nz)]
    nr = n if n_region is None else int(n_region)
    cons += pole_region_lmis(Mq[:nr, :nr], Q[:nr, :nr], region, eps)
    prob = cp.Problem(cp.Minimize(mu), cons)
    relax = ("relax the pole region (smaller alpha, larger omega_max, smaller zeta_min) "
             "or raise the effort weight")
    try:
        solve(prob, options, what, relax)
    except DesignError:
        # Clarabel stops 'optimal_inaccurate' on some large coupled groups at 1e-9; the
        # result is certified independently anyway, so one try at ten times the
        # tolerance (and strictness margin) is honest; a second failure is raised.
        if prob.status != cp.OPTIMAL_INACCURATE or options.tol >= 1e-7:
            raise
        looser = SolverOptions(options.solver, 10 * options.tol, 10 * options.margin,
                               options.max_iters)
        return hinf_state_feedback(A, Bu, Bw, Cz, Dz, region, looser, q_blocks, z_blocks,
                                   what, n_region)
    Qv, Zv = Q.value, Z.value
    K = np.linalg.solve(Qv.T, Zv.T).T
    return SynthesisResult(K, float(np.sqrt(mu.value)), Qv, prob.status)


def hinf_analysis(A, B, C, D=None, options: SolverOptions = SolverOptions(),
                  what="H-infinity analysis") -> float:
    """Bounded-real-lemma bound on ``|C (sI - A)^-1 B + D|_inf`` (A stable).

    Minimises ``gamma`` over ``P = P' > 0`` with::

        [[A'P + P A, P B, C'], [B'P, -gamma I, D'], [C, D, -gamma I]] <= -margin I

    The strictness margin makes the result an upper bound.

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The state space (``A`` stable).
    D : numpy.ndarray, optional
        Feedthrough.
    options : SolverOptions
        Solver and tolerances.
    what : str
        What is solved, for messages.
    """
    A, B, C = (np.asarray(x, float) for x in (A, B, C))
    n, nw, nz = A.shape[0], B.shape[1], C.shape[0]
    D = np.zeros((nz, nw)) if D is None else np.asarray(D, float)
    eps = options.margin
    P = cp.Variable((n, n), symmetric=True)
    g = cp.Variable(nonneg=True)
    lmi = cp.bmat([[A.T @ P + P @ A, P @ B, C.T],
                   [B.T @ P, -g * np.eye(nw), D.T],
                   [C, D, -g * np.eye(nz)]])
    prob = cp.Problem(cp.Minimize(g), [P >> eps * np.eye(n),
                                       _sym(lmi) << -eps * np.eye(n + nw + nz)])
    solve(prob, options, what, "check that the closed loop is stable and well scaled")
    return float(g.value)
