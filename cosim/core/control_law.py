"""The sampled-data controller of the controller FMU, in plain numpy."""

from __future__ import annotations

import numpy as np

from .gains import check_shape
from .linalg import matvec, state_buffer
from .model import AvisModel
from .parameters import N_ACT, N_CHANNELS, N_DOF, N_SENS

#: [d; s; q_b; v_b]: the sensors and the ground pose and rate the law samples.
N_X = N_CHANNELS + 2 * N_DOF

#: Size of a :class:`SampledController` state buffer ``[v; f]``.
STATE_SIZE = N_DOF + N_ACT

__all__ = ["SampledController", "N_X", "STATE_SIZE"]


class SampledController:
    """``f = Ba⁺ (-F [Ŷ; V̂] + G v + Kff [q_b; v_b])``, ``v+ = v + h (r - Ŷ)``, one step late.

    ``Ŷ = R⁺ d`` and ``V̂ = R⁺ s`` are reconstructed from the displacement
    and velocity sensors. The controller has one sample of computation
    delay, as a digital controller on real hardware: the forces it outputs
    over ``[t_k, t_k+1)`` (:attr:`f`) were computed from its inputs at
    ``t_k-1``, so no output depends on a current input and every master, in
    any call order, runs the same loop. :meth:`step` computes the command
    from the inputs at ``t_k`` (it becomes :attr:`f` at ``t_k+1``) and
    integrates ``v``. Before the first step the output is zero. With a
    force limit ``> 0`` the command is clipped and the integrator is held
    while any actuator saturates (conditional integration, a simple
    anti-windup).

    Parameters
    ----------
    model : AvisModel
        The table whose ``Ba⁺`` and ``R⁺`` map forces and sensors.
    F, G, Kff : array_like
        State feedback (6x12), integral gain (6x6) and ground feedforward (6x12).
    ground_feedforward : bool
        Whether ``Kff`` acts (default True).
    force_limit : float
        Saturation of each force command [N], with anti-windup (0 = off).
    state : numpy.ndarray, optional
        Buffer ``[v; f]`` (14) of the state, used in place as it is (default: a new one
        of zeros). Every update writes into it, so a holder of its address (the FMU's
        C binary) always sees the current state.
    ordered : bool
        Sum the products in the fixed order of
        :func:`~cosim.core.linalg.ordered_matvec` (the controller FMUs do), not BLAS's.
    """

    def __init__(self, model: AvisModel, F, G, Kff, ground_feedforward: bool = True,
                 force_limit: float = 0.0, state: np.ndarray | None = None,
                 ordered: bool = False):
        self.Ba_pinv = np.array(model.Ba_pinv)
        self.R_pinv = np.array(model.R_pinv)
        self.set_gains(F, G, Kff)
        self.ground_feedforward = bool(ground_feedforward)
        self.force_limit = float(force_limit)
        state = state_buffer(state, STATE_SIZE)
        self.state = state
        self._v, self._f = state[:N_DOF], state[N_DOF:]
        self.saturated = False
        self._mv = matvec(ordered)

    @property
    def v(self) -> np.ndarray:
        """The integrator state (6), a view of :attr:`state`; assigning copies into it."""
        return self._v

    @v.setter
    def v(self, value) -> None:
        self._v[:] = value

    @property
    def f(self) -> np.ndarray:
        """The force command held over the current step (8), a view of :attr:`state`."""
        return self._f

    @f.setter
    def f(self, value) -> None:
        self._f[:] = value

    def set_gains(self, F, G, Kff):
        self.F = check_shape("F", F, (N_DOF, 2 * N_DOF))
        self.G = check_shape("G", G, (N_DOF, N_DOF))
        self.Kff = check_shape("Kff", Kff, (N_DOF, 2 * N_DOF))
        # fold allocation and reconstruction into the gains once, not per step
        Kd = -self.Ba_pinv @ self.F[:, :N_DOF] @ self.R_pinv
        Ks = -self.Ba_pinv @ self.F[:, N_DOF:] @ self.R_pinv
        Kv = self.Ba_pinv @ self.G
        Kq = self.Ba_pinv @ self.Kff[:, :N_DOF]
        Kvb = self.Ba_pinv @ self.Kff[:, N_DOF:]
        # stacked gains on [d; s; q_b; v_b; v] (34), with and without the feedforward
        self._Kin = np.hstack([Kd, Ks, Kq, Kvb, Kv])
        self._Kin_noff = np.hstack([Kd, Ks, np.zeros((N_ACT, 2 * N_DOF)), Kv])
        self._xv = np.zeros(N_X + N_DOF)

    def reset(self):
        """Integrator and held output to zero (the state before the first step)."""
        self.state[:] = 0.0
        self.saturated = False

    def stacked_gain(self) -> np.ndarray:
        """The gain ``K`` (8x34) of ``f = K [d; s; q_b; v_b; v]``, as the step applies it
        (without ``Kff`` when the feedforward is off)."""
        return self._Kin if self.ground_feedforward else self._Kin_noff

    def command(self, x) -> np.ndarray:
        """Force command for ``x = [d; s; q_b; v_b]`` (28) and the current ``v``.

        Sets :attr:`saturated`; changes nothing else.
        """
        K = self._Kin if self.ground_feedforward else self._Kin_noff
        xv = self._xv
        xv[:N_X] = x
        xv[N_X:] = self.v
        f = self._mv(K, xv)
        if self.force_limit > 0.0:
            lim = self.force_limit
            self.saturated = bool(np.any(np.abs(f) > lim))
            np.clip(f, -lim, lim, out=f)
        return f

    def step(self, h, x, r) -> np.ndarray:
        """Sample ``x = [d; s; q_b; v_b]`` and ``r`` at ``t_k``; advance to ``t_k + h``.

        The command from these inputs becomes the output :attr:`f` (returned);
        ``v`` integrates ``r - R⁺ d`` (forward Euler), unless the command saturates.
        """
        f = self.command(x)
        if not (self.force_limit > 0.0 and self.saturated):
            self.v = self.v + h * (np.asarray(r) - self._mv(self.R_pinv, x[:N_SENS]))
        self.f = f
        return f
