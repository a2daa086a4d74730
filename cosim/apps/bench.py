"""Controller-in-the-loop bench: any controller FMU against the plant and ground source."""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import CosimError
from ..core.ground import VC_CLASSES
from ..core.parameters import ACTUATORS, AXES, CONTROLLER_STEP, AvisParameters
from ..run.master import Master
from ..run.metrics import run_metrics
from ..run.scenarios import STEP_SIZE, scenario
from ..run.start_values import group_by_instance
from ..run.system import InputEvent, InstanceSpec
from .bench_interface import BenchError, Interface, harness_connections, load_mapping
from .bench_interface import resolve_interface as _resolve

__all__ = ["check_interface", "resolve_interface", "DEFAULT_REQUIREMENTS", "load_requirements",
           "run_bench", "BenchError", "SCENARIOS", "Check", "BenchReport"]

SCENARIOS = ("paper-steps", "positioning", "sine", "vc")
#: Where the x step is judged [s]: the step at 1 s, until the y step at 2 s.
WINDOW = (1.0, 2.0)

#: Defaults, after vendor figures for isolation tables: active tables isolate from
#: about 0.7 Hz up with no resonance amplification, settle fast, and the passive table
#: amplifies 4-9x.
DEFAULT_REQUIREMENTS = {
    "stability": {"max_pose": 0.05, "settled_fraction": 0.01},
    "attenuation": {"frequencies_hz": [1.0, 2.0, 5.0, 10.0], "min_dB": [10.0, 10.0, 0.0, 0.0],
                    "axes": ["x", "z"], "amplitude": 1e-4},
    "cross_axis": {"max_peak": 1e-4},
    "settling": {"max_time_s": 0.5, "band": 0.02},
    "force": {"limit_N": 1000.0},
    "vc": {"floor": "VC-A", "required": "VC-C", "duration_s": 5.0},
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
        unknown = set(table) - set(req[key])
        if unknown:
            raise BenchError(f"{path}: [{key}] has unknown keys {sorted(unknown)}; expected "
                             f"{sorted(req[key])}")
        for name, value in table.items():
            default = req[key][name]
            def like(v, d):
                return isinstance(v, str) if isinstance(d, str) else _is_number(v)
            ok = (bool(value) and all(like(v, default[0]) for v in value)
                  if isinstance(default, list) else like(value, default))
            if not (isinstance(value, list) == isinstance(default, list) and ok):
                raise BenchError(f"{path}: [{key}] {name} = {value!r}; expected "
                                 f"{_kind_of(default)} like the default {default!r}")
        req[key].update(table)
    return req


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _kind_of(default) -> str:
    if isinstance(default, list):
        return "a list of " + ("strings" if isinstance(default[0], str) else "numbers")
    return "a string" if isinstance(default, str) else "a finite number"


def resolve_interface(path, mapping=None, variant: str = "auto") -> Interface:
    """The :class:`~cosim.apps.bench_interface.Interface` of a controller FMU: its variant,
    what it connects (after ``mapping``, a dict or a mapping file) and what not.
    Raises :class:`BenchError` with every problem when it does not fit.

    Parameters
    ----------
    path : str or Path
        The controller FMU.
    mapping : dict or str or Path, optional
        A mapping, or a mapping file.
    variant : str
        ``auto``, ``sensors`` or ``modal``.
    """
    from fmpy import read_model_description
    mapping_file = None
    if mapping is not None and not isinstance(mapping, dict):
        mapping_file = str(mapping)
        mapping = load_mapping(mapping)
    try:
        md = read_model_description(str(path))
    except Exception as exc:   # noqa: BLE001 - any unreadable FMU, with the reason
        raise BenchError(f"cannot read {path}: {exc}") from None
    if md.coSimulation is None:
        raise BenchError(f"{path} is not a co-simulation FMU")
    return _resolve(md, mapping, variant, mapping_file)


def check_interface(path, mapping=None, variant: str = "auto") -> list[str]:
    """Problems of a controller FMU's interface (empty: it fits).

    Sensors ``d_*``, ``s_*`` in and forces ``f_*`` out (or, in modal coordinates,
    pose and rate in and generalised forces out) are required, as Real variables
    with their units (a missing unit is accepted, a different one is not, unless a
    mapping scales it); ground signals and references are optional.

    Parameters
    ----------
    path : str or Path
        The controller FMU.
    mapping : dict or str or Path, optional
        A mapping, or a mapping file.
    variant : str
        ``auto``, ``sensors`` or ``modal``.
    """
    try:
        resolve_interface(path, mapping, variant)
    except BenchError as exc:
        return str(exc).split("; ")
    return []


@dataclass
class Check:
    """One requirement's verdict: ``passed`` is ``None`` when it does not apply (the
    controller lacks a signal it needs); ``value`` then says why.

    Parameters
    ----------
    requirement : str
        What is checked.
    scenario : str
        In which scenario.
    value : str
        What was found (or why it does not apply).
    limit : str
        What is required.
    passed : bool or None
        The verdict; ``None``: not applicable.
    """

    requirement: str
    scenario: str
    value: str
    limit: str
    passed: bool | None

    @property
    def verdict(self) -> str:
        return "n/a" if self.passed is None else "pass" if self.passed else "FAIL"


#: Faults the bench injects, each into the paper-steps run (20 ms rise): plant start
#: values, or the harness's communication delay (``"delay"``, in steps).
FAULTS = {
    "sensor z1 stuck from 0.5 s": {"sensor_fault[5]": 1, "sensor_fault_time": 0.5},
    "sensor x1 biased by 10 µm": {"sensor_fault[1]": 2, "sensor_fault_value[1]": 1e-5},
    "sensor y1 dropped out from 0.5 s": {"sensor_fault[3]": 3, "sensor_fault_time": 0.5},
    "sensor s_z2 noisy (1 µm/s)": {"sensor_fault[14]": 4, "sensor_fault_value[14]": 1e-6},
    "actuator x1 failed": {"actuator_gain[1]": 0.0},
    "actuators saturated at 200 N": {"force_limit": 200.0},
    "communication delay of 2 steps": {"delay": 2},
    "communication delay of 8 steps": {"delay": 8},
    "payload +30 % at 3.5 s": {"payload_mass": 0.3 * AvisParameters().m, "payload_time": 3.5},
}


@dataclass
class BenchReport:
    """What the bench found: the checks, the data behind the pictures, the figures
    (``(caption, path)``), the fault table and the controller's identity.

    Parameters
    ----------
    controller : str
        The controller FMU's file name.
    checks : list of Check
        The verdicts.
    figures : list of (str, Path)
        Caption and file of each picture.
    realtime : list
        ``(run, statistics)`` of the paced runs.
    faults : list
        ``(fault, bounded, peak, end, cross-axis peak, error)`` per injected fault.
    interface : Interface, optional
        How the controller was connected.
    identity : dict
        What identifies the controller (:func:`cosim.apps.bench_report.controller_identity`).
    sine : dict
        The sine runs' transmissibility per axis.
    vc : dict
        The VC chart's bands.
    fault_free : (float, float), optional
        Peak and end pose of the fault-free ground-step run.
    """

    controller: str
    checks: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    realtime: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    interface: Interface | None = None
    identity: dict = field(default_factory=dict)
    #: axis -> dict(freqs, controlled_dB, passive_dB, limit_dB): the sine runs
    sine: dict = field(default_factory=dict)
    #: the VC chart: fc, controlled, passive, floor (per band, largest over x, y, z)
    vc: dict = field(default_factory=dict)
    #: (peak, end) of the fault-free ground-step run, for the fault chart
    fault_free: tuple | None = None

    @property
    def applicable(self) -> list:
        return [c for c in self.checks if c.passed is not None]

    @property
    def passed(self) -> bool:
        return bool(self.applicable) and all(c.passed for c in self.applicable)


class _Harness:
    """Builds the bench's systems around the controller under test."""

    def __init__(self, controller_fmu, fmu_dir, iface: Interface, start: dict, step: float):
        from ..core.model import AvisModel
        self.fmu, self.fmu_dir, self.iface, self.start, self.step = (
            str(controller_fmu), fmu_dir, iface, start, step)
        # R⁺ and Ba⁺ of the modal variant: the plant's geometry, start values included
        fields = {k: v for k, v in start["plant"].items()
                  if k in AvisParameters.__dataclass_fields__}
        self.model = AvisModel(AvisParameters(**fields))
        self.connections = harness_connections(iface, self.model)
        self.forces = {a: self.connections[f"plant.{a}"] for a in ACTUATORS}

    def system(self, name, fault=None, controlled=True, **kw):
        spec = scenario(name, self.fmu_dir,
                        "noninteracting" if name == "positioning" else "none", step=self.step,
                        plant_start={**self.start["plant"], **(fault or {})},
                        ground_start=self.start["ground"], **kw)
        spec.instances = [i for i in spec.instances if i.name != "controller"]
        spec.events = []
        if controlled:
            spec.instances.append(InstanceSpec("controller", self.fmu,
                                               dict(self.start["controller"])))
            spec.connections = dict(self.connections)
        if controlled and spec.record is not None:
            spec.record = list(spec.record) + self.force_sources()
        return spec

    def positioning(self):
        """The reference steps, to the controller's own reference inputs and units."""
        spec = self.system("positioning")
        refs = ("r_x", "r_y", "r_z", "r_phi_x", "r_phi_y", "r_phi_z")
        spec.events = [InputEvent(float(i + 1), f"controller.{self.iface.inputs[r][0]}",
                                  STEP_SIZE * self.iface.inputs[r][1])
                       for i, r in enumerate(refs) if r in self.iface.inputs]
        return spec

    def force_sources(self) -> list[str]:
        return sorted({src for terms in self.forces.values() for src in terms})

    def actuator_forces(self, res) -> np.ndarray:
        """The plant's actuator forces [N] over the run, columns f_x1 ... f_z4."""
        return np.column_stack([sum(g * res[src] for src, g in self.forces[a].items())
                                for a in ACTUATORS])


def _run(spec, realtime, report, label, clock=None):
    m = Master(spec)
    res = m.run(realtime=realtime, clock=clock)
    if realtime:
        report.realtime.append((label, m.realtime_stats))
    return res


def _amplitude(t, y, f, settle):
    sel = t >= settle
    w = 2 * np.pi * f
    X = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(sel.sum())])
    c, *_ = np.linalg.lstsq(X, y[sel], rcond=None)
    return float(np.hypot(c[0], c[1]))


def run_bench(controller_fmu, fmu_dir, out_dir, scenarios=SCENARIOS, requirements=None,
              start_values=None, step=CONTROLLER_STEP, realtime=False, faults=True,
              mapping=None, interface: str = "auto", clock=None) -> BenchReport:
    """Check the interface, run the standard scenarios, write report.md and report.html.

    ``fmu_dir`` holds our ``AvisPlant.fmu`` and ``GroundVibration.fmu``.
    ``mapping`` (a dict or a mapping file) maps the controller's names and units;
    ``interface`` is ``auto``, ``sensors`` or ``modal``. Raises :class:`BenchError`
    when the interface does not fit (with every problem listed), before anything
    runs. A requirement that needs a signal the controller lacks is not applicable.

    Parameters
    ----------
    controller_fmu : str or Path
        The controller under test.
    fmu_dir : str or Path
        Folder of our plant and ground FMUs.
    out_dir : str or Path
        Where the reports and figures go.
    scenarios : sequence of str
        A subset of :data:`SCENARIOS`.
    requirements : dict, optional
        :func:`load_requirements` (default: the defaults).
    start_values : dict, optional
        ``{"instance.variable": value}`` for the controller, plant and ground.
    step : float
        Communication step [s].
    realtime : bool
        Pace the runs to the wall clock.
    faults : bool
        Run the fault injection.
    mapping : dict or str or Path, optional
        The controller's names and units (a mapping or a mapping file).
    interface : str
        ``auto``, ``sensors`` or ``modal``.
    clock : callable, optional
        Clock of the real-time pacing [s].
    """
    from .bench_report import controller_identity, write_reports
    from .plotting import (
        bench_time_response,
        fault_bars,
        time_response,
        transmissibility_chart,
        vc_chart,
    )

    controller_fmu = Path(controller_fmu)
    try:
        iface = resolve_interface(controller_fmu, mapping, interface)
    except BenchError as exc:
        raise BenchError(f"{controller_fmu.name} does not fit the interface "
                         f"(docs/interface.md, or `cosim bench --print-interface`): {exc}"
                         ) from None
    req = requirements or load_requirements()
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise BenchError(f"unknown scenario(s) {unknown}; expected some of {list(SCENARIOS)}")
    start = group_by_instance(dict(start_values or {}), ("plant", "controller", "ground"))
    harness = _Harness(controller_fmu, fmu_dir, iface, start, step)
    # the start values and the wiring checked once, before anything runs
    Master(harness.system("paper-steps"))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = BenchReport(controller_fmu.name, interface=iface,
                      identity=controller_identity(controller_fmu))
    flim = req["force"]["limit_N"]
    pose = [f"plant.{a}" for a in AXES]

    def record(res, name):
        pk = float(np.abs(np.column_stack([res[k] for k in pose])).max())
        ok = np.isfinite(pk) and pk <= req["stability"]["max_pose"]
        rep.checks.append(Check("stability: bounded pose", name, f"{pk:.3g}",
                                f"<= {req['stability']['max_pose']:g} m or rad", bool(ok)))
        return ok

    if "paper-steps" in scenarios:
        res = _run(harness.system("paper-steps", rise_time=0.02), realtime, rep,
                   "paper-steps", clock)
        if record(res, "paper-steps"):
            P = np.column_stack([res[k] for k in pose])
            peak = np.abs(P).max()
            end = np.abs(P[-1]).max()
            frac = req["stability"]["settled_fraction"]
            rep.checks.append(Check("stability: settled at the end", "paper-steps",
                                    f"{end / peak:.3g} of the peak", f"<= {frac:g}",
                                    bool(end <= frac * peak)))
            t = res.time
            sel = (t >= WINDOW[0]) & (t < WINDOW[1])
            cross = float(np.abs(P[sel, 1:]).max())
            rep.checks.append(Check("peak cross-axis motion (x ground step, 1-2 s)",
                                    "paper-steps", f"{cross:.3g} m or rad",
                                    f"<= {req['cross_axis']['max_peak']:g}",
                                    bool(cross <= req["cross_axis"]["max_peak"])))
            fpk = float(np.abs(harness.actuator_forces(res)).max())
            rep.checks.append(Check("peak actuator force", "paper-steps", f"{fpk:.4g} N",
                                    f"<= {flim:g} N", bool(fpk <= flim)))
        P = np.column_stack([res[k] for k in pose])
        rep.fault_free = (float(np.abs(P).max()), float(np.abs(P[-1]).max()))
        passive = Master(harness.system("paper-steps", controlled=False, rise_time=0.02,
                                        record=pose)).run()
        rep.figures.append(("Ground steps of 0.01 m or rad, 20 ms rise: passive, "
                            "controlled, cross-axis", bench_time_response(
                                res.time, P, np.column_stack([passive[k] for k in pose]),
                                out / "bench_paper_steps.png",
                                f"{controller_fmu.name}: ground steps (20 ms rise)")))
    if "positioning" in scenarios:
        label = (f"settling time of a {STEP_SIZE:g} m step in x "
                 f"({req['settling']['band']:.0%} band)")
        if "r_x" not in iface.inputs:
            rep.checks.append(Check(label, "positioning", "the controller has no reference "
                                    "input r_x", f"<= {req['settling']['max_time_s']:g} s",
                                    None))
        else:
            res = _run(harness.positioning(), realtime, rep, "positioning", clock)
            if record(res, "positioning"):
                t, x = res.time, res["plant.x"]
                band = req["settling"]["band"] * STEP_SIZE
                sel = (t >= WINDOW[0]) & (t < WINDOW[1])
                outside = np.flatnonzero(np.abs(x[sel] - STEP_SIZE) > band)
                ts = float(t[sel][outside[-1]] - 1.0 + step) if outside.size else 0.0
                if outside.size and outside[-1] == sel.sum() - 1:
                    ts = float("inf")
                rep.checks.append(Check(label, "positioning", f"{ts:.3g} s",
                                        f"<= {req['settling']['max_time_s']:g} s",
                                        bool(ts <= req["settling"]["max_time_s"])))
            rep.figures.append(("Positioning: reference steps of 0.01 m or rad",
                                time_response(res, out / "bench_positioning.png",
                                              f"{controller_fmu.name}: positioning steps")))
    if "sine" in scenarios:
        a = req["attenuation"]
        for axis in a["axes"]:
            for f, need in zip(a["frequencies_hz"], a["min_dB"], strict=True):
                period = 1.0 / f
                stop = round((1.0 + 5 * period) / step) * step
                amps = []
                for ctrl in (True, False):
                    spec = harness.system("sine", controlled=ctrl, stop=stop, freq=f,
                                          amplitude=a["amplitude"], axis=axis,
                                          record=[f"plant.{axis}"])
                    res = _run(spec, realtime and ctrl, rep, f"sine {axis} {f:g} Hz", clock)
                    amps.append(_amplitude(res.time, res[f"plant.{axis}"], f, 1.0))
                gain = 20 * np.log10(amps[1] / amps[0]) if amps[0] > 0 else np.inf
                rep.checks.append(Check(f"attenuation against the passive table, {axis}, "
                                        f"{f:g} Hz", "sine", f"{gain:.1f} dB",
                                        f">= {need:g} dB", bool(gain >= need)))
                d = rep.sine.setdefault(axis, {"freqs": [], "controlled_dB": [],
                                               "passive_dB": [], "limit_dB": []})
                amp = a["amplitude"]
                d["freqs"].append(f)
                d["controlled_dB"].append(float(20 * np.log10(max(amps[0], 1e-300) / amp)))
                d["passive_dB"].append(float(20 * np.log10(max(amps[1], 1e-300) / amp)))
                d["limit_dB"].append(d["passive_dB"][-1] - need)
        if rep.sine:
            rep.figures.append(("Transmissibility from the ground sine runs",
                                transmissibility_chart(rep.sine, out / "bench_sine.png",
                                                       f"{controller_fmu.name}: "
                                                       "transmissibility")))
    if "vc" in scenarios:
        v = req["vc"]
        spec = harness.system("vc", stop=v["duration_s"], vc_class=v["floor"])
        res = _run(spec, realtime, rep, "vc", clock)
        if record(res, "vc"):
            m = run_metrics(res, "vc")
            got, need = m["vc_class"], v["required"]
            passive = Master(harness.system("vc", controlled=False, stop=v["duration_s"],
                                            vc_class=v["floor"])).run()
            rep.vc = _vc_bands(res, passive, got)
            rep.figures.append((f"VC chart: one-third-octave RMS velocity on a {v['floor']} "
                                "floor", vc_chart(
                                    rep.vc["fc"], {"controlled table": rep.vc["controlled"],
                                                   "passive table": rep.vc["passive"],
                                                   "floor": rep.vc["floor"]}, VC_CLASSES,
                                    out / "bench_vc.png",
                                    f"{controller_fmu.name}: {got} on a {v['floor']} floor")))
            order = sorted(VC_CLASSES, key=VC_CLASSES.get)          # tightest first
            ok = got != "none" and order.index(got) <= order.index(need)
            rep.checks.append(Check(f"VC class reached on a {v['floor']} floor", "vc",
                                    f"{got} ({m['vc_band_max'] * 1e6:.3g} µm/s)",
                                    f"{need} or better", bool(ok)))
    if faults:
        for label, fault in FAULTS.items():
            fault = dict(fault)
            delay = fault.pop("delay", 0)
            spec = harness.system("paper-steps", fault, rise_time=0.02, record=pose)
            if delay:
                spec.delays = {"controller": delay}
            try:
                res = Master(spec).run()
                P = np.column_stack([res[k] for k in pose])
                peak = float(np.abs(P).max())
                bounded = bool(np.isfinite(peak) and peak <= req["stability"]["max_pose"])
                t = res.time
                sel = (t >= WINDOW[0]) & (t < WINDOW[1])
                rep.faults.append((label, bounded, peak, float(np.abs(P[-1]).max()),
                                   float(np.abs(P[sel, 1:]).max()), ""))
            except CosimError as exc:
                rep.faults.append((label, False, np.nan, np.nan, np.nan, str(exc)[:200]))
    if rep.faults and rep.fault_free is not None:
        rep.figures.append(("Fault injection: peak and end pose against the fault-free run",
                            fault_bars([f[0] for f in rep.faults], [f[2] for f in rep.faults],
                                       [f[3] for f in rep.faults], *rep.fault_free,
                                       out / "bench_faults.png",
                                       f"{controller_fmu.name}: injected faults",
                                       bounded=[f[1] for f in rep.faults])))
    write_reports(rep, out, req)
    return rep


def _vc_bands(res, passive, cls: str, settle: float = 1.0) -> dict:
    """Per one-third-octave band, the largest RMS velocity over x, y, z after ``settle``
    (the quantity :func:`cosim.run.metrics.run_metrics` judges), for the controlled and the
    passive table and the floor."""
    from ..run.metrics import band_rms

    def worst(r, names):
        t = r.time
        sel = t >= settle
        bands = [band_rms(t[sel], r[n][sel]) for n in names]
        return bands[0][0], np.max([b for _, b in bands], axis=0)

    fc, top = worst(res, ("plant.v_x", "plant.v_y", "plant.v_z"))
    _, pas = worst(passive, ("plant.v_x", "plant.v_y", "plant.v_z"))
    _, floor = worst(res, ("ground.v_xb", "ground.v_yb", "ground.v_zb"))
    return {"fc": fc.tolist(), "controlled": top.tolist(), "passive": pas.tolist(),
            "floor": floor.tolist(), "band_max": float(top.max()), "class": cls,
            "settle": settle}
