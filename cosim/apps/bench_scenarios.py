"""The bench's scenarios as a registry: each runs its systems and returns its checks, the
data of its pictures and its tables (time-domain scenarios here; the frequency ones in
:mod:`cosim.apps.bench_frequency`, the faults in :mod:`cosim.apps.bench_faults`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.ground import VC_CLASSES
from ..core.parameters import AXES
from ..run.metrics import band_rms, settling_time, vc_class_reached
from .bench_checks import POSE_LIMIT_UNIT, Rows, pose_text
from .bench_harness import POSE, Harness, record_interval

__all__ = ["Context", "ScenarioResult", "BenchScenario", "WINDOW", "judge_stability",
           "judge_force", "paper_steps", "positioning", "vc", "vc_verdict"]

#: Where the x step is judged [s]: the step at 1 s, until the y step at 2 s.
WINDOW = (1.0, 2.0)


@dataclass
class Context:
    """What a scenario needs: the harness, the requirements and the controller's name.

    Parameters
    ----------
    harness : Harness
        Builds and runs the systems.
    req : dict
        The requirements (:func:`cosim.apps.bench_requirements.load_requirements`).
    name : str
        The controller's file name, for titles.
    out : Path
        The report folder.
    """

    harness: Harness
    req: dict
    name: str
    out: Path


@dataclass
class ScenarioResult:
    """A scenario's checks, its pictures as ``(caption, file name, draw)`` with
    ``draw(path) -> path``, and report data (``{"sine": ..., "vc": ...}``).

    Parameters
    ----------
    checks : list of Check
        The verdict rows, always the same ones.
    figures : list
        ``(caption, file name, draw)``.
    data : dict
        Fields of the report (tables, chart data).
    """

    checks: list
    figures: list = field(default_factory=list)
    data: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BenchScenario:
    """A scenario of the bench: what it is, how many runs it takes, and its function.

    Parameters
    ----------
    name : str
        The name ``--scenarios`` takes.
    description : str
        What it runs and judges.
    run : callable
        ``run(ctx) -> ScenarioResult``.
    runs : callable
        ``runs(req) -> int``, the co-simulation runs it makes (for progress).
    """

    name: str
    description: str
    run: Callable
    runs: Callable


def judge_stability(rows: Rows, key, outcome, max_pose: float) -> bool:
    """Judge "bounded pose" from a run's outcome; ``True`` when the run can be judged
    further (it completed and stayed bounded).

    Parameters
    ----------
    rows : Rows
        The scenario's rows.
    key : str
        The row.
    outcome : RunOutcome
        The run.
    max_pose : float
        The limit [m or rad].
    """
    if outcome.diverged_at is not None:
        rows.judge(key, outcome.problem, False)
        return False
    if outcome.failure is not None:
        rows.judge(key, outcome.problem, False)
        return False
    pk, text = pose_text(np.column_stack([outcome.result[c] for c in POSE]))
    rows.judge(key, text, pk <= max_pose)
    return True


def judge_force(rows: Rows, key, outcome, harness: Harness, limit: float) -> None:
    """Judge the peak actuator force over the rows recorded; an incomplete run that
    stayed below the limit cannot pass.

    Parameters
    ----------
    rows : Rows
        The scenario's rows.
    key : str
        The row.
    outcome : RunOutcome
        The run.
    harness : Harness
        For the forces' sources.
    limit : float
        The limit [N].
    """
    res = outcome.result
    if res is None or len(res.data) == 0:
        return
    F = np.abs(harness.actuator_forces(res))
    fpk = float(np.nanmax(F)) if np.isfinite(F).any() else float("nan")
    if fpk > limit:
        rows.judge(key, f"{fpk:.4g} N", False)
    elif outcome.ok:
        rows.judge(key, f"{fpk:.4g} N", bool(fpk <= limit))
    else:
        rows.judge(key, f"{outcome.problem}; up to then {fpk:.4g} N", None)


# --- ground steps -----------------------------------------------------------------------
def paper_steps(ctx: Context) -> ScenarioResult:
    """Fig. 4's ground steps with a 20 ms rise: bounded, settled, cross-axis, force.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    h, req = ctx.harness, ctx.req
    rows = Rows("paper-steps")
    rows.declare_bounded(req)
    frac = req["stability"]["settled_fraction"]
    rows.declare("settled", "stability: settled at the end", f"<= {frac:g} of the peak")
    rows.declare("cross", "peak cross-axis motion (x ground step, 1-2 s)",
                 f"<= {req['cross_axis']['max_peak']:g} {POSE_LIMIT_UNIT}")
    flim = req["force"]["limit_N"]
    rows.declare("force", "peak actuator force", f"<= {flim:g} N")
    run = h.run(h.system("paper-steps", rise_time=0.02, record=POSE + h.input_sources()),
                "paper-steps")
    judge_stability(rows, "bounded", run, req["stability"]["max_pose"])
    res = run.result
    if run.ok:
        P = np.column_stack([res[c] for c in POSE])
        peak, end = np.abs(P).max(), np.abs(P[-1]).max()
        rows.judge("settled", f"{end / peak:.3g} of the peak", end <= frac * peak)
    if run.covers(WINDOW[1] - h.step):
        t = res.time
        sel = (t >= WINDOW[0]) & (t < WINDOW[1])
        _, text = pose_text(np.column_stack([res[c][sel] for c in POSE[1:]]), AXES[1:])
        cross = float(np.abs(np.column_stack([res[c][sel] for c in POSE[1:]])).max())
        rows.judge("cross", text, cross <= req["cross_axis"]["max_peak"])
    judge_force(rows, "force", run, h, flim)
    passive = h.run(h.system("paper-steps", controlled=False, rise_time=0.02),
                    "paper-steps passive")
    data = {"timing_source": run}
    figures = []
    if res is not None and len(res.data) and passive.result is not None:
        n = min(len(res.data), len(passive.result.data))
        P = np.column_stack([res[c][:n] for c in POSE])
        Pp = np.column_stack([passive.result[c][:n] for c in POSE])
        data["fault_free"] = (float(np.nanmax(np.abs(P))), float(np.abs(P[-1]).max()))

        def draw(path, t=res.time[:n], P=P, Pp=Pp):
            from .plotting import bench_time_response
            return bench_time_response(t, P, Pp, path, f"{ctx.name}: ground steps "
                                       "(20 ms rise)")
        figures.append(("Ground steps of 0.01 m or rad, 20 ms rise: passive, controlled, "
                        "cross-axis", "bench_paper_steps.png", draw))
    return ScenarioResult(rows.close(run.problem or "not judged"), figures, data)


def positioning(ctx: Context) -> ScenarioResult:
    """Reference steps: bounded, settling time of the x step, actuator force.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    h, req = ctx.harness, ctx.req
    rows = Rows("positioning")
    rows.declare_bounded(req)
    size = req["settling"]["step"]
    rows.declare("settling", f"settling time of a {size:g} m step in x "
                 f"({req['settling']['band']:.0%} band)",
                 f"<= {req['settling']['max_time_s']:g} s")
    flim = req["force"]["limit_N"]
    rows.declare("force", "peak actuator force (reference steps)", f"<= {flim:g} N")
    if "r_x" not in h.iface.inputs:
        return ScenarioResult(rows.close("the controller has no reference input r_x"))
    run = h.run(h.positioning(size), "positioning")
    judge_stability(rows, "bounded", run, req["stability"]["max_pose"])
    if run.covers(WINDOW[1] - h.step):
        res = run.result
        ts = settling_time(res.time, res["plant.x"], size,
                           req["settling"]["band"] * size, *WINDOW)
        rows.judge("settling", f"{ts:.3g} s", ts <= req["settling"]["max_time_s"])
    judge_force(rows, "force", run, h, flim)
    figures = []
    if run.result is not None and len(run.result.data):
        def draw(path, res=run.result):
            from .plotting import time_response
            return time_response(res, path, f"{ctx.name}: positioning steps")
        figures.append((f"Positioning: reference steps of {size:g} m or rad",
                        "bench_positioning.png", draw))
    return ScenarioResult(rows.close(run.problem or "not judged"), figures)


# --- floor vibration ----------------------------------------------------------------
_VEL = ("plant.v_x", "plant.v_y", "plant.v_z")
_FLOOR = ("ground.v_xb", "ground.v_yb", "ground.v_zb")


def _bands(res, names, settle):
    sel = res.time >= settle
    bands = [band_rms(res.time[sel], res[n][sel]) for n in names]
    return bands[0][0], np.max([b for _, b in bands], axis=0)


def vc_verdict(levels, required: str) -> tuple[str, str, bool | None]:
    """The VC class over seeds and the requirement's verdict: a class only when every
    seed's worst band gives the same one (else ``undecided``); pass when every seed
    meets ``required``, fail when none does, ``None`` when they straddle it.

    Parameters
    ----------
    levels : sequence of float
        Worst one-third-octave band per seed [m/s].
    required : str
        The class required.
    """
    classes = [vc_class_reached(x) for x in levels]
    figs = ", ".join(f"{x * 1e6:.3g}" for x in levels)
    cls = classes[0] if len(set(classes)) == 1 else "undecided"
    text = (f"{cls} (worst band {figs} µm/s over seeds)" if cls != "undecided" else
            f"undecided: {' / '.join(classes)} over seeds (worst band {figs} µm/s)")
    met = [x <= VC_CLASSES[required] for x in levels]
    if all(met) or not any(met):
        return cls, text, all(met)
    return cls, (f"{text}; the seeds straddle {required}: a longer or different record "
                 "could change the verdict"), None


def vc(ctx: Context) -> ScenarioResult:
    """The VC class over several floor seeds: a class only when every seed agrees.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    h, req = ctx.harness, ctx.req
    v = req["vc"]
    rows = Rows("vc")
    rows.declare_bounded(req, "every seed")
    need = v["required"]
    label = f"VC class reached on a {v['floor']} floor ({int(v['seeds'])} seeds)"
    rows.declare("class", label, f"{need} or better ({VC_CLASSES[need] * 1e6:.3g} µm/s)")
    stop = v["settle_s"] + v["duration_s"]
    levels, curves, problems, floor, poses = [], [], [], None, []
    for seed in range(int(v["seeds"])):
        run = h.run(h.system("vc", stop=stop, vc_class=v["floor"], seed=seed,
                             record=POSE + list(_VEL + _FLOOR),
                             output_interval=record_interval(h.step)), f"vc seed {seed}")
        if not run.ok:
            problems.append(f"seed {seed} {run.problem}")
            continue
        poses.append(np.column_stack([run.result[c] for c in POSE]))
        fc, top = _bands(run.result, _VEL, v["settle_s"])
        curves.append(top)
        levels.append(float(top.max()))
        if floor is None:
            floor = _bands(run.result, _FLOOR, v["settle_s"])[1]
    if problems:
        rows.judge("bounded", "; ".join(problems), False)
    else:
        rows.judge_bounded(np.concatenate(poses), req)
    data, figures = {}, []
    if levels and not problems:
        cls, text, passed = vc_verdict(levels, need)
        classes = [vc_class_reached(x) for x in levels]
        rows.judge("class", text, passed)
        passive = h.run(h.system("vc", controlled=False, vc_class=v["floor"], seed=0,
                                 stop=v["passive_settle_s"] + v["duration_s"],
                                 record=POSE + list(_VEL),
                                 output_interval=record_interval(h.step)), "vc passive")
        pas = (_bands(passive.result, _VEL, v["passive_settle_s"])[1]
               if passive.ok else np.full(len(fc), np.nan))
        worst = np.max(curves, axis=0)
        data["vc"] = {"fc": fc.tolist(), "controlled": worst.tolist(),
                      "passive": pas.tolist(), "floor": floor.tolist(),
                      "levels": levels, "classes": classes, "class": cls,
                      "band_max": float(worst.max()), "settle": v["settle_s"],
                      "record_s": v["duration_s"]}

        def draw(path, d=data["vc"]):
            from .plotting import vc_chart
            return vc_chart(d["fc"], {"controlled table (worst seed per band)": d["controlled"],
                                      "passive table": d["passive"], "floor": d["floor"]},
                            VC_CLASSES, path, f"{ctx.name}: {cls} on a {v['floor']} floor")
        figures.append((f"VC chart: one-third-octave RMS velocity on a {v['floor']} floor",
                        "bench_vc.png", draw))
    return ScenarioResult(rows.close("; ".join(problems) or "not judged"), figures, data)
