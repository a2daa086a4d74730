"""The sampled-data controller of the controller FMU, in plain numpy."""

from __future__ import annotations

import numpy as np

from .gains import check_shape
from .linalg import matvec, state_buffer
from .model import AvisModel
from .parameters import N_ACT, N_CHANNELS, N_DOF, N_SENS
from .program import StepProgram, region, slot, value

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

    #: The native block of :meth:`program`: the state ``[v; f]``, ``[x; v]``, ``f+``,
    #: ``r``, ``R⁺d``, ``r - R⁺d``, ``h (r - R⁺d)``, the stacked gain ``K`` and ``R⁺``.
    PROGRAM_REGIONS = {"state": STATE_SIZE, "xv": N_X + N_DOF, "fn": N_ACT, "r": N_DOF,
                       "ry": N_DOF, "e": N_DOF, "he": N_DOF, "K": N_ACT * (N_X + N_DOF),
                       "Rp": N_DOF * N_SENS}
    #: The value ranges of :meth:`program`: ``x = [d; s; q_b; v_b]``, ``r`` and ``f``.
    PROGRAM_VALUES = {"x": N_X, "r": N_DOF, "f": N_ACT}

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
        self.ordered = bool(ordered)
        self._mv = matvec(self.ordered)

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
        """Change the gains (checked as in the constructor); the state is kept.

        Parameters
        ----------
        F, G, Kff : array_like
            State feedback (6x12), integral gain (6x6) and ground feedforward (6x12).
        """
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

    def program(self, h: float, h_max: float = np.inf) -> StepProgram | None:
        """:meth:`step` as a program, for any step up to ``h_max`` (``h`` only scales the
        integration); None with a force limit (saturation and anti-windup are not linear)
        or when the products are not summed in the fixed order.

        ``f+ = K [x; v]``, ``v+ = v + h (r - R⁺d)``, ``f = f+``: the stacked gain of
        :meth:`stacked_gain` and :attr:`R_pinv`, as :meth:`step` applies them.

        Parameters
        ----------
        h : float
            The step size it is built at [s].
        h_max : float
            The largest step it accepts [s].
        """
        if self.force_limit > 0.0 or not self.ordered:
            return None
        v, f, xv, nxv = region("state"), region("state", N_DOF), region("xv"), N_X + N_DOF
        ops = (("LOAD", xv, value("x"), N_X),
               ("COPY", xv.at(N_X), v, N_DOF),
               ("GEMV", region("fn"), region("K"), xv, N_ACT, nxv),
               ("LOAD", region("r"), value("r"), N_DOF),
               ("GEMV", region("ry"), region("Rp"), xv, N_DOF, N_SENS),
               ("SUB", region("e"), region("r"), region("ry"), N_DOF),
               ("SCALE", region("he"), region("e"), N_DOF, slot("H")),
               ("ADD", v, v, region("he"), N_DOF),
               ("COPY", f, region("fn"), N_ACT),
               ("STORE", value("f"), f, N_ACT))
        return StepProgram(ops, {"K": self.stacked_gain(), "Rp": self.R_pinv}, float(h),
                           np.inf, float(h_max))

    def state_dict(self) -> dict:
        """The state to save (the FMU state's ``internal``): ``v``, ``f``, ``saturated``."""
        return {"v": self.v.copy(), "f": self.f.copy(), "saturated": self.saturated}

    def set_state_dict(self, state: dict) -> None:
        """Restore a state of :meth:`state_dict`.

        Parameters
        ----------
        state : dict
            ``v``, ``f`` and ``saturated``.
        """
        self.v, self.f, self.saturated = state["v"], state["f"], state["saturated"]
