"""Sensor faults of the plant FMU (stuck, biased, dropped out, noisy), in plain numpy."""

from __future__ import annotations

import numpy as np

from .parameters import N_CHANNELS

__all__ = ["SensorFaults", "FAULT_MODES"]

#: Sensor fault modes, as the plant FMU's ``sensor_fault[i]`` Integer parameters.
FAULT_MODES = {0: "none", 1: "stuck", 2: "bias", 3: "dropout", 4: "noise"}
NONE, STUCK, BIAS, DROPOUT, NOISE = range(5)


class SensorFaults:
    """Faults on the 16 sensor channels (``d_x1 .. d_z4``, ``s_x1 .. s_z4``) from ``t_fault``.

    ``stuck`` holds the channel's value of the first point at or after
    ``t_fault``; ``bias`` adds ``value``; ``dropout`` reads 0; ``noise`` adds
    white noise of standard deviation ``value`` (seeded, per point).

    Parameters
    ----------
    modes : array_like of int, shape (16,)
        Fault mode per sensor channel (:data:`FAULT_MODES`).
    values : array_like, shape (16,)
        Bias (mode 2) or noise standard deviation (mode 4) per channel [m or m/s].
    t_fault : float
        Time from which the faults act [s].
    seed : int
        Seed of the fault noise.
    """

    def __init__(self, modes, values, t_fault: float, seed: int = 0):
        self.modes = np.asarray(modes, dtype=int)
        self.values = np.asarray(values, dtype=float)
        self.t_fault = float(t_fault)
        self.active = bool(np.any(self.modes))
        self.held = np.full(N_CHANNELS, np.nan)
        self.rng = np.random.default_rng(seed + 7919)
        self.noise = np.zeros(N_CHANNELS)

    def apply(self, t: float, y) -> None:
        """Fault the sensor vector ``y`` (:data:`N_CHANNELS`) in place at time ``t``."""
        if not self.active or t < self.t_fault - 1e-9:
            return
        m = self.modes
        stuck = m == STUCK
        new = stuck & np.isnan(self.held)
        self.held[new] = y[new]
        y[stuck] = self.held[stuck]
        y[m == BIAS] += self.values[m == BIAS]
        y[m == DROPOUT] = 0.0
        y[m == NOISE] += self.noise[m == NOISE]

    def advance(self) -> None:
        """Draw the noise of the next point."""
        if self.active and np.any(self.modes == NOISE):
            self.noise = self.values * self.rng.standard_normal(N_CHANNELS)

    def state(self) -> dict:
        """The held values, the noise and the generator: finite numbers only (a channel
        not held yet is ``holding = False``, where :attr:`held` has NaN), so that an FMU
        state can refuse every non-finite value."""
        holding = ~np.isnan(self.held)
        return {"held": np.where(holding, self.held, 0.0), "holding": holding,
                "noise": self.noise.copy(), "rng": self.rng.bit_generator.state}

    def set_state(self, s: dict) -> None:
        """Restore what :meth:`state` returned."""
        self.held = np.where(s["holding"], s["held"], np.nan)
        self.noise = s["noise"]
        self.rng.bit_generator.state = s["rng"]
