"""Monolithic sampled-data reference: the co-simulated loop as one numpy loop, same matrices."""

from __future__ import annotations

import numpy as np

from .control_law import SampledController
from .gains import GainSet
from .ground import GroundSignal
from .model import AvisModel
from .plant import Plant

__all__ = ["sampled_loop"]


def sampled_loop(model: AvisModel, gains: GainSet | None, ground: GroundSignal, step: float,
                 n_steps: int, feedforward: bool | None = None, references=(),
                 start: float = 0.0, delay: int = 0, plant: Plant | None = None):
    """Run the plant, the ground signal and the sampled controller with the master's timing.

    At ``t_k = start + k*step``: ground ``(q_b, v_b)``; plant outputs, from its
    state; the controller's forces, computed at ``t_k-1`` (zero at the first
    point); then the plant advances with the forces held and the ground
    ramped, and the controller samples the sensors, the ground and ``r`` of
    ``t_k``. ``delay`` makes the controller's inputs arrive that many steps
    late (zeros before), as the master's communication delay does.
    ``references`` holds ``(time, axis, value)`` set-points. ``gains=None``
    leaves the forces at zero (the passive table). ``plant`` is the plant core the
    plant FMU runs, with its faults, noise, saturation or payload (default: the
    plain table of ``model``'s parameters). Returns ``(t, pose, rate, forces)``.

    Parameters
    ----------
    model : AvisModel
        The table (the default plant core uses its parameters).
    gains : GainSet or None
        The controller; ``None`` for the passive table.
    ground : GroundSignal
        The ground motion.
    step : float
        Communication step [s].
    n_steps : int
        Number of steps.
    feedforward : bool, optional
        Ground feedforward on or off (default: the set's own).
    references : sequence of (time, axis, value)
        Reference set-points.
    start : float
        Start time [s].
    delay : int
        Communication delay of the controller's inputs [steps].
    plant : Plant, optional
        The plant core, with its faults, noise, saturation or payload.
    """
    plant = Plant(model.params) if plant is None else plant
    law = None
    if gains is not None:
        ff = gains.feedforward if feedforward is None else feedforward
        law = SampledController(model, gains.F, gains.G, gains.Kff, ground_feedforward=ff)
    r = np.zeros(6)
    events = sorted(references)
    ev = 0
    t = start + np.arange(n_steps + 1) * step
    pose = np.empty((n_steps + 1, 6))
    rate = np.empty((n_steps + 1, 6))
    forces = np.zeros((n_steps + 1, 8))
    ring = np.zeros((delay + 1, 34))           # controller inputs [d; s; q_b; v_b; r]
    for k, tk in enumerate(t):
        while ev < len(events) and events[ev][0] <= tk + 1e-9 * step:
            r[events[ev][1]] = events[ev][2]
            ev += 1
        qb, vb = ground(tk)
        y = plant.outputs(tk)                    # [q; dq; d; s]
        pose[k], rate[k] = y[:6], y[6:12]
        if law is not None:
            forces[k] = law.f
            x = ring[k % (delay + 1)]
            x[:16], x[16:22], x[22:28], x[28:] = y[12:], qb, vb, r
        if k == n_steps:
            break
        plant.step(tk, step, np.concatenate([forces[k], qb, vb]))
        if law is not None:
            x = ring[(k - delay) % (delay + 1)] if k >= delay else np.zeros(34)
            law.step(step, x[:28], x[28:])
    return t, pose, rate, forces
