"""Margin targets of the sampled loop, the largest step meeting them, the certificate figures."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.gains import GainSet
from ..core.model import AvisModel
from .defaults import CONTROLLER_DELAY, DELAY_MARGIN_TARGET, GAIN_PROBES, MARGIN_DECAY
from .sampled import _boundary, delay_margin_steps, gain_margin, spectral_radius

__all__ = ["meets_targets", "step_limits", "targets_max_step", "SampledMargins",
           "sampled_margins"]

def meets_targets(model: AvisModel, gains: GainSet, h: float, delay: int = CONTROLLER_DELAY,
                  decay: float = MARGIN_DECAY) -> bool:
    """Whether the sampled loop at ``h`` meets the margin targets with room.

    The loop with every extra delay up to
    :data:`~cosim.design.defaults.DELAY_MARGIN_TARGET` steps, with every actuator gain
    of :data:`~cosim.design.defaults.GAIN_PROBES`, and the nominal loop (``delay``
    steps) all have a spectral radius of at most ``exp(-decay h)``: they decay at
    ``decay`` [rad/s] at least. Checked in that order, and stopped at the first miss.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    delay : int
        The design's delay [steps].
    decay : float
        Decay rate kept at the margins [rad/s] (0: plain stability).
    """
    edge = np.exp(-decay * h) if decay > 0 else 1.0 - 1e-12
    checks = [(delay + extra, 1.0) for extra in range(DELAY_MARGIN_TARGET, 0, -1)]
    checks += [(delay, k) for k in GAIN_PROBES[::-1]] + [(delay, 1.0)]
    return all(spectral_radius(model, gains, h, d, k) <= edge for d, k in checks)


def _scan(ok, h, h_max, iters):
    """From a passing ``h`` up a 5 % grid to the first miss, then bisection; the last pass."""
    while h < h_max:
        nxt = min(h * 1.05, h_max)
        if not ok(nxt):
            return float(_boundary(ok, h, nxt, iters=iters)), h
        h = nxt
    return float(h_max), h


def step_limits(model: AvisModel, gains: GainSet, delay: int = CONTROLLER_DELAY,
                decay: float = MARGIN_DECAY, h_min: float = 1e-5,
                h_max: float = 0.1) -> tuple[float, float]:
    """``(max_step, stability_step)``: the largest steps up to which every step meets the
    targets, and is stable.

    ``max_step`` is the largest ``h`` such that every step in ``[h_min, h]`` passes
    :func:`meets_targets` (on a logarithmic grid of 5 % steps from ``h_min``, then
    by bisection to a relative 1e-6 below the first grid point that misses; 0 if
    ``h_min`` misses): the step the controller FMU enforces. ``stability_step``
    is the same for plain stability with the delay (the edge): the scan goes on
    from the last grid point that met the targets, which is stable too.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    delay : int
        The design's delay [steps].
    decay : float
        Decay rate kept at the margins [rad/s].
    h_min, h_max : float
        Range of steps searched [s].
    """
    def targets(h):
        return meets_targets(model, gains, h, delay, decay)

    def stable(h):
        return spectral_radius(model, gains, h, delay) < 1.0

    if not stable(h_min):
        return 0.0, 0.0
    if not targets(h_min):
        return 0.0, _scan(stable, h_min, h_max, 16)[0]
    max_step, last = _scan(targets, h_min, h_max, 16)
    return max_step, _scan(stable, last, h_max, 16)[0]


def targets_max_step(model: AvisModel, gains: GainSet, delay: int = CONTROLLER_DELAY,
                     decay: float = MARGIN_DECAY, h_min: float = 1e-5,
                     h_max: float = 0.1) -> float:
    """The ``max_step`` of :func:`step_limits`.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    delay : int
        The design's delay [steps].
    decay : float
        Decay rate kept at the margins [rad/s].
    h_min, h_max : float
        Range of steps searched [s].
    """
    return step_limits(model, gains, delay, decay, h_min, h_max)[0]


@dataclass(frozen=True)
class SampledMargins:
    """Certificate of the loop as co-simulated at step ``h`` with the design's delay.

    Parameters
    ----------
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to its force (1: the controller FMU's own delay).
    spectral_radius : float
        Of the sampled loop at ``h``.
    delay_margin_steps : int
        Extra communication delay that keeps the loop stable [steps].
    gain_margin : (float, float)
        Uniform actuator-gain range that keeps it stable.
    max_step : float
        Largest step at which the margin targets hold with room
        (:func:`step_limits`) [s]: what the controller FMU enforces.
    stability_step : float
        Largest stable step with the delay, the edge (:func:`step_limits`) [s].
    margin_decay : float
        The decay rate behind ``max_step`` [rad/s].
    """

    h: float
    delay: int
    spectral_radius: float
    delay_margin_steps: int
    gain_margin: tuple
    max_step: float
    stability_step: float
    margin_decay: float

    def to_dict(self) -> dict:
        return {"controller_step": self.h, "controller_delay_steps": self.delay,
                "sampled_spectral_radius": self.spectral_radius,
                "delay_margin_steps": self.delay_margin_steps,
                "gain_margin": list(self.gain_margin), "max_step": self.max_step,
                "stability_step": self.stability_step,
                "max_step_margin_decay": self.margin_decay}


def sampled_margins(model: AvisModel, gains: GainSet, h: float,
                    delay: int = CONTROLLER_DELAY,
                    decay: float = MARGIN_DECAY) -> SampledMargins:
    """All figures of :class:`SampledMargins` for one gain set.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    delay : int
        The design's delay [steps].
    decay : float
        Decay rate kept at the margins behind ``max_step`` [rad/s].
    """
    max_step, stability_step = step_limits(model, gains, delay, decay)
    return SampledMargins(h, delay, spectral_radius(model, gains, h, delay),
                          delay_margin_steps(model, gains, h, delay),
                          gain_margin(model, gains, h, delay), max_step, stability_step,
                          float(decay))
