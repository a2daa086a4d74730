"""The sampled-data controller of the controller FMU, in plain numpy."""

from __future__ import annotations

import numpy as np

from .gains import check_shape
from .model import AvisModel

__all__ = ["SampledController"]


class SampledController:
    """``f = Ba⁺ (-F [Ŷ; V̂] + G v + Kff [q_b; v_b])``, ``v+ = v + h (r - Ŷ)``.

    ``Ŷ = R⁺ d`` and ``V̂ = R⁺ s`` are reconstructed from the displacement
    and velocity sensors. Outputs are direct feedthrough of the inputs at
    ``t_k``; :meth:`advance` integrates over the step. With a force limit
    ``> 0`` the forces are clipped and the integrator is held while any
    actuator saturates (conditional integration, a simple anti-windup).
    """

    def __init__(self, model: AvisModel, F, G, Kff, ground_feedforward: bool = True,
                 force_limit: float = 0.0):
        self.Ba_pinv = np.array(model.Ba_pinv)
        self.R_pinv = np.array(model.R_pinv)
        self.set_gains(F, G, Kff)
        self.ground_feedforward = bool(ground_feedforward)
        self.force_limit = float(force_limit)
        self.v = np.zeros(6)
        self.saturated = False

    def set_gains(self, F, G, Kff):
        self.F = check_shape("F", F, (6, 12))
        self.G = check_shape("G", G, (6, 6))
        self.Kff = check_shape("Kff", Kff, (6, 12))
        # fold allocation and reconstruction into the gains once, not per step
        self._Kd = -self.Ba_pinv @ self.F[:, :6] @ self.R_pinv
        self._Ks = -self.Ba_pinv @ self.F[:, 6:] @ self.R_pinv
        self._Kv = self.Ba_pinv @ self.G
        self._Kq = self.Ba_pinv @ self.Kff[:, :6]
        self._Kvb = self.Ba_pinv @ self.Kff[:, 6:]
        # stacked gains on [d; s; q_b; v_b; v] (34), with and without the feedforward
        self._Kin = np.hstack([self._Kd, self._Ks, self._Kq, self._Kvb, self._Kv])
        self._Kin_noff = np.hstack([self._Kd, self._Ks, np.zeros((8, 12)), self._Kv])
        self._xv = np.zeros(34)

    def forces(self, d, s, qb, vb):
        """Actuator forces ``f`` (8) at the current point."""
        f = self._Kd @ d + self._Ks @ s + self._Kv @ self.v
        if self.ground_feedforward:
            f = f + self._Kq @ qb + self._Kvb @ vb
        if self.force_limit > 0.0:
            lim = self.force_limit
            self.saturated = bool(np.any(np.abs(f) > lim))
            f = np.clip(f, -lim, lim)
        return f

    def forces_stacked(self, x):
        """:meth:`forces` with ``x = [d; s; q_b; v_b]`` (28) stacked, as the FMU holds it."""
        K = self._Kin if self.ground_feedforward else self._Kin_noff
        xv = self._xv
        xv[:28] = x
        xv[28:] = self.v
        f = K @ xv
        if self.force_limit > 0.0:
            lim = self.force_limit
            self.saturated = bool(np.any(np.abs(f) > lim))
            f = np.clip(f, -lim, lim)
        return f

    def advance(self, h, d, r):
        """Integrate ``v`` over a step of length ``h`` (forward Euler, sampled)."""
        err = np.asarray(r) - self.R_pinv @ d
        if self.force_limit > 0.0 and self.saturated:
            return self.v
        self.v = self.v + h * err
        return self.v
