"""The bench's frequency scenarios: steady-state ground sines (the attenuation rows) and a
broadband run whose H1 estimate gives continuous transmissibility curves."""

from __future__ import annotations

import numpy as np

from ..core.ground import GROUND_NAMES
from ..core.parameters import AXES
from ..run.frequency import h1_estimate, steady_sine
from .bench_checks import Rows, unit_of
from .bench_harness import POSE, record_interval
from .bench_scenarios import Context, ScenarioResult

__all__ = ["sine", "transmissibility", "broadband_ground", "FIRST_SETTLE_S"]

#: Settling allowed before the two measurement windows of a first controlled sine run [s];
#: a run whose windows still differ is repeated at ``[attenuation] max_duration_s``.
FIRST_SETTLE_S = 2.0


def _measure(ctx, axis, f, controlled, stop, window):
    a = ctx.req["attenuation"]
    h = ctx.harness
    spec = h.system("sine", controlled=controlled, stop=stop, freq=f,
                    amplitude=a["amplitude"], axis=axis, record=POSE,
                    output_interval=record_interval(h.step))
    who = "controlled" if controlled else "passive"
    run = h.run(spec, f"sine {axis} {f:g} Hz {who} {stop:g} s")
    if not run.ok:
        return run, None
    est = steady_sine(run.result.time, run.result[f"plant.{axis}"], [f], window,
                      a["settle_tol_dB"], noisy=controlled and bool(h.noise))[0]
    return run, est


def _steady(ctx, axis, f, controlled, first_stop):
    """A steady-state amplitude: the first run, and, when its two windows still differ,
    one at the longest duration whose windows are each a quarter of it."""
    a = ctx.req["attenuation"]
    runs = []
    stop, window = first_stop, a["window_s"]
    while True:
        run, est = _measure(ctx, axis, f, controlled, _grid(stop, ctx.harness.step), window)
        runs.append(run)
        if est is None or est.settled or stop >= a["max_duration_s"]:
            return runs, est
        stop = a["max_duration_s"]
        window = max(window, stop / 4)


def _grid(t, h):
    return round(t / h) * h


def sine(ctx: Context) -> ScenarioResult:
    """Attenuation against the passive table, per axis and frequency, in steady state.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    req = ctx.req
    a = req["attenuation"]
    rows = Rows("sine")
    rows.declare_bounded(req, "every controlled sine run")
    for axis in a["axes"]:
        for f, need in zip(a["frequencies_hz"], a["min_dB"], strict=True):
            rows.declare((axis, f), f"attenuation against the passive table, {axis}, {f:g} Hz "
                         f"(steady state; {unit_of(axis)} per {unit_of(axis)})",
                         f">= {need:g} dB")
    W = a["window_s"]
    amp = a["amplitude"]
    data, problems, peaks = {}, [], []
    for axis in a["axes"]:
        d = data.setdefault(axis, {"freqs": [], "controlled_dB": [], "passive_dB": [],
                                   "limit_dB": []})
        for f, need in zip(a["frequencies_hz"], a["min_dB"], strict=True):
            _, pas = _steady(ctx, axis, f, False, a["passive_duration_s"])
            runs, ctl = _steady(ctx, axis, f, True, FIRST_SETTLE_S + 2 * W + 1.0 / f)
            run = runs[-1]
            if run.result is not None and len(run.result.data):
                peaks.append(np.column_stack([run.result[c] for c in POSE]))
            if not run.ok:
                problems.append(f"{axis} {f:g} Hz {run.problem}")
                rows.judge((axis, f), f"the controlled run {run.problem}", None)
                continue
            if pas is None or not pas.settled:
                why = "the passive run failed" if pas is None else (
                    f"the passive table did not settle in {a['max_duration_s']:g} s "
                    f"(windows differ by {pas.change_dB:.3g} dB)")
                rows.judge((axis, f), why, None)
                continue
            if not ctl.settled:
                rows.judge((axis, f), f"not settled after {a['max_duration_s']:g} s: the "
                           f"last two {ctl.window_s:g} s windows differ by "
                           f"{ctl.change_dB:.3g} dB", None)
                continue
            gain = 20 * np.log10(pas.amplitude / ctl.amplitude) if ctl.amplitude > 0 \
                else np.inf
            d["freqs"].append(f)
            d["passive_dB"].append(float(20 * np.log10(pas.amplitude / amp)))
            d["limit_dB"].append(d["passive_dB"][-1] - need)
            if ctl.below_noise:
                bound = float(20 * np.log10(pas.amplitude / (ctl.amplitude + 3 * ctl.stderr)))
                d["controlled_dB"].append(float(20 * np.log10((ctl.amplitude + 3 * ctl.stderr)
                                                              / amp)))
                rows.judge((axis, f), f">= {bound:.1f} dB (the response is below the "
                           "noise floor)", True if bound >= need else None)
            else:
                d["controlled_dB"].append(float(20 * np.log10(ctl.amplitude / amp)))
                rows.judge((axis, f), f"{gain:.1f} dB", gain >= need)
    if problems:
        rows.judge("bounded", "; ".join(problems), False)
    elif peaks:
        rows.judge_bounded(np.concatenate(peaks), req)
    return ScenarioResult(rows.close("not judged"), [], {"sine": data})


def broadband_ground(path, stop: float, amplitude: float, f_hi: float, seed: int = 0,
                     f_lo: float = 0.2, dt: float = 1e-3):
    """Write a ground table: independent band-limited Gaussian noise of RMS
    ``amplitude`` [m or rad] between ``f_lo`` and ``f_hi`` on each of the six pose axes,
    knots every ``dt`` (the source interpolates linearly; its rate is the slope).

    Parameters
    ----------
    path : Path
        The CSV file.
    stop : float
        Length [s].
    amplitude : float
        RMS per axis [m or rad].
    f_hi : float
        Upper band edge [Hz].
    seed : int
        Seed of the noise.
    f_lo : float
        Lower band edge [Hz].
    dt : float
        Knot spacing [s].
    """
    n = int(np.ceil(stop / dt)) + 2
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, dt)
    band = (f >= f_lo) & (f <= f_hi)
    spec = (rng.standard_normal((f.size, 6)) + 1j * rng.standard_normal((f.size, 6)))
    spec[~band] = 0.0
    q = np.fft.irfft(spec, n, axis=0)
    q *= amplitude / np.sqrt(np.mean(q ** 2, axis=0))
    t = np.arange(n) * dt
    np.savetxt(path, np.column_stack([t, q]), delimiter=",", fmt="%.17g", comments="",
               header=",".join(("time",) + GROUND_NAMES[:6]))
    return path


def transmissibility(ctx: Context) -> ScenarioResult:
    """Broadband ground noise on all six axes at once, controlled and passive: the H1
    estimate of every pose over every ground axis, with the multiple coherence.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    h, req = ctx.harness, ctx.req
    tr = req["transmissibility"]
    rows = Rows("transmissibility")
    rows.declare_bounded(req, "broadband ground noise")
    stops = {True: _grid(tr["settle_s"] + tr["duration_s"], h.step),
             False: _grid(tr["passive_settle_s"] + tr["duration_s"], h.step)}
    table = broadband_ground(ctx.out / "broadband_ground.csv", max(stops.values()),
                             tr["amplitude"], tr["f_hi_hz"])
    ground = [f"ground.{g}" for g in GROUND_NAMES[:6]]
    curves = {}
    for controlled in (True, False):
        spec = h.system("table", controlled=controlled, file=str(table),
                        stop=stops[controlled], record=POSE + ground,
                        output_interval=record_interval(h.step))
        run = h.run(spec, f"transmissibility {'controlled' if controlled else 'passive'}")
        if controlled:
            if not run.ok:
                rows.judge("bounded", run.problem, False)
            else:
                rows.judge_bounded(np.column_stack([run.result[c] for c in POSE]), req)
        if not run.ok:
            continue
        res = run.result
        settle = tr["settle_s"] if controlled else tr["passive_settle_s"]
        sel = res.time >= settle - 1e-9
        X = np.column_stack([res[c][sel] for c in ground])
        Y = np.column_stack([res[c][sel] for c in POSE])
        dt = record_interval(h.step)
        f, H, coh, n_avg = h1_estimate(X, Y, 1.0 / dt, int(round(tr["segment_s"] / dt)))
        keep = (f >= 2.0 / tr["segment_s"]) & (f <= tr["f_hi_hz"])
        key = "controlled" if controlled else "passive"
        for i, axis in enumerate(AXES):
            c = curves.setdefault(axis, {"f": f[keep].tolist()})
            with np.errstate(divide="ignore"):
                c[f"{key}_dB"] = (20 * np.log10(np.abs(H[keep, i, i]))).tolist()
            c[f"{key}_coherence"] = coh[keep, i].tolist()
        curves.setdefault("_meta", {})[key] = {"averages": n_avg, "record_s":
                                               float(res.time[sel][-1] - res.time[sel][0])}
    data = {"transmissibility": curves, "transmissibility_settings": dict(tr)}
    return ScenarioResult(rows.close("not judged"), [], data)
