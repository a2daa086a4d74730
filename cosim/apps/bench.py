"""Controller-in-the-loop bench: any controller FMU against the plant and ground source."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..core.parameters import CONTROLLER_STEP
from ..run.master import Master
from ..run.start_values import group_by_instance
from .bench_checks import Check
from .bench_faults import FAULTS, faults
from .bench_frequency import sine, transmissibility
from .bench_harness import Harness
from .bench_interface import BenchError, Interface
from .bench_interface import resolve_interface as _resolve
from .bench_requirements import DEFAULT_REQUIREMENTS, load_requirements, noise_levels
from .bench_scenarios import BenchScenario, Context, paper_steps, positioning, vc
from .bench_timing import compute_time, realtime_check

__all__ = ["check_interface", "resolve_interface", "DEFAULT_REQUIREMENTS", "load_requirements",
           "run_bench", "BenchError", "SCENARIOS", "REGISTRY", "Check", "BenchReport"]


def _n_sine(req) -> int:
    a = req["attenuation"]
    return 2 * len(a["axes"]) * len(a["frequencies_hz"])


#: The bench's scenarios, name -> :class:`~cosim.apps.bench_scenarios.BenchScenario`, in
#: the order they run; ``faults`` runs unless ``--no-faults``.
REGISTRY = {s.name: s for s in (
    BenchScenario("paper-steps", "Fig. 4's ground steps (20 ms rise): bounded, settled, "
                  "cross-axis motion, actuator force", paper_steps, lambda r: 2),
    BenchScenario("positioning", "reference steps: bounded, settling time, actuator force",
                  positioning, lambda r: 1),
    BenchScenario("sine", "steady-state ground sines: attenuation against the passive "
                  "table", sine, _n_sine),
    BenchScenario("transmissibility", "broadband ground noise on all six axes: H1 "
                  "transmissibility with coherence, controlled and passive",
                  transmissibility, lambda r: 2),
    BenchScenario("vc", "floor vibration of a VC class over several seeds: the class "
                  "reached", vc, lambda r: int(r["vc"]["seeds"]) + 1),
    BenchScenario("faults", "fault injection into the ground-step run (informational)",
                  faults, lambda r: len(FAULTS)),
)}
#: The scenarios ``--scenarios`` takes (faults are switched by ``faults``).
SCENARIOS = tuple(n for n in REGISTRY if n != "faults")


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

    from .bench_interface import load_mapping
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
        return exc.problems if getattr(exc, "problems", None) else str(exc).split("; ")
    return []


@dataclass
class BenchReport:
    """What the bench found: the checks, the pictures (``(caption, path)``), the data
    behind them and the runs.

    Parameters
    ----------
    controller : str
        The controller FMU's file name.
    checks : list of Check
        The verdicts.
    figures : list of (str, Path)
        Caption and file of each picture.
    faults : list of FaultResult
        Each injected fault's outcome.
    interface : Interface, optional
        How the controller was connected.
    identity : dict
        What identifies the controller (:func:`cosim.apps.bench_report.controller_identity`).
    sine : dict
        The sine runs' steady-state transmissibility per axis.
    transmissibility : dict
        The broadband H1 curves per axis.
    vc : dict
        The VC chart's bands and the levels per seed.
    fault_free : (float, float), optional
        Peak and end pose of the fault-free ground-step run.
    compute : dict, optional
        The controller's compute time per step (:func:`cosim.apps.bench_timing.compute_time`).
    outcomes : list of RunOutcome
        Every run, with its trajectory file.
    noise : dict
        The plant's sensor noise in the controlled runs (start values).
    wall_s : float
        Wall time of the bench [s].
    """

    controller: str
    checks: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    interface: Interface | None = None
    identity: dict = field(default_factory=dict)
    sine: dict = field(default_factory=dict)
    transmissibility: dict = field(default_factory=dict)
    vc: dict = field(default_factory=dict)
    fault_free: tuple | None = None
    compute: dict | None = None
    outcomes: list = field(default_factory=list)
    noise: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def applicable(self) -> list:
        return [c for c in self.checks if c.passed is not None]

    @property
    def passed(self) -> bool:
        return bool(self.applicable) and all(c.passed for c in self.applicable)

    @property
    def verdict(self) -> str:
        """``PASS``, ``FAIL``, or ``NOT JUDGED`` when no requirement could be judged."""
        if not self.applicable:
            return "NOT JUDGED"
        return "PASS" if self.passed else "FAIL"

    @property
    def notes(self) -> list[str]:
        """One line per run that diverged or stopped early."""
        return [f"{o.label}: {o.problem}" for o in self.outcomes if o.problem]

    @property
    def realtime(self) -> list:
        """``(run, statistics)`` of the paced runs."""
        return [(o.label, o.realtime) for o in self.outcomes if o.realtime]


def run_bench(controller_fmu, fmu_dir, out_dir, scenarios=SCENARIOS, requirements=None,
              start_values=None, step=CONTROLLER_STEP, realtime=False, faults=True,
              mapping=None, interface: str = "auto", clock=None, noise: bool = True,
              progress: bool = True) -> BenchReport:
    """Check the interface, run the scenarios, write report.md, report.html, the
    pictures and one trajectory file per run (``trajectories/*.parquet``).

    ``fmu_dir`` holds our ``AvisPlant.fmu`` and ``GroundVibration.fmu``. Raises
    :class:`BenchError` when the interface does not fit (every problem listed) before
    anything runs. A run that fails or diverges is reported, not raised: its rows up
    to then are kept, and a requirement it cannot judge is "n/a" with the reason.

    Parameters
    ----------
    controller_fmu : str or Path
        The controller under test.
    fmu_dir : str or Path
        Folder of our plant and ground FMUs.
    out_dir : str or Path
        Where the reports, figures and trajectories go.
    scenarios : sequence of str
        A subset of :data:`SCENARIOS`.
    requirements : dict, optional
        :func:`load_requirements` (default: the defaults).
    start_values : dict, optional
        ``{"instance.variable": value}`` for the controller, plant and ground.
    step : float
        Communication step [s].
    realtime : bool
        Pace the controlled runs to the wall clock and judge the deadline misses.
    faults : bool
        Run the fault injection.
    mapping : dict or str or Path, optional
        The controller's names and units (a mapping or a mapping file).
    interface : str
        ``auto``, ``sensors`` or ``modal``.
    clock : callable, optional
        Clock of the real-time pacing [s].
    noise : bool
        Sensor noise at ``[noise]``'s densities in the controlled runs.
    progress : bool
        Show the runs' progress on stderr.
    """
    import time

    from ..run.progress import progress as _progress
    from .bench_report import controller_identity, write_reports
    t_start = time.perf_counter()
    controller_fmu = Path(controller_fmu)
    try:
        iface = resolve_interface(controller_fmu, mapping, interface)
    except BenchError as exc:
        raise BenchError(f"{controller_fmu.name} does not fit the interface: {exc} (see "
                         "`cosim bench --print-interface`; `--print-interface --template "
                         "map.toml CONTROLLER.fmu` writes a mapping to fill in)") from None
    req = requirements or load_requirements()
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise BenchError(f"unknown scenario(s) {unknown}; expected some of {list(SCENARIOS)}")
    start = group_by_instance(dict(start_values or {}), ("plant", "controller", "ground"))
    out = Path(out_dir)
    levels = noise_levels(req, step) if noise else {}
    harness = Harness(controller_fmu, fmu_dir, iface, start, step, noise=levels, out=out,
                      realtime=realtime, clock=clock)
    Master(harness.system("paper-steps"))   # the start values and wiring, before any run
    out.mkdir(parents=True, exist_ok=True)
    rep = BenchReport(controller_fmu.name, interface=iface,
                      identity=controller_identity(controller_fmu),
                      noise={**levels, **{k: v for k, v in start["plant"].items()
                                          if k.startswith("sensor_noise")}})
    ctx = Context(harness, req, controller_fmu.name, out)
    chosen = [REGISTRY[s] for s in SCENARIOS if s in scenarios]
    chosen += [REGISTRY["faults"]] if faults else []
    drawers, timing_source = [], None
    with _progress(sum(s.runs(req) for s in chosen), "bench", "run") as bar:
        def step_done(o):
            if bar.n >= bar.total:        # a repeated sine run: one more than planned
                bar.total += 1
            bar.update(1)
            if o.problem:
                bar.set_postfix_str(f"{o.label}: {o.problem}")
        harness.on_run = step_done if progress else None
        for s in chosen:
            if progress:
                bar.set_postfix_str(s.name)
            res = s.run(ctx)
            rep.checks += res.checks
            drawers += res.figures
            timing_source = res.data.pop("timing_source", timing_source)
            for key, value in res.data.items():
                setattr(rep, key, value)
    rep.compute = compute_time(harness, timing_source) if timing_source is not None else None
    rep.checks += realtime_check(harness.outcomes, req, realtime, rep.compute)
    rep.outcomes = list(harness.outcomes)
    for caption, name, draw in drawers:
        rep.figures.append((caption, draw(out / name)))
    _frequency_figure(rep, out, req)
    _fault_figure(rep, out)
    rep.wall_s = time.perf_counter() - t_start
    write_reports(rep, out, req)
    return rep


def _frequency_figure(rep, out, req):
    if not (rep.sine or rep.transmissibility):
        return
    from .plotting import transmissibility_chart
    rep.figures.append(("Transmissibility: broadband H1 curves (solid where the coherence "
                        f"is at least {req['transmissibility']['min_coherence']:g}), "
                        "steady-state sine points and the requirement",
                        transmissibility_chart(rep.transmissibility, rep.sine,
                                               out / "bench_transmissibility.png",
                                               f"{rep.controller}: transmissibility",
                                               req["transmissibility"]["min_coherence"])))


def _fault_figure(rep, out):
    if not rep.faults or rep.fault_free is None:
        return
    from .plotting import fault_bars
    rep.figures.append(("Fault injection: peak and end pose against the fault-free run",
                        fault_bars([f.fault.label for f in rep.faults],
                                   [f.peak for f in rep.faults], [f.end for f in rep.faults],
                                   *rep.fault_free, out / "bench_faults.png",
                                   f"{rep.controller}: injected faults",
                                   bounded=[f.bounded for f in rep.faults])))
