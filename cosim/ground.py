"""Ground-motion signals: the paper's Fig. 4 step schedule, ideal or raised-cosine."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError

__all__ = ["PAPER_STEPS", "step_schedule"]

#: Fig. 4 (NOTES §5): 0.01 m or 0.01 rad in x, y, z, phi_x, phi_y, phi_z at t = 1..6 s.
PAPER_STEPS = tuple((float(i + 1), i, 0.01) for i in range(6))


def step_schedule(t, steps=PAPER_STEPS, rise_time: float = 0.0):
    """Ground pose ``q_b(t)`` and rate ``dq_b(t)`` for a list of steps.

    Each step ``(t_on, axis, amplitude)`` is a raised cosine of duration
    ``rise_time`` starting at ``t_on``; ``rise_time = 0`` is an ideal step
    (rate zero, the impulse is left to the plant, NOTES §1). The rate is the
    exact derivative of the pose. Returns two arrays of shape ``(len(t), 6)``.
    """
    if not (np.isfinite(rise_time) and rise_time >= 0):
        raise ParameterError(f"rise_time must be >= 0, got {rise_time!r}")
    t = np.atleast_1d(np.asarray(t, float))
    q = np.zeros((t.size, 6))
    dq = np.zeros((t.size, 6))
    for t_on, axis, amp in steps:
        if rise_time == 0.0:
            q[:, axis] += amp * (t >= t_on)
            continue
        s = np.clip((t - t_on) / rise_time, 0.0, 1.0)
        q[:, axis] += amp * 0.5 * (1.0 - np.cos(np.pi * s))
        inside = (t > t_on) & (t < t_on + rise_time)
        dq[:, axis] += np.where(inside, amp * 0.5 * np.pi / rise_time * np.sin(np.pi * s), 0.0)
    return q, dq
