"""Real time on the bench: the controller's own compute time per step (the controller FMU
alone through fmpy, replaying recorded inputs) and the paced runs' deadline misses."""

from __future__ import annotations

import ctypes
import time

import numpy as np

from .bench_checks import Rows

__all__ = ["compute_time", "compute_text", "realtime_check", "COMPUTE_STEPS"]

#: Steps of the controller-alone run that times its doStep calls.
COMPUTE_STEPS = 4000


def compute_time(harness, outcome, n_steps: int = COMPUTE_STEPS) -> dict | None:
    """Time the controller's ``fmi2DoStep`` calls, the controller FMU alone in fmpy, its
    inputs replayed from ``outcome`` (a run that recorded the controller's input sources,
    :meth:`Harness.input_sources`); ``None`` when the run has too few rows.

    Returns the step [s], the steps timed and the median, 99th percentile and largest
    doStep time [s].

    Parameters
    ----------
    harness : Harness
        The bench's harness (the controller, its start values and wiring).
    outcome : RunOutcome
        The run whose recorded inputs are replayed.
    n_steps : int
        Steps to time (at most the run's rows).
    """
    from ..run.fmi import FmuInstance, fmi2Warning
    res = outcome.result
    if res is None or len(res.data) < 2:
        return None
    n = min(n_steps, len(res.data) - 1)
    inputs, columns = [], []
    for key, terms in harness.connections.items():
        inst, _, var = key.partition(".")
        if inst != "controller" or not terms:
            continue
        inputs.append(var)
        columns.append(sum(g * res[src][:n] for src, g in terms.items()))
    U = np.ascontiguousarray(np.column_stack(columns) if columns else np.zeros((n, 0)))
    h = harness.step
    times = np.zeros(n)
    inst = FmuInstance(harness.fmu, "controller-timing", dict(harness.start["controller"]))
    try:
        inst.initialize()
        fmu = inst.fmu
        m = len(inputs)
        vr = (ctypes.c_uint * max(m, 1))(*inst.vr(inputs))
        buf = (ctypes.c_double * max(m, 1))()
        row_bytes = 8 * m
        base = U.ctypes.data
        set_real, do_step, comp = fmu.fmi2SetReal, fmu.fmi2DoStep, fmu.component
        clock = time.perf_counter
        for k in range(n):
            if m:
                ctypes.memmove(buf, base + k * row_bytes, row_bytes)
                if set_real(comp, vr, m, buf) > fmi2Warning:
                    break
            t0 = clock()
            st = do_step(comp, k * h, h, 1)
            times[k] = clock() - t0
            if st > fmi2Warning:
                break
        else:
            k = n
    finally:
        inst.close()
    done = times[:k] if k else times[:1]
    return {"step_s": h, "steps": int(k), "median_s": float(np.median(done)),
            "p99_s": float(np.quantile(done, 0.99)), "max_s": float(done.max())}


def compute_text(c: dict) -> str:
    """One line: the controller's compute time per step against its step.

    Parameters
    ----------
    c : dict
        :func:`compute_time`'s result.
    """
    us = 1e6
    return (f"doStep takes {c['median_s'] * us:.3g} µs (median; 99th percentile "
            f"{c['p99_s'] * us:.3g} µs, max {c['max_s'] * us:.3g} µs) per step of "
            f"{c['step_s'] * us:.3g} µs: {c['median_s'] / c['step_s']:.3g} of real time, "
            f"over {c['steps']} steps of the controller alone")


def realtime_check(outcomes, req: dict, paced: bool, compute: dict | None) -> list:
    """The real-time row: with pacing, the deadline misses and the worst lateness over
    every paced run against ``[realtime]``; without, "n/a" with the compute time.

    Parameters
    ----------
    outcomes : list of RunOutcome
        The bench's runs.
    req : dict
        The requirements.
    paced : bool
        The bench ran with ``--realtime``.
    compute : dict, optional
        :func:`compute_time`'s result.
    """
    r = req["realtime"]
    rows = Rows("real time")
    rows.declare("misses", "real time: deadline misses (steps more than one step late) and "
                 "worst lateness, over the paced runs",
                 f"<= {r['max_miss_fraction']:g} of the steps, <= {r['max_lateness_s']:g} s "
                 "late")
    stats = [(o.label, o.realtime) for o in outcomes if o.realtime]
    if paced and stats:
        steps = sum(s["steps"] for _, s in stats)
        misses = sum(s["deadline_misses"] for _, s in stats)
        worst_label, worst = max(stats, key=lambda x: x[1]["lateness_max_s"])
        frac = misses / steps if steps else 0.0
        ok = frac <= r["max_miss_fraction"] and worst["lateness_max_s"] <= r["max_lateness_s"]
        rows.judge("misses", f"{misses} of {steps} steps missed ({frac:.3g}); worst "
                   f"{worst['lateness_max_s']:.3g} s late ({worst_label})", ok)
    elif paced:
        rows.judge("misses", "no paced run completed", None)
    else:
        why = "not paced (run with --realtime to judge it)"
        if compute is not None:
            why += "; " + compute_text(compute)
        rows.judge("misses", why, None)
    return rows.close("not judged")
