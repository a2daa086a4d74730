"""Monolithic sampled-data reference: the co-simulated loop as one numpy loop, same matrices."""

from __future__ import annotations

import numpy as np

from .control_law import SampledController
from .discretize import PlantStepper
from .gains import GainSet
from .ground import GroundSignal
from .model import AvisModel

__all__ = ["sampled_loop"]


def sampled_loop(model: AvisModel, gains: GainSet | None, ground: GroundSignal, step: float,
                 n_steps: int, feedforward: bool | None = None, references=(),
                 start: float = 0.0):
    """Run the plant, the ground signal and the sampled controller with the master's timing.

    At ``t_k = start + k*step``: ground ``(q_b, v_b)``; plant outputs; sensors;
    forces from the controller; then the plant advances with the forces held
    and the ground ramped, and the integrator with ``r - R⁺ d``. ``references``
    holds ``(time, axis, value)`` set-points. ``gains=None`` leaves the forces
    at zero (the passive table). Returns ``(t, pose, rate, forces)``.
    """
    plant = PlantStepper(model)
    law = None
    if gains is not None:
        ff = gains.feedforward if feedforward is None else feedforward
        law = SampledController(model, gains.F, gains.G, gains.Kff, ground_feedforward=ff)
    R = np.array(model.R)
    r = np.zeros(6)
    events = sorted(references)
    ev = 0
    t = start + np.arange(n_steps + 1) * step
    pose = np.empty((n_steps + 1, 6))
    rate = np.empty((n_steps + 1, 6))
    forces = np.zeros((n_steps + 1, 8))
    for k, tk in enumerate(t):
        while ev < len(events) and events[ev][0] <= tk + 1e-9 * step:
            r[events[ev][1]] = events[ev][2]
            ev += 1
        qb, vb = ground(tk)
        q, dq = plant.outputs(qb)
        pose[k], rate[k] = q, dq
        if law is not None:
            d, s = R @ q, R @ dq
            forces[k] = law.forces(d, s, qb, vb)
        if k == n_steps:
            break
        plant.step(step, forces[k], qb, vb)
        if law is not None:
            law.advance(step, d, r)
    return t, pose, rate, forces
