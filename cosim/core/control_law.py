"""The sampled-data controller of the controller FMU, in plain numpy."""

from __future__ import annotations

import numpy as np

from .gains import check_shape
from .model import AvisModel
from .parameters import N_ACT, N_CHANNELS, N_DOF, N_SENS

#: [d; s; q_b; v_b]: the sensors and the ground pose and rate the law samples.
N_X = N_CHANNELS + 2 * N_DOF

__all__ = ["SampledController"]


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
    """

    def __init__(self, model: AvisModel, F, G, Kff, ground_feedforward: bool = True,
                 force_limit: float = 0.0):
        self.Ba_pinv = np.array(model.Ba_pinv)
        self.R_pinv = np.array(model.R_pinv)
        self.set_gains(F, G, Kff)
        self.ground_feedforward = bool(ground_feedforward)
        self.force_limit = float(force_limit)
        self.v = np.zeros(N_DOF)
        self.f = np.zeros(N_ACT)
        self.saturated = False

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
        self.v = np.zeros(N_DOF)
        self.f = np.zeros(N_ACT)
        self.saturated = False

    def command(self, x) -> np.ndarray:
        """Force command for ``x = [d; s; q_b; v_b]`` (28) and the current ``v``.

        Sets :attr:`saturated`; changes nothing else.
        """
        K = self._Kin if self.ground_feedforward else self._Kin_noff
        xv = self._xv
        xv[:N_X] = x
        xv[N_X:] = self.v
        f = K @ xv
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
            self.v = self.v + h * (np.asarray(r) - self.R_pinv @ x[:N_SENS])
        self.f = f
        return f
