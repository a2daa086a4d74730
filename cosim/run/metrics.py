"""Summary metrics of one co-simulation run: peaks, RMS, cross-axis ratio, attenuation, VC class."""

from __future__ import annotations

import numpy as np

from ..core.ground import GROUND_NAMES, VC_CLASSES, third_octave_bands
from ..core.parameters import AXES
from .frequency import steady_sine

__all__ = ["run_metrics", "metric_settings", "METRIC_COLUMNS", "vc_class_reached", "band_rms",
           "divergence", "DIVERGED", "settling_time"]

RATES = ("v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z")
METRIC_COLUMNS = ([f"peak_{a}" for a in AXES] + [f"rms_{a}" for a in AXES]
                  + ["cross_axis_ratio", "attenuation_dB", "vc_band_max", "vc_class"])
#: A run whose pose leaves this box [m or rad] has diverged (an unstable parameter set).
DIVERGED = 1.0


def divergence(result, limit: float = DIVERGED):
    """First point where the plant's pose is non-finite or leaves ``limit`` (m or rad).

    Returns ``(row, column, value)`` or ``None`` when the run stayed bounded (or
    recorded no pose).

    Parameters
    ----------
    result : Result
        A run.
    limit : float
        Largest plausible pose [m or rad].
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
    """RMS of ``v`` in each one-third-octave band from its FFT (Parseval), per band.

    Parameters
    ----------
    t, v : array_like
        Equally spaced times [s] and a velocity [m/s].
    f_lo, f_hi : float
        Band range [Hz].
    """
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
    """Tightest vibration criterion whose band limit the level meets ('none' if above ISO-OR).

    Parameters
    ----------
    level : float
        Largest one-third-octave RMS velocity [m/s].
    """
    ok = [(lim, name) for name, lim in VC_CLASSES.items() if level <= lim]
    return min(ok)[1] if ok else "none"


def metric_settings(scenario: str, **kw) -> dict:
    """The settings :func:`run_metrics` reads for a run of ``scenario``.

    ``step_size`` [m or rad] and ``window`` [s] for the step scenarios (the x
    step at 1 s), ``amplitude``, ``axis`` and ``freq`` [Hz] for ``sine``, ``settle``
    [s] for ``sine``, ``vc`` and ``table``. Unknown keys are refused.

    Parameters
    ----------
    scenario : str
        The scenario's name.
    """
    out = {"scenario": scenario, "step_size": 0.01, "window": [1.0, 2.0],
           "amplitude": 1e-4, "axis": "z", "freq": 5.0, "settle": 1.0}
    unknown = sorted(set(kw) - set(out))
    if unknown:
        raise ValueError(f"unknown metric settings {unknown}; expected {sorted(out)}")
    out.update(kw)
    out["window"] = [float(w) for w in out["window"]]
    return out


def run_metrics(result, settings) -> dict:
    """Metrics of a run from its recorded plant pose and rates.

    ``settings`` is the scenario's :func:`metric_settings` (a :class:`SystemSpec`
    built by :func:`cosim.run.scenarios.scenario` carries them as ``.metrics``), or a
    scenario name for its defaults.

    * ``peak_*``, ``rms_*``: per pose DoF over the whole run [m, rad];
    * ``paper-steps`` and ``positioning`` (the x step of ``step_size`` at the
      start of ``window``): ``cross_axis_ratio`` is the largest peak of any other
      DoF in ``window`` over the peak of x there, and ``attenuation_dB`` is
      ``20 log10(peak x / step_size)``;
    * ``sine``: in steady state, the excited ``axis``'s amplitude at ``freq`` over the
      ground's ``amplitude`` (``attenuation_dB``) and the largest other axis over the
      excited one (``cross_axis_ratio``); each amplitude is the least-squares fit over
      the last :data:`SINE_WINDOW` s (whole periods), and the run counts as steady
      when the window before it, after ``settle`` s, gives the excited amplitude to
      :data:`SINE_SETTLED_DB`; otherwise both are NaN (lengthen the run);
    * ``vc``: the top plate's largest one-third-octave RMS velocity over x, y, z
      (after ``settle`` s) and the class it meets; attenuation of the vertical RMS
      velocity against the floor's;
    * ``table``: after ``settle`` s, the RMS of the top plate's pose over the
      ground's, on the axis the ground moves most (``attenuation_dB``).

    Raises ``FloatingPointError`` when the run diverged (non-finite or beyond 1 m/rad).

    Parameters
    ----------
    result : Result
        The run, with the plant's pose and rates recorded.
    settings : dict or str
        :func:`metric_settings`, or a scenario name for its defaults.
    """
    if isinstance(settings, str):
        settings = metric_settings(settings)
    scenario = settings["scenario"]
    t = result.time
    P = np.column_stack([result[f"plant.{a}"] for a in AXES])
    if not np.all(np.isfinite(P)) or np.abs(P).max() > DIVERGED:
        raise FloatingPointError(f"run diverged: max |pose| = {np.nanmax(np.abs(P)):.3g} "
                                 f"(limit {DIVERGED:g} m or rad)")
    out = {f"peak_{a}": float(np.abs(P[:, i]).max()) for i, a in enumerate(AXES)}
    out.update({f"rms_{a}": float(np.sqrt(np.mean(P[:, i] ** 2))) for i, a in enumerate(AXES)})
    out.update({"cross_axis_ratio": np.nan, "attenuation_dB": np.nan, "vc_band_max": np.nan,
                "vc_class": ""})
    settle = settings["settle"]
    if scenario in ("paper-steps", "positioning"):
        lo, hi = settings["window"]
        sel = (t >= lo) & (t < hi)
        if sel.any():
            pk = np.abs(P[sel]).max(axis=0)
            if pk[0] > 0:
                out["cross_axis_ratio"] = float(pk[1:].max() / pk[0])
                out["attenuation_dB"] = float(20 * np.log10(pk[0] / settings["step_size"]))
    elif scenario == "sine":
        amps = _steady_amplitudes(t, P, settings["freq"], settle, settings["axis"])
        if amps is not None:
            k = AXES.index(settings["axis"])
            others = np.delete(amps, k)
            out["cross_axis_ratio"] = float(others.max() / amps[k]) if amps[k] > 0 else np.nan
            out["attenuation_dB"] = float(20 * np.log10(amps[k] / settings["amplitude"]))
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
    elif scenario == "table":
        sel = t >= settle
        ground = [f"ground.{g}" for g in GROUND_NAMES[:6]]
        if sel.any() and all(g in result.columns for g in ground):
            G = np.column_stack([result[g][sel] for g in ground])
            g_rms = np.sqrt(np.mean(G ** 2, axis=0))
            k = int(np.argmax(g_rms))
            if g_rms[k] > 0:
                top = np.sqrt(np.mean(P[sel, k] ** 2))
                out["attenuation_dB"] = float(20 * np.log10(top / g_rms[k]))
    return out


#: Window of a sine run's steady-state fit [s], rounded up to whole periods.
SINE_WINDOW = 1.0
#: Largest change of the excited amplitude between the last two windows of a steady
#: sine run [dB]: a transient decaying at rate s leaves at most that change times
#: e^(-s W) / (1 - e^(-s W)) in the last window, 0.01 dB for the passive table's 0.7 /s.
SINE_SETTLED_DB = 0.01


def _steady_amplitudes(t, P, freq, settle, axis):
    """Steady amplitudes of the six pose columns at ``freq``, or None when the run is
    too short for two windows after ``settle`` or the excited axis has not settled."""
    sel = t >= settle - 1e-9
    try:
        est = [steady_sine(t[sel], P[sel, i], [freq], window_s=SINE_WINDOW,
                           tol_dB=SINE_SETTLED_DB)[0] for i in range(P.shape[1])]
    except ValueError:
        return None
    if not est[AXES.index(axis)].settled:
        return None
    return np.array([e.amplitude for e in est])


# --- the bench's measurements: steady-state sines, H1 spectra, settling ------------------
def settling_time(t, x, target: float, band: float, t_from: float, t_to: float) -> float:
    """Time after ``t_from`` from which ``x`` stays within ``band`` of ``target`` until
    ``t_to``; ``inf`` when it is still outside at the last sample before ``t_to``.

    Parameters
    ----------
    t, x : array_like
        Times [s] and the signal.
    target, band : float
        Final value and the half-width of the band around it.
    t_from, t_to : float
        The window [s].
    """
    t, x = np.asarray(t), np.asarray(x)
    sel = (t >= t_from) & (t < t_to)
    outside = np.flatnonzero(~(np.abs(x[sel] - target) <= band))
    if outside.size == 0:
        return 0.0
    if outside[-1] == sel.sum() - 1:
        return float("inf")
    return float(t[sel][outside[-1] + 1] - t_from)
