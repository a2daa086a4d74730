"""The bench's positioning steps on the sampled loop: actuator forces and settling times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.gains import GainSet
from ..core.model import AvisModel
from .defaults import (
    CONTROLLER_DELAY,
    REFERENCE_SETTLING_BAND,
    REFERENCE_SPACING,
    REFERENCE_STEP,
)
from .propagate import trajectory_blocks
from .sampled_response import sampled_system

__all__ = ["ReferenceSteps", "reference_steps", "reference_budgets"]


@dataclass(frozen=True)
class ReferenceSteps:
    """The loop's answer to the bench's positioning steps.

    Parameters
    ----------
    step : float
        Size of every step [m or rad].
    spacing : float
        Time from one axis's step to the next one's [s].
    peak_force : numpy.ndarray
        Per axis ``i``: the largest actuator force ``|f_j|`` [N] from its step to the
        next one (the earlier axes held at their steps).
    settling_s : numpy.ndarray
        Per axis: the time from its step to the first sample after the last one at
        which its pose is outside ``band`` of the step, within its window [s]
        (``inf``: still outside at the window's last sample).
    band : float
        The settling band, relative to the step.
    """

    step: float
    spacing: float
    peak_force: np.ndarray
    settling_s: np.ndarray
    band: float

    @property
    def worst_force(self) -> float:
        """The largest actuator force over the whole sequence [N]."""
        return float(self.peak_force.max())

    @property
    def worst_settling(self) -> float:
        """The longest settling time over the axes [s]."""
        return float(self.settling_s.max())

    def to_dict(self) -> dict:
        return {"reference_step": self.step, "reference_step_spacing_s": self.spacing,
                "reference_peak_force": self.worst_force,
                "reference_peak_force_per_axis": [float(x) for x in self.peak_force],
                "reference_settling_time": self.worst_settling,
                "reference_settling_time_per_axis": [float(x) for x in self.settling_s],
                "reference_settling_band": self.band}


def reference_steps(model: AvisModel, gains: GainSet, h: float,
                    delay: int = CONTROLLER_DELAY, step: float = REFERENCE_STEP,
                    spacing: float = REFERENCE_SPACING,
                    band: float = REFERENCE_SETTLING_BAND) -> ReferenceSteps | None:
    """Run the bench's positioning scenario on the sampled loop: ``r_x`` steps by
    ``step`` at ``t_0``, ``r_y`` one ``spacing`` later, ... ``r_phi_z`` last, each held.

    The loop as co-simulated (:func:`~cosim.design.sampled_response.sampled_system`:
    the plant FMU's exact steps, the controller FMU's law one step late, ``delay``
    steps in all), from rest, the reference sampled at ``t_k``; the actuator forces
    are ``Ba⁺`` times the generalised forces the plant holds, as the controller FMU
    outputs them. None when the loop is unstable at ``h`` (it has no steady state).

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The controller.
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to its force.
    step : float
        Size of the steps [m or rad].
    spacing : float
        Time between the steps [s].
    band : float
        Half-width of the settling band, relative to the step.
    """
    sys = sampled_system(model, gains, h, delay)
    if np.abs(np.linalg.eigvals(sys.A)).max() >= 1.0:
        return None
    n_win = int(round(spacing / h))
    n = sys.A.shape[0]
    Aa = np.zeros((n + 6, n + 6))                 # the references as states, held
    Aa[:n, :n], Aa[:n, n:], Aa[n:, n:] = sys.A, sys.Br, np.eye(6)
    X = np.empty((6 * n_win, n))
    x = np.zeros(n + 6)
    for axis in range(6):
        x[n + axis] = step                         # sampled at the window's first t_k
        for start, block in trajectory_blocks(Aa, x, n_win):
            X[axis * n_win + start:axis * n_win + start + len(block)] = block[:, :n]
        x = Aa @ block[-1]
    forces = np.abs(X @ (np.asarray(model.Ba_pinv) @ sys.Cu).T)     # (samples, 8)
    pose = X @ sys.Cy.T
    peak = np.empty(6)
    settling = np.empty(6)
    for axis in range(6):
        win = slice(axis * n_win, (axis + 1) * n_win)
        peak[axis] = forces[win].max()
        outside = np.flatnonzero(np.abs(pose[win, axis] - step) > band * step)
        if outside.size == 0:
            settling[axis] = 0.0
        elif outside[-1] == n_win - 1:
            settling[axis] = np.inf
        else:
            settling[axis] = (outside[-1] + 1) * h
    return ReferenceSteps(float(step), float(spacing), peak, settling, float(band))


def reference_budgets(model: AvisModel, force_limit: float, step: float,
                      held: bool = True) -> np.ndarray:
    """Per axis ``i``, the largest generalised force per unit reference step [N/m or
    N m/rad] that keeps every actuator within ``force_limit`` during a step of
    ``step`` on that axis.

    The axis's force reaches the actuators through its column ``a = Ba⁺[:, i]``, as the
    controller FMU spreads it; with ``held``, on top of the static forces ``s = Ba⁺ K
    r`` that hold the earlier axes of the bench's sequence at their steps (``r``: the
    step on every axis before ``i``; the loop's steady state is ``U = K r`` whatever
    the gains). A peak ``P`` of the axis's force in the step's direction then asks
    ``sign(a_j) s_j + |a_j| P`` of actuator ``j``, so the budget is ``min_j
    (force_limit - sign(a_j) s_j) / (|a_j| step)``; without ``held`` it is
    ``force_limit / (max_j |a_j| step)``. The forces that cancel the cross terms while
    the axis moves are not in it: the assembled loop's run of the sequence
    (:func:`reference_steps`) is the measurement.

    Parameters
    ----------
    model : AvisModel
        The table.
    force_limit : float
        Largest actuator force [N].
    step : float
        Size of the reference step [m or rad].
    held : bool
        Count the forces holding the earlier axes of the sequence.
    """
    Bp = np.asarray(model.Ba_pinv)
    K = np.asarray(model.K)
    out = np.empty(6)
    for i in range(6):
        a = Bp[:, i]
        r = np.where(np.arange(6) < i, step, 0.0) if held else np.zeros(6)
        s = Bp @ (K @ r)
        used = np.abs(a) > 1e-12 * np.abs(a).max()
        out[i] = np.min((force_limit - np.sign(a[used]) * s[used]) / (np.abs(a[used]) * step))
    return out
