"""Exact zero-order/first-order-hold discretisation of the plant and a plain-numpy plant stepper."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .errors import ParameterError
from .linalg import matvec, state_buffer
from .model import AvisModel
from .parameters import N_ACT, N_DOF

__all__ = ["DiscretePlant", "PlantDiscretizer", "PlantStepper", "ground_state_matrices",
           "STATE_SIZE"]

#: Size of a :class:`PlantStepper` state buffer ``[z; q_b,end]``.
STATE_SIZE = 3 * N_DOF


def ground_state_matrices(model: AvisModel):
    """Plant in the coordinates ``z = [q; w]``, ``w = dq - M^-1 D q_b``.

    Returns ``(A, Bf, E, Lw)`` with ``dz/dt = A z + Bf f + E q_b`` and
    ``dq = w + Lw q_b``. In these coordinates ``dq_b`` does not appear, so a step
    of ``q_b`` leaves ``z`` continuous and makes ``dq`` jump by ``Lw Δq_b``:
    the damper impulse of docs/theory.md is transmitted exactly.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    Lw = model.ground_velocity_gain
    E = np.vstack([Lw, model.Minv @ model.K - Lw @ Lw])
    return model.A, model.Ba_state, E, Lw


@dataclass(frozen=True)
class DiscretePlant:
    """One step of length ``h``: ``z+ = Phi z + Gf f + Gq q_b + Gv v_b``.

    ``Gu = [Gf Gq Gv]`` acts on the stacked input ``u = [f; q_b; v_b]`` and
    ``PhiGu = [Phi Gu]`` on ``[z; u]``.

    Parameters
    ----------
    h : float
        Step size [s].
    Phi, Gf, Gq, Gv : numpy.ndarray
        State map and the input maps of the forces, the ground pose and its rate.
    Gu, PhiGu : numpy.ndarray
        ``[Gf Gq Gv]`` and ``[Phi Gu]``, stacked for one product per step.
    """

    h: float
    Phi: np.ndarray
    Gf: np.ndarray
    Gq: np.ndarray
    Gv: np.ndarray
    Gu: np.ndarray
    PhiGu: np.ndarray


class PlantDiscretizer:
    """Exact discretisation over a step with forces held and ground motion ramped.

    Over ``[t_k, t_k + h]`` the forces are constant and the ground follows
    ``q_b(t) = q_b,k + v_b,k (t - t_k)``; the step map is the matrix exponential
    of the augmented system ``[z, f, q_b, v_b]``, so it is exact for that input.

    Results are cached per step size. A request within ``rtol`` of a cached
    step reuses it, the last one used first: importers compute steps as
    differences of times, which jitter in the last digits.

    Parameters
    ----------
    model : AvisModel
        The table to discretise.
    rtol : float
        Relative tolerance within which two step sizes share a cached map.
    maxsize : int
        Number of step sizes kept in the cache.
    """

    def __init__(self, model: AvisModel, rtol: float = 1e-9, maxsize: int = 8):
        self.model = model
        self.rtol = float(rtol)
        self.maxsize = int(maxsize)
        self.A, self.Bf, self.E, self.Lw = ground_state_matrices(model)
        self._cache: OrderedDict[float, DiscretePlant] = OrderedDict()
        self._last: DiscretePlant | None = None

    def __call__(self, h: float) -> DiscretePlant:
        last = self._last
        if last is not None and h == last.h:       # the common case: the same step again
            return last
        h = float(h)
        if not np.isfinite(h) or h <= 0.0:
            raise ParameterError(f"step size h must be positive and finite, got {h!r}")
        # the last map first: the FMUs' C binary decides with this same test on it
        if last is not None and abs(h - last.h) <= self.rtol * last.h:
            return last
        for key, value in self._cache.items():
            if abs(h - key) <= self.rtol * key:
                self._cache.move_to_end(key)
                self._last = value
                return value
        value = self._compute(h)
        self._last = value
        self._cache[h] = value
        if len(self._cache) > self.maxsize:
            self._cache.popitem(last=False)
        return value

    def _compute(self, h: float) -> DiscretePlant:
        n, nf = self.A.shape[0], self.Bf.shape[1]
        nq = N_DOF
        N = n + nf + 2 * nq
        S = np.zeros((N, N))
        S[:n, :n] = self.A
        S[:n, n:n + nf] = self.Bf
        S[:n, n + nf:n + nf + nq] = self.E
        S[n + nf:n + nf + nq, n + nf + nq:] = np.eye(nq)
        with np.errstate(all="ignore"):
            try:
                T = expm(S * h)
            except (ValueError, OverflowError, ArithmeticError, np.linalg.LinAlgError):
                T = np.full_like(S, np.nan)
        if not np.isfinite(T).all():
            raise ParameterError(f"the exact discretisation over h = {h:.6g} s is not finite "
                                 "(the matrix exponential overflows): the step size, or the "
                                 "mass, inertias, stiffnesses or dampings, are out of range")
        blocks = [T[:n, :n], T[:n, n:n + nf], T[:n, n + nf:n + nf + nq], T[:n, n + nf + nq:],
                  np.ascontiguousarray(T[:n, n:]), np.ascontiguousarray(T[:n, :])]
        for b in blocks:
            b.setflags(write=False)
        return DiscretePlant(h, *blocks)


class PlantStepper:
    """The plant as a discrete-time system with state ``z = [q; w]`` (plain numpy).

    This is the numerical core of the plant FMU and of the monolithic
    reference loops: both call :meth:`outputs` at a communication point and
    :meth:`step` to advance.

    The outputs come from the state alone, so the plant has no direct
    feedthrough: the rate ``dq = w + Lw q_b`` uses the ground pose at the end
    of the last step's ramp, :attr:`qb_end` (the ground pose given to
    :meth:`reset` before the first step). For ground motion that the ramp
    follows, that is the pose at ``t_k``. An ideal ground step at ``t_k``
    shows in the rate one step later, and its damper impulse still acts
    over the step from ``t_k``: ``z`` is continuous and the step map carries
    the new ground pose.

    Parameters
    ----------
    model : AvisModel
        The table.
    discretizer : PlantDiscretizer, optional
        Shared cache of step maps (default: a new one).
    state : numpy.ndarray, optional
        Buffer of shape ``(18,)`` that holds ``[z; q_b,end]``, used in place as it is
        (default: a new one of zeros). Every update writes into it, so a holder of its
        address (the FMU's C binary) always sees the current state.
    ordered : bool
        Sum the products of :meth:`step_stacked` in the fixed order of
        :func:`~cosim.core.linalg.ordered_matvec` (the FMUs' C binary's), not BLAS's.
    """

    def __init__(self, model: AvisModel, discretizer: PlantDiscretizer | None = None,
                 state: np.ndarray | None = None, ordered: bool = False):
        self.model = model
        self.disc = PlantDiscretizer(model) if discretizer is None else discretizer
        self.Lw = self.disc.Lw
        self.R = np.array(model.R)
        state = state_buffer(state, STATE_SIZE)
        # [z; q_b,end] in one buffer, updated in place: a caller may hold its address
        self.state = state
        self._z = state[:2 * N_DOF]
        self._qb = state[2 * N_DOF:]
        self._zu = np.zeros(2 * N_DOF + N_ACT + 2 * N_DOF)   # [z; f; q_b; v_b]
        self.ordered = bool(ordered)
        self._mv = matvec(self.ordered)

    @property
    def z(self) -> np.ndarray:
        """The state ``[q; w]`` (12), a view of :attr:`state`; assigning copies into it."""
        return self._z

    @z.setter
    def z(self, value) -> None:
        self._z[:] = value

    @property
    def qb_end(self) -> np.ndarray:
        """The ground pose at the end of the last step (6), a view of :attr:`state`."""
        return self._qb

    @qb_end.setter
    def qb_end(self, value) -> None:
        self._qb[:] = value

    def reset(self, q0=None, dq0=None, qb0=None):
        """Set the initial pose, rate and ground pose (all default to zero)."""
        q0 = np.zeros(N_DOF) if q0 is None else np.asarray(q0, float)
        dq0 = np.zeros(N_DOF) if dq0 is None else np.asarray(dq0, float)
        qb0 = np.zeros(N_DOF) if qb0 is None else np.asarray(qb0, float)
        self.z = np.concatenate([q0, dq0 - self.Lw @ qb0])
        self.qb_end = qb0

    def outputs(self):
        """Return ``(q, dq)`` at the current point, from the state."""
        return self.z[:N_DOF].copy(), self.z[N_DOF:] + self.Lw @ self.qb_end

    def step(self, h, f, qb, vb):
        """Advance by ``h`` with forces ``f`` held and ground ramp ``qb + vb t``."""
        d = self.disc(h)
        self.z = d.Phi @ self.z + d.Gf @ f + d.Gq @ qb + d.Gv @ vb
        self.qb_end = np.asarray(qb, float) + h * np.asarray(vb, float)
        return self.z

    def step_stacked(self, h, u):
        """:meth:`step` with ``u = [f; q_b; v_b]`` stacked, as the plant FMU holds it.

        One product with ``[Phi Gu]`` on ``[z; u]``: for matrices this small the
        per-call overhead of numpy, not the flops, is the cost.
        """
        d = self.disc(h)
        zu = self._zu
        zu[:2 * N_DOF] = self._z
        zu[2 * N_DOF:] = u
        self._z[:] = self._mv(d.PhiGu, zu)
        self._qb[:] = u[N_ACT:N_ACT + N_DOF] + h * u[N_ACT + N_DOF:]
        return self._z
