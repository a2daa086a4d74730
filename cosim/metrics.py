"""Summary metrics of one co-simulation run: peaks, RMS, cross-axis ratio, attenuation, VC class."""

from __future__ import annotations

import numpy as np

from .ground import VC_CLASSES, third_octave_bands
from .parameters import AXES

__all__ = ["run_metrics", "METRIC_COLUMNS", "vc_class_reached", "band_rms", "divergence",
           "DIVERGED"]

RATES = ("v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z")
METRIC_COLUMNS = ([f"peak_{a}" for a in AXES] + [f"rms_{a}" for a in AXES]
                  + ["cross_axis_ratio", "attenuation_dB", "vc_band_max", "vc_class"])
#: A run whose pose leaves this box [m or rad] has diverged (an unstable parameter set).
DIVERGED = 1.0


def divergence(result, limit: float = DIVERGED):
    """First point where the plant's pose is non-finite or leaves ``limit`` (m or rad).

    Returns ``(row, column, value)`` or ``None`` when the run stayed bounded (or
    recorded no pose).
    """
    cols = [c for c in (f"plant.{a}" for a in AXES) if c in result.columns]
    if not cols:
        return None
    P = np.column_stack([result[c] for c in cols])
    bad = ~np.isfinite(P) | (np.abs(np.nan_to_num(P, nan=np.inf)) > limit)
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size == 0:
        return None
    k = int(rows[0])
    j = int(np.argmax(bad[k]))
    return k, cols[j], float(P[k, j])


def band_rms(t, v, f_lo=1.0, f_hi=80.0):
    """RMS of ``v`` in each one-third-octave band from its FFT (Parseval), per band."""
    t = np.asarray(t)
    v = np.asarray(v) - np.mean(v)
    n = v.size
    dt = t[1] - t[0]
    spec = np.fft.rfft(v)
    f = np.fft.rfftfreq(n, dt)
    power = np.abs(spec) ** 2 / n ** 2
    power[1:-1] *= 2.0                                   # one-sided
    fc, lo, hi = third_octave_bands(f_lo, f_hi)
    return fc, np.array([np.sqrt(power[(f >= a) & (f < b)].sum()) for a, b in zip(lo, hi,
                                                                                 strict=True)])


def vc_class_reached(level: float) -> str:
    """Tightest vibration criterion whose band limit the level meets ('none' if above ISO-OR)."""
    ok = [(lim, name) for name, lim in VC_CLASSES.items() if level <= lim]
    return min(ok)[1] if ok else "none"


def run_metrics(result, scenario: str, amplitude: float = 0.01, window=(1.0, 2.0),
                settle: float = 1.0) -> dict:
    """Metrics of a run of ``scenario`` from its recorded plant pose and rates.

    * ``peak_*``, ``rms_*``: per pose DoF over the whole run [m, rad];
    * step scenarios (the x step at t = 1 s): ``cross_axis_ratio`` is the largest
      peak of any other DoF in ``window`` over the peak of x there, and
      ``attenuation_dB`` is ``20 log10(peak x / step size)``;
    * ``sine``: amplitude ratios from the steady state after ``settle`` s;
    * ``vc``: the top plate's largest one-third-octave RMS velocity over x, y, z
      (after ``settle`` s) and the class it meets; attenuation of the vertical RMS
      velocity against the floor's.
    Raises ``FloatingPointError`` when the run diverged (non-finite or beyond 1 m/rad).
    """
    t = result.time
    P = np.column_stack([result[f"plant.{a}"] for a in AXES])
    if not np.all(np.isfinite(P)) or np.abs(P).max() > DIVERGED:
        raise FloatingPointError(f"run diverged: max |pose| = {np.nanmax(np.abs(P)):.3g} "
                                 f"(limit {DIVERGED:g} m or rad)")
    out = {f"peak_{a}": float(np.abs(P[:, i]).max()) for i, a in enumerate(AXES)}
    out.update({f"rms_{a}": float(np.sqrt(np.mean(P[:, i] ** 2))) for i, a in enumerate(AXES)})
    out.update({"cross_axis_ratio": np.nan, "attenuation_dB": np.nan, "vc_band_max": np.nan,
                "vc_class": ""})
    if scenario in ("paper-steps", "positioning", "table"):
        sel = (t >= window[0]) & (t < window[1])
        if sel.any():
            pk = np.abs(P[sel]).max(axis=0)
            if pk[0] > 0:
                out["cross_axis_ratio"] = float(pk[1:].max() / pk[0])
                out["attenuation_dB"] = float(20 * np.log10(pk[0] / amplitude))
    elif scenario == "sine":
        sel = t >= settle
        amps = np.abs(P[sel] - P[sel].mean(axis=0)).max(axis=0)
        k = int(np.argmax(amps))
        others = np.delete(amps, k)
        out["cross_axis_ratio"] = float(others.max() / amps[k]) if amps[k] > 0 else np.nan
        out["attenuation_dB"] = float(20 * np.log10(amps[k] / amplitude))
    elif scenario == "vc":
        sel = t >= settle
        levels = []
        for name in RATES[:3]:
            _, b = band_rms(t[sel], result[f"plant.{name}"][sel])
            levels.append(b.max())
        out["vc_band_max"] = float(max(levels))
        out["vc_class"] = vc_class_reached(out["vc_band_max"])
        top = np.sqrt(np.mean(result["plant.v_z"][sel] ** 2))
        if "ground.v_zb" in result.columns:
            floor = np.sqrt(np.mean(result["ground.v_zb"][sel] ** 2))
            out["attenuation_dB"] = float(20 * np.log10(top / floor))
    return out
