"""The metric columns of a run (``simulate --metrics``, a sweep row): units, meaning, sign."""

from __future__ import annotations

import math

import numpy as np

from ..core.parameters import AXES, POSE_UNITS
from ..run.metrics import run_metrics

__all__ = ["attenuation_db", "metric_columns", "row_metrics", "COLUMNS", "LEFT_OUT",
           "json_safe"]


def attenuation_db(reference, response):
    """Attenuation in dB, positive when ``response`` moves less than ``reference``:
    ``20 log10(reference / response)``. The bench's "attenuation against the passive
    table" is this with the passive table as the reference; a sweep's
    ``attenuation_dB`` with the ground as the reference.

    Parameters
    ----------
    reference, response : float or array_like
        Amplitudes (peak, RMS or sine amplitude) of the same kind, > 0.
    """
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.asarray(reference, float) / np.asarray(response, float))


_STEP_CROSS = ("largest peak of y, z, phi_x, phi_y, phi_z over the peak of x, in the 1-2 s "
               "window of the x step [rad/m for the rotations]. With ideal steps (rise 0) "
               "the damper's impulse moves the other axes under any sampled controller "
               "(about 2.8 for noninteracting at 0.25 ms); with a rise (--rise-time 0.02) "
               "what is left is the sampling residue, which shrinks with the step (about "
               "0.06)")
#: Every metric column: name -> (unit, meaning, scenarios that have it).
COLUMNS: dict[str, tuple[str, str, tuple]] = {}
_ALL = ("paper-steps", "positioning", "sine", "vc", "table")
for _a, _u in zip(AXES, POSE_UNITS, strict=True):
    COLUMNS[f"peak_{_a}"] = (_u, f"largest absolute value of the top plate's {_a} over the "
                                 "whole run", _ALL)
for _a, _u in zip(AXES, POSE_UNITS, strict=True):
    COLUMNS[f"rms_{_a}"] = (_u, f"RMS of the top plate's {_a} over the whole run", _ALL)
COLUMNS["cross_axis_ratio"] = (
    "m/m, rad/m", "paper-steps: " + _STEP_CROSS + ". positioning: the same for the r_x reference "
    "step. sine: largest steady amplitude of any other axis over the excited axis's "
    "(NaN when the run has not reached steady state, see attenuation_dB)",
    ("paper-steps", "positioning", "sine"))
COLUMNS["attenuation_dB"] = (
    "dB", "attenuation of the ground motion by the table, 20 log10(ground / table), "
    "positive = the table moves less than the ground (the bench's sign). paper-steps: "
    "the x step's size over the peak of x in the 1-2 s window; sine: the ground's "
    "amplitude over the excited axis's steady amplitude at the sine's frequency (a "
    "least-squares fit over the last 1 s; NaN unless the 1 s before gives it to 0.01 dB: "
    "the passive table needs about 20 s, a controlled one 3 s); vc: the floor's RMS vertical "
    "velocity over the table's, after 1 s; table: the ground's RMS pose over the table's "
    "on the axis the ground moves most, after 1 s", ("paper-steps", "sine", "vc", "table"))
COLUMNS["vc_band_max"] = ("m/s", "largest one-third-octave band RMS velocity of the top "
                          "plate over x, y, z (1-80 Hz bands), after 1 s", ("vc",))
COLUMNS["vc_class"] = ("", "tightest vibration criterion (VC-A ... VC-G, ISO-OR) whose band "
                       "limit vc_band_max meets; 'none' above ISO-OR", ("vc",))
#: Why a column is left out of a scenario's table.
LEFT_OUT = {
    "cross_axis_ratio": "defined for a step along x or a sine along one axis only",
    "attenuation_dB": "positioning moves the reference, not the ground: peak_x over the "
                      "0.01 step is its overshoot",
    "vc_band_max": "only the vc scenario is judged by VC class",
    "vc_class": "only the vc scenario is judged by VC class",
}


def metric_columns(scenario: str) -> list[str]:
    """The metric columns a run of ``scenario`` has, in table order.

    Parameters
    ----------
    scenario : str
        The scenario's name.
    """
    return [c for c, (_, _, where) in COLUMNS.items() if scenario in where]


def row_metrics(result, settings) -> dict:
    """A run's metrics as a sweep row holds them: :func:`cosim.run.metrics.run_metrics`,
    the columns of its scenario only, attenuation with the bench's sign.

    Parameters
    ----------
    result : Result
        The run.
    settings : dict
        The scenario's metric settings (``SystemSpec.metrics``).
    """
    m = run_metrics(result, settings)
    if "attenuation_dB" in m:        # run_metrics gives 20 log10(table / ground)
        m["attenuation_dB"] = float(-m["attenuation_dB"])
    return {c: m[c] for c in metric_columns(settings["scenario"])}


def json_safe(metrics: dict) -> dict:
    """The metrics with non-finite numbers as text (``"nan"``, ``"inf"``, as the
    sweep's CSV writes them): JSON has no such numbers.

    Parameters
    ----------
    metrics : dict
        Metric values.
    """
    return {k: v if isinstance(v, str) or math.isfinite(v) else repr(v)
            for k, v in metrics.items()}
