"""The bench report's tables beside the requirement rows: transmissibility, VC, faults,
real time, compute time, noise, trajectories and the interface."""

from __future__ import annotations

import numpy as np

__all__ = ["report_tables", "fmt"]


def fmt(x, digits: int = 4) -> str:
    """A number with ``digits`` significant digits (no float noise such as
    5.3870000000000005); text passes through.

    Parameters
    ----------
    x : float or str
        The value.
    digits : int
        Significant digits.
    """
    if isinstance(x, str):
        return x
    try:
        return f"{float(x):.{digits}g}"
    except (TypeError, ValueError):
        return str(x)


def _sine(rep):
    rows = [[axis, fmt(f, 3), fmt(d["controlled_dB"][i], 3), fmt(d["passive_dB"][i], 3),
             fmt(d["limit_dB"][i], 3)]
            for axis, d in rep.sine.items() for i, f in enumerate(d["freqs"])]
    return ("Transmissibility (steady-state sines)",
            ["axis", "frequency [Hz]", "controlled [dB]", "passive [dB]",
             "requirement: controlled at most [dB]"], rows,
            "Steady-state amplitude of the top plate over the ground's (m/m or rad/rad): "
            "least-squares fits over the last two windows of whole periods, which must "
            "agree (else the row is n/a). A value marked below the noise floor is an upper "
            "bound (amplitude + 3 standard errors).")


def _broadband(rep):
    tr = rep.transmissibility
    meta = tr.get("_meta", {})
    rows = []
    for axis, c in tr.items():
        if axis == "_meta":
            continue
        f = np.asarray(c["f"])
        for target in (1.0, 2.0, 5.0, 10.0, 20.0, 50.0):
            if f.size and f[0] <= target <= f[-1]:
                k = int(np.argmin(np.abs(f - target)))
                rows.append([axis, fmt(f[k], 3)] + [
                    fmt(c[f"{w}_dB"][k], 3) + f" (γ² {fmt(c[f'{w}_coherence'][k], 2)})"
                    if f"{w}_dB" in c else "—" for w in ("controlled", "passive")])
    avg = ", ".join(f"{k}: {v['averages']} averages over {fmt(v['record_s'], 3)} s"
                    for k, v in meta.items())
    return ("Transmissibility (broadband H1)", ["axis", "frequency [Hz]", "controlled [dB]",
                                                 "passive [dB]"], rows,
            "H1 estimate from independent band-limited ground noise on all six axes at once "
            f"(Welch, Hann, half overlap; {avg}), with the multiple coherence γ². Points "
            "of the curves near the listed frequencies.")


def _vc(rep):
    v = rep.vc
    rows = [[fmt(f, 3), fmt(a * 1e6, 3), fmt(b * 1e6, 3), fmt(c * 1e6, 3)]
            for f, a, b, c in zip(v["fc"], v["controlled"], v["passive"], v["floor"],
                                  strict=True)]
    seeds = ", ".join(f"seed {i}: {fmt(x * 1e6, 3)} µm/s ({c})"
                      for i, (x, c) in enumerate(zip(v["levels"], v["classes"], strict=True)))
    return ("One-third-octave velocity (VC chart)",
            ["band [Hz]", "controlled, worst seed [µm/s]", "passive [µm/s]", "floor [µm/s]"],
            rows, f"Largest over x, y, z per band, over {fmt(v['record_s'], 3)} s after "
                  f"{fmt(v['settle'], 3)} s. Worst band per floor seed: {seeds}; class "
                  f"{v['class']} (a class is given only when every seed agrees).")


def _faults(rep):
    rows = [[f.fault.label, fmt(f.fault.onset_s, 3), "yes" if f.bounded else "NO",
             fmt(f.peak, 3), fmt(f.end, 3), fmt(f.cross, 3), f.problem] for f in rep.faults]
    note = ("Each fault in its own ground-step run (20 ms rise), on before the first step at "
            "1 s so that it meets a step of every axis. Informational: how the controller "
            "copes, not a requirement. Poses in m (x, y, z) or rad (phi).")
    if rep.fault_free is not None:
        note += (f" Fault-free: peak {fmt(rep.fault_free[0], 3)}, end "
                 f"{fmt(rep.fault_free[1], 3)}.")
    return ("Fault injection", ["fault", "on from [s]", "bounded", "peak pose",
                                "pose at the end", "cross-axis peak (1-2 s)", "problem"],
            rows, note)


def _runs(rep):
    rows = []
    for o in rep.outcomes:
        n = 0 if o.result is None else len(o.result.data)
        end = fmt(float(o.result.time[-1]), 4) if n else "—"
        path = o.trajectory.relative_to(o.trajectory.parents[1]) if o.trajectory else "—"
        rows.append([o.label, str(path), str(n), end, o.problem or "ok",
                     fmt(o.wall_s, 3)])
    return ("Runs and trajectories", ["run", "file", "rows", "last time [s]", "status",
                                      "wall [s]"], rows,
            "One Parquet file per run: a `time` column [s] and `instance.variable` columns "
            "in SI units (the plant's pose, the ground, the controller's force outputs); "
            "a run that stopped keeps its rows up to then. Total wall time of the bench: "
            f"{fmt(rep.wall_s, 3)} s.")


def report_tables(rep) -> list[tuple[str, list[str], list[list[str]], str]]:
    """``(title, header, rows, note)`` of the report's tables.

    Parameters
    ----------
    rep : BenchReport
        What the bench found.
    """
    out = []
    if rep.sine:
        out.append(_sine(rep))
    if rep.transmissibility:
        out.append(_broadband(rep))
    if rep.vc:
        out.append(_vc(rep))
    if rep.faults:
        out.append(_faults(rep))
    if rep.realtime:
        rows = [[n, str(s["steps"]), str(s["deadline_misses"]),
                 fmt(s["lateness_mean_s"] * 1e6, 3), fmt(s["lateness_p99_s"] * 1e6, 3),
                 fmt(s["lateness_max_s"] * 1e6, 3)] for n, s in rep.realtime]
        out.append(("Real-time pacing", ["run", "steps", "deadline misses", "mean late [µs]",
                                         "p99 late [µs]", "max late [µs]"], rows, ""))
    if rep.compute:
        c = rep.compute
        out.append(("Controller compute time", ["steps timed", "step [µs]", "median [µs]",
                                                "99th percentile [µs]", "max [µs]",
                                                "median / step"],
                    [[str(c["steps"]), fmt(c["step_s"] * 1e6, 3), fmt(c["median_s"] * 1e6, 3),
                      fmt(c["p99_s"] * 1e6, 3), fmt(c["max_s"] * 1e6, 3),
                      fmt(c["median_s"] / c["step_s"], 3)]],
                    "The controller FMU alone in fmpy, its fmi2DoStep calls timed with the "
                    "inputs recorded in the ground-step run replayed. Information: the "
                    "real-time requirement is judged only with --realtime."))
    noise = ", ".join(f"{k} = {fmt(v, 3)}" for k, v in rep.noise.items()) or "off"
    out.append(("Sensor noise", ["controlled runs"], [[noise]],
                "White noise per sample on the plant's displacement [m] and velocity [m/s] "
                "sensors (docs/bench.md); the ground signals are noise-free."))
    if rep.outcomes:
        out.append(_runs(rep))
    iface = rep.interface
    if iface is not None:
        rows = [[ours, theirs, fmt(scale, 6), unit] for ours, theirs, scale, unit in iface.rows()]
        note = f"Variant {iface.variant}" + (
            " (pose and rate formed by R⁺ from the sensors, actuator forces by Ba⁺)"
            if iface.variant == "modal" else "") + "."
        if iface.unused:
            note += " Signals the controller does not read: " + ", ".join(iface.unused) + "."
        if iface.unconnected:
            note += (" Controller inputs left at their start values: "
                     + ", ".join(iface.unconnected) + ".")
        out.append(("Interface", ["signal", "controller variable", "scale", "unit"], rows,
                    note))
    return out
