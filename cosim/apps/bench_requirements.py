"""The bench's requirements and settings: defaults, and a TOML file that overrides them."""

from __future__ import annotations

import copy
import sys

import numpy as np

from .bench_interface import BenchError

__all__ = ["DEFAULT_REQUIREMENTS", "load_requirements", "noise_levels"]

#: Defaults, after vendor figures for isolation tables: active tables isolate from
#: about 0.7 Hz up with no resonance amplification, settle fast, and the passive table
#: amplifies 4-9x. docs/bench.md gives each one's scenario and method.
DEFAULT_REQUIREMENTS = {
    "stability": {"max_pose": 0.05, "settled_fraction": 0.01},
    "attenuation": {"frequencies_hz": [1.0, 2.0, 5.0, 10.0], "min_dB": [10.0, 10.0, 0.0, 0.0],
                    "axes": ["x", "z"], "amplitude": 1e-4, "window_s": 2.0,
                    "settle_tol_dB": 0.02, "passive_duration_s": 24.0,
                    "max_duration_s": 32.0},
    "cross_axis": {"max_peak": 1e-4},
    # the reference step: 1 mm or 1 mrad, within a voice-coil table's stroke of a few mm
    "settling": {"max_time_s": 0.5, "band": 0.02, "step": 1e-3},
    "force": {"limit_N": 1000.0},
    "vc": {"floor": "VC-A", "required": "VC-C", "duration_s": 30.0, "settle_s": 1.5,
           "passive_settle_s": 8.0, "seeds": 3},
    "transmissibility": {"duration_s": 32.0, "settle_s": 2.0, "passive_settle_s": 12.0,
                         "segment_s": 8.0, "amplitude": 1e-5, "f_hi_hz": 100.0,
                         "min_coherence": 0.9},
    "realtime": {"max_miss_fraction": 0.001, "max_lateness_s": 0.005},
    "noise": {"displacement_m_per_rtHz": 1e-10, "velocity_m_s_per_rtHz": 2e-9},
}


def load_requirements(path=None) -> dict:
    """The defaults, overridden by a TOML file's tables of the same names.

    Parameters
    ----------
    path : str or Path, optional
        A TOML file overriding the defaults.
    """
    req = copy.deepcopy(DEFAULT_REQUIREMENTS)
    if path is None:
        return req
    if sys.version_info >= (3, 11):
        import tomllib
    else:   # pragma: no cover
        import tomli as tomllib
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise BenchError(f"--requirements {str(path)!r} cannot be read: "
                         f"{exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BenchError(f"--requirements {str(path)!r} is not valid TOML: {exc}") from None
    for key, table in data.items():
        if key not in req:
            raise BenchError(f"{path}: unknown requirement table [{key}]; expected one of "
                             f"{sorted(req)}")
        if not isinstance(table, dict):
            raise BenchError(f"{path}: {key} = {table!r}; expected a table [{key}]")
        unknown = set(table) - set(req[key])
        if unknown:
            raise BenchError(f"{path}: [{key}] has unknown keys {sorted(unknown)}; expected "
                             f"{sorted(req[key])}")
        for name, value in table.items():
            default = req[key][name]
            ok = (bool(value) and all(_like(v, default[0]) for v in value)
                  if isinstance(default, list) else _like(value, default))
            if not (isinstance(value, list) == isinstance(default, list) and ok):
                raise BenchError(f"{path}: [{key}] {name} = {value!r}; expected "
                                 f"{_kind_of(default)} like the default {default!r}")
        req[key].update(table)
    a = req["attenuation"]
    if len(a["frequencies_hz"]) != len(a["min_dB"]):
        raise BenchError(f"{path}: [attenuation] frequencies_hz has {len(a['frequencies_hz'])} "
                         f"entries and min_dB {len(a['min_dB'])}; expected one limit per "
                         "frequency")
    if req["settling"]["step"] <= 0:
        raise BenchError(f"{path}: [settling] step = {req['settling']['step']!r}; expected "
                         "a positive size of the reference step [m or rad]")
    if int(req["vc"]["seeds"]) != req["vc"]["seeds"] or req["vc"]["seeds"] < 1:
        raise BenchError(f"{path}: [vc] seeds = {req['vc']['seeds']!r}; expected a whole "
                         "number >= 1")
    return req


def _like(v, d) -> bool:
    if isinstance(d, str):
        return isinstance(v, str)
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def _kind_of(default) -> str:
    if isinstance(default, list):
        return "a list of " + ("strings" if isinstance(default[0], str) else "numbers")
    return "a string" if isinstance(default, str) else "a finite number"


def noise_levels(req: dict, step: float) -> dict:
    """The plant's sensor-noise start values for the requirements' noise densities:
    white noise up to the Nyquist frequency of ``step`` has the standard deviation
    ``density * sqrt(1 / (2 step))`` per sample.

    Parameters
    ----------
    req : dict
        :func:`load_requirements`.
    step : float
        Communication step [s].
    """
    k = np.sqrt(1.0 / (2.0 * step))
    n = req["noise"]
    return {"sensor_noise_d": float(n["displacement_m_per_rtHz"] * k),
            "sensor_noise_s": float(n["velocity_m_s_per_rtHz"] * k)}
