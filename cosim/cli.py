"""Command line: ``python -m cosim design|figures|build|simulate|sweep|bench|demo``."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .core.errors import CosimError
from .core.ground import VC_CLASSES
from .design.defaults import (
    ALPHA,
    CONTROLLER_DELAY,
    CONTROLLER_STEP,
    EFFORT_CORNER_HZ,
    EFFORT_LIMIT,
    EFFORT_WEIGHT,
    MAX_STEP_TARGET,
    OMEGA_MAX,
    ZETA_MIN,
)
from .run.scenarios import CONTROLLERS, SCENARIOS

VC_CHOICES = tuple(VC_CLASSES)

__all__ = ["main", "build_parser"]


def _add_design_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("design (docs/design.md)")
    g.add_argument("--alpha", type=float, default=ALPHA,
                   help=f"pole region: minimum decay rate of every pole, Re s <= -alpha "
                        f"[rad/s], of the sampled loop as s = ln(z)/h (default {ALPHA:g})")
    g.add_argument("--omega-max", type=float, default=OMEGA_MAX,
                   help=f"pole region of the ITS LMI (continuous): disc radius, |s| <= "
                        f"omega_max [rad/s], narrowed to the controller step if needed "
                        f"(default {OMEGA_MAX:g})")
    g.add_argument("--zeta-min", type=float, default=ZETA_MIN,
                   help=f"pole region: minimum damping ratio of every pole (of the sampled "
                        f"loop: every pole that does not decay e-fold per step) (default "
                        f"{ZETA_MIN:g})")
    g.add_argument("--effort-limit", type=POSITIVE, default=EFFORT_LIMIT, metavar="RATIO",
                   help="noninteracting design: largest force of an axis after an ideal "
                        "step of its own ground, in units of the step's static spring force "
                        f"(default {EFFORT_LIMIT:g})")
    g.add_argument("--effort-weight", type=float, default=EFFORT_WEIGHT,
                   help="rho, weight on the transient actuator effort W(s) diag(K)^-1 U in "
                        f"the ITS LMI's L2-gain objective and the hinf figures (default "
                        f"{EFFORT_WEIGHT:g})")
    g.add_argument("--effort-corner", type=float, default=EFFORT_CORNER_HZ, metavar="HZ",
                   help="corner of the high-pass W(s) = s/(s+a) on the effort: the static "
                        "force integral action needs is not weighed (default "
                        f"{EFFORT_CORNER_HZ:g} Hz)")
    g.add_argument("--controller-step", type=float, default=CONTROLLER_STEP,
                   help="controller sample time h [s] the noninteracting set is designed "
                        "for and every set is certified at (margins, max_step) (default "
                        f"{CONTROLLER_STEP:g})")
    g.add_argument("--delay-steps", type=POSITIVE_INT, default=CONTROLLER_DELAY, metavar="N",
                   help="steps from a sample to its force in the loop designed and "
                        "certified: 1 is the controller FMU's own computation delay, more "
                        f"adds a communication delay (default {CONTROLLER_DELAY})")
    g.add_argument("--max-step-target", type=POSITIVE, default=MAX_STEP_TARGET, metavar="S",
                   help="the designs also meet their margin targets at every step up to this "
                        "one [s] (if longer than the controller step), so that the FMUs' "
                        f"max_step reaches it (default {MAX_STEP_TARGET:g})")


#: Exit code of ``simulate`` for a run that diverged (its rows up to there are written).
EXIT_DIVERGED = 1
#: Exit code of a command whose run failed (an FMU error, failed sweep runs); 2 is kept
#: for usage errors (a bad option value, an unusable path).
EXIT_FAILED = 1
EXIT_USAGE = 2
#: Largest recording ``simulate`` allocates [bytes]; above it, record less often.
MAX_RECORD_BYTES = 2 * 1024 ** 3


def _number(kind, low, low_open, what):
    """An argparse type: a finite number of ``kind`` above ``low``."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if kind is float and not math.isfinite(value) or \
                (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
        return value
    parse.__name__ = what
    return parse


POSITIVE = _number(float, 0.0, True, "a positive finite number")
NON_NEGATIVE = _number(float, 0.0, False, "a finite number >= 0")
POSITIVE_INT = _number(int, 1, False, "a positive integer")
NON_NEGATIVE_INT = _number(int, 0, False, "a non-negative integer")


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``: tried, since permission bits and
    ``os.access`` do not tell for root, read-only mounts or pseudo file systems."""
    import tempfile
    try:
        fd, name = tempfile.mkstemp(prefix=".avis-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def _can_open_for_writing(path: Path) -> bool:
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_APPEND))   # changes nothing
    except OSError:
        return False
    return True


def _writable_file(path: Path, option: str) -> None:
    """Refuse, before any run, an output file that cannot be written."""
    if path.is_dir():
        raise UsageError(f"{option} {str(path)!r} is a folder; expected a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {str(path)!r}: the folder {str(parent)!r} does not exist")
    if not _can_create_in(parent) or (path.exists() and not _can_open_for_writing(path)):
        raise UsageError(f"{option} {str(path)!r} cannot be written (permission denied)")


def _writable_dir(path: Path, option: str) -> None:
    """Refuse an output folder that exists as a file or cannot be written."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {str(path)!r} is a file; expected a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not _can_create_in(probe):
        raise UsageError(f"{option} {str(path)!r} cannot be written (permission denied)")


def _fmu_dir(path: Path, option: str = "--fmus") -> None:
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {str(path)!r} is a file; expected the folder of the FMUs")


class UsageError(CosimError, ValueError):
    """A command-line option has a value the command cannot use (exit code 2)."""


def _spec(args):
    from .design.lmi import PoleRegion, SolverOptions
    from .design.synthesis import DesignSpec
    return DesignSpec(PoleRegion(args.alpha, args.omega_max, args.zeta_min),
                      args.effort_weight, SolverOptions(),
                      args.controller_step, effort_corner_hz=args.effort_corner,
                      delay_steps=args.delay_steps, effort_limit=args.effort_limit,
                      max_step_target=args.max_step_target)


def _add_scenario_options(p: argparse.ArgumentParser, seed_alias: bool = False) -> None:
    """The scenario options ``simulate`` and ``sweep`` share (same names, same defaults)."""
    g = p.add_argument_group("scenario")
    g.add_argument("--step", type=POSITIVE, default=CONTROLLER_STEP, metavar="H",
                   help=f"communication step [s] (default {CONTROLLER_STEP:g}, the "
                        "controller's design step; a controller refuses a step above its "
                        "certified max_step)")
    g.add_argument("--stop", type=POSITIVE, default=None, metavar="T",
                   help="stop time [s] (default: 7 for the step scenarios, 3 for sine, "
                        "10 for vc and table)")
    g.add_argument("--rise-time", type=NON_NEGATIVE, default=0.0, metavar="S",
                   help="paper-steps: raised-cosine rise time of the ground steps [s] "
                        "(default 0, ideal steps)")
    g.add_argument("--freq", type=POSITIVE, default=5.0, metavar="HZ",
                   help="sine: frequency [Hz] (default 5)")
    g.add_argument("--amplitude", type=NON_NEGATIVE, default=1e-4, metavar="A",
                   help="sine: amplitude [m or rad] (default 1e-4); the attenuation metric "
                        "is the excited axis's amplitude over it")
    g.add_argument("--axis", default="z", choices=("x", "y", "z", "phi_x", "phi_y", "phi_z"),
                   help="sine: ground axis, and the axis the metrics judge (default z)")
    g.add_argument("--vc-class", default="VC-A", choices=VC_CHOICES,
                   help="vc: floor class (default VC-A)")
    names = ("--vc-seed", "--seed") if seed_alias else ("--vc-seed",)
    g.add_argument(*names, dest="vc_seed", type=NON_NEGATIVE_INT, default=0, metavar="N",
                   help="vc: seed of the floor-vibration generator (default 0)"
                        + ("; --seed is the same option" if seed_alias else ""))
    g.add_argument("--file", default=None, metavar="CSV", type=_readable_file,
                   help="table: CSV with 'time' and any of the twelve ground columns "
                        "(x_b ... omega_zb)")
    g.add_argument("--set", action="append", default=[], metavar="INST.VAR=VALUE",
                   dest="set_values",
                   help="start value of a parameter or input, INST one of plant, controller, "
                        "ground, e.g. plant.m=300 or controller.force_limit=200; repeatable. "
                        "Unknown names are refused before the run, with close matches")


INSTANCES = ("plant", "controller", "ground")


def _scenario_kwargs(args) -> dict:
    """Keyword arguments of :func:`cosim.run.scenarios.scenario` from the scenario options."""
    return {"step": args.step, "stop": args.stop, "rise_time": args.rise_time,
            "freq": args.freq, "amplitude": args.amplitude, "axis": args.axis,
            "vc_class": args.vc_class, "seed": args.vc_seed,
            "file": None if args.file is None else str(args.file)}


def _readable_file(text: str) -> Path:
    path = Path(text).expanduser()
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not a file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text!r} cannot be read (permission denied)")
    return path.resolve()          # workers may run in another folder


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: every command and option, with its help."""
    p = argparse.ArgumentParser(
        prog="python -m cosim",
        description="6-DoF active vibration isolation table: noninteracting control by "
                    "LMI, as FMI co-simulation components.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("design", help="design and certify the gain sets",
                       description="Run the LMI designs (noninteracting and ITS), certify "
                                   "them and the paper's printed gains, and write "
                                   "DIR/gains.json and DIR/design.md.")
    d.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder (created if missing)")
    _add_design_options(d)

    f = sub.add_parser("figures", help="write Fig. 3, 4 and 5 as PNG",
                       description="Write the paper's Fig. 3 (transmissibility), Fig. 5 "
                                   "(positioning) and a Fig. 4-style ground-step response "
                                   "of the continuous closed loop, as PNG files in DIR.")
    f.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder (created if missing)")
    f.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="gains.json to plot; by default the design is run first into DIR")

    s = sub.add_parser("simulate", help="co-simulate a scenario with the FMUs",
                       description="Co-simulate SCENARIO with fmpy at a fixed step: the "
                                   "ground source, the plant and a controller FMU, "
                                   "Gauss-Seidel in the order of their declared "
                                   "dependencies. Writes a CSV with 'time' and "
                                   "'instance.variable' columns.")
    s.add_argument("scenario", choices=tuple(SCENARIOS),
                   help="; ".join(f"{k}: {v}" for k, v in SCENARIOS.items()))
    s.add_argument("--controller", default="noninteracting", choices=tuple(CONTROLLERS),
                   help="controller FMU and gain set: " + "; ".join(
                       f"{k}: {v[2]}" for k, v in CONTROLLERS.items())
                   + " (default noninteracting)")
    _add_scenario_options(s, seed_alias=True)
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="master algorithm; no FMU output depends on an input, so both give "
                        "the same trajectory (default gauss-seidel)")
    s.add_argument("--delay", type=NON_NEGATIVE_INT, default=0, metavar="N",
                   help="communication delay [steps] of the controller's inputs (sensors, "
                        "ground, references), on top of its own step of computation delay, "
                        "as a bus or a slow host adds; the gains' certified delay_margin_steps "
                        "says how much keeps the loop stable (default 0)")
    s.add_argument("--output-interval", type=POSITIVE, default=None, metavar="DT",
                   help="record every DT seconds, a multiple of --step (default: every step)")
    s.add_argument("--fmus", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="folder of the FMUs; built there (design included) if missing "
                        "(default build/fmus)")
    s.add_argument("--out", type=Path, default=Path("results.csv"), metavar="CSV",
                   help="results file (default results.csv)")
    s.add_argument("--metrics", type=Path, default=None, metavar="JSON",
                   help="also write the run's metrics (peaks, RMS, cross-axis ratio, "
                        "attenuation, VC class: the columns of a sweep row) and the start "
                        "values the FMUs used")
    s.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="also plot the top-plate pose against time")
    s.add_argument("--ssp", type=Path, default=None, metavar="SSP",
                   help="also export the system as SSP 1.0 (SystemStructure.ssd and the "
                        "FMUs), for fmpy.ssp, libcosim and other SSP importers")

    w = sub.add_parser("sweep", help="batch co-simulation: grids, random draws, gain sets",
                       description="Run many co-simulations of one scenario with varied "
                                   "parameters, on a dask LocalCluster (one worker process "
                                   "per core) or an existing scheduler. Writes DIR/runs.csv "
                                   "(streamed as runs finish) and DIR/runs.parquet: one row "
                                   "per run with its parameters, status, error and metrics. "
                                   "The exit code is 0 when every run succeeded, 1 when "
                                   "any failed (they are in the table), 2 for a usage "
                                   "error.")
    w.add_argument("--scenario", default="paper-steps", choices=tuple(SCENARIOS),
                   help="scenario of every run (default paper-steps)")
    w.add_argument("--controller", default="noninteracting",
                   help="comma-separated controllers, each combined with every parameter "
                        "point, e.g. noninteracting,its (default noninteracting)")
    w.add_argument("--vary", action="append", metavar="INST.VAR=V1,V2,...",
                   help="grid values of a start value, e.g. plant.m=250,288,350; repeat for "
                        "a multi-dimensional grid (every combination)")
    w.add_argument("--sample", action="append", metavar="INST.VAR=DIST:A:B",
                   help="random draws, DIST uniform:lo:hi or normal:mean:std, e.g. "
                        "plant.m=uniform:250:350; repeatable")
    w.add_argument("--runs", type=POSITIVE_INT, default=8,
                   help="number of random draws (default 8)")
    w.add_argument("--seed", type=NON_NEGATIVE_INT, default=0,
                   help="seed of the draws (default 0)")
    w.add_argument("--study", choices=("robustness",), default=None,
                   help="built-in example: payload mass and inertia ±30 %%, centre of mass "
                        "offset up to 3 cm, noninteracting against ITS, with a plot")
    _add_scenario_options(w)
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="dask scheduler address (tcp://host:8786); 'serial' runs in this "
                        "process; default: a LocalCluster of --workers processes")
    w.add_argument("--workers", type=POSITIVE_INT, default=None,
                   help="LocalCluster worker processes (default: one per core)")
    w.add_argument("--chunk", type=POSITIVE_INT, default=4,
                   help="runs per task; each worker resets and reuses its FMUs within a "
                        "chunk (default 4)")
    w.add_argument("--resume", action="store_true",
                   help="skip the runs already in DIR/runs.csv")
    w.add_argument("--trajectories", action="store_true",
                   help="also write every run's full result to DIR/trajectories/")
    w.add_argument("--fmus", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="folder of the FMUs (built there if missing; default build/fmus)")
    w.add_argument("--out", type=Path, default=Path("sweep"), metavar="DIR",
                   help="output folder (default ./sweep)")

    b = sub.add_parser("bench", help="controller-in-the-loop bench of a controller FMU",
                       description="Check a controller FMU's interface against the "
                                   "project's interface (reporting what is missing or "
                                   "mistyped, with units, "
                                   "before anything runs), run it in closed loop with our "
                                   "plant and ground source through the standard scenarios, "
                                   "and write DIR/report.md and DIR/report.html with pass or "
                                   "fail per requirement. Exit code 0 when every "
                                   "requirement passes, 1 otherwise, 2 when the interface "
                                   "does not fit.")
    b.add_argument("controller", type=Path, metavar="CONTROLLER.fmu", nargs="?",
                   help="the controller FMU under test")
    b.add_argument("--print-interface", action="store_true",
                   help="print the interface (signals, units, signs, positions, variants, "
                        "mapping files) and exit; with --template, write a mapping file "
                        "to fill in instead")
    b.add_argument("--template", type=Path, default=None, metavar="TOML",
                   help="with --print-interface: write a mapping template there (names "
                        "taken from CONTROLLER.fmu where they match)")
    b.add_argument("--map", type=Path, default=None, metavar="TOML",
                   help="mapping of the controller's own variable names and units to the "
                        "interface: [signals] d_x1 = { name = \"pos1_mm\", scale = 1000.0 }")
    b.add_argument("--interface", choices=("auto", "sensors", "modal"), default="auto",
                   help="sensors: sensors in, actuator forces out; modal: pose and rate in, "
                        "generalised forces out (the bench maps them by R+ and Ba+); auto "
                        "detects it from the controller's variables (default)")
    b.add_argument("--scenarios", default="paper-steps,positioning,sine,vc",
                   help="comma-separated subset of paper-steps, positioning, sine, vc "
                        "(default: all)")
    b.add_argument("--requirements", type=Path, default=None, metavar="TOML",
                   help="thresholds overriding the defaults; tables [stability], "
                        "[attenuation], [cross_axis], [settling], [force], [vc]")
    b.add_argument("--start", "--set", action="append", default=[], metavar="INST.VAR=VALUE",
                   dest="set_values",
                   help="start value of a parameter or input, INST one of controller (the "
                        "FMU under test), plant, ground, e.g. controller.K_p=2e5; "
                        "repeatable. Unknown names are refused before the run")
    b.add_argument("--step", type=POSITIVE, default=CONTROLLER_STEP,
                   help=f"communication step [s] (default {CONTROLLER_STEP:g})")
    b.add_argument("--no-faults", action="store_true",
                   help="skip the fault injection (nine more ground-step runs), for a quick "
                        "check of the requirements")
    b.add_argument("--realtime", action="store_true",
                   help="pace the master to the wall clock and report deadline misses and "
                        "jitter (for a controller on hardware or in another process)")
    b.add_argument("--fmus", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="folder of our plant and ground FMUs (built if missing)")
    b.add_argument("--out", type=Path, default=Path("bench"), metavar="DIR",
                   help="report folder (default ./bench)")

    k = sub.add_parser("build", help="build the four FMUs (as build_fmus.py)",
                       description="Build AvisPlant.fmu, GroundVibration.fmu, "
                                   "NoninteractingController.fmu (noninteracting gains, "
                                   "ground feedforward on) and ItsController.fmu (ITS gains, "
                                   "feedforward off) with pythonfmu, and validate each with "
                                   "fmpy. Works from a checkout and from an installed wheel.")
    k.add_argument("--out", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="output folder (default build/fmus)")
    k.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="gains.json from 'python -m cosim design'; by default the design "
                        "is run first and its gains.json written into DIR")
    k.add_argument("--no-gateway", action="store_true",
                   help="keep pythonfmu's own linux64 binary instead of compiling the "
                        "project's (bad input then gives fmi2Discard at doStep, not "
                        "fmi2Error, and C hosts must preload libpython)")

    m = sub.add_parser("demo", help="the main job: design, FMUs, figures",
                       description="Design and certify the gains, build the four FMUs into "
                                   "DIR/fmus (as build_fmus.py does), and write the figures. "
                                   "The co-simulated scenarios come with the master.")
    m.add_argument("--out", type=Path, default=Path("demo-output"), metavar="DIR",
                   help="output folder (default ./demo-output)")
    _add_design_options(m)
    return p


def _simulate(args) -> int:
    from .run.master import MasterError
    from .run.metrics import DIVERGED, divergence
    from .run.scenarios import scenario
    from .run.start_values import group_by_instance, parse_assignments

    _fmu_dir(args.fmus)
    _writable_file(args.out, "--out")
    if args.plot is not None:
        if args.plot.suffix.lower() not in PLOT_FORMATS:
            raise UsageError(f"--plot {str(args.plot)!r}: unknown image format "
                             f"{args.plot.suffix!r}; expected one of {sorted(PLOT_FORMATS)}")
        _writable_file(args.plot, "--plot")
    if args.ssp is not None:
        _writable_file(args.ssp, "--ssp")
    if args.metrics is not None:
        _writable_file(args.metrics, "--metrics")
    fmus = args.fmus
    _ensure_fmus(fmus)
    start = group_by_instance(parse_assignments(args.set_values, "--set"), INSTANCES)
    if start["controller"] and args.controller == "none":
        raise UsageError("--set controller.* needs a controller (--controller none has none)")
    spec = scenario(args.scenario, fmus, args.controller, output_interval=args.output_interval,
                    plant_start=start["plant"], controller_start=start["controller"],
                    ground_start=start["ground"], **_scenario_kwargs(args))
    spec.algorithm = args.algorithm
    rows = spec.n_steps // spec.output_every + 1
    cols = 1 + _n_outputs(spec)
    if rows * cols * 8 > MAX_RECORD_BYTES:
        raise UsageError(f"--step {args.step:g} to --stop {spec.stop:g} records {rows} rows of "
                         f"{cols} values ({rows * cols * 8 / 1024 ** 3:.1f} GiB); record less "
                         "often with --output-interval, or shorten --stop")
    if args.delay:
        if args.controller == "none":
            raise UsageError("--delay needs a controller (--controller none has none)")
        spec.delays = {"controller": args.delay}
    from .run.master import Master
    master = Master(spec)             # start values checked before anything is written
    if args.ssp is not None:
        from .run.ssp import export_ssp
        print(f"wrote {export_ssp(spec, args.ssp)}")
    try:
        res = master.run(progress=True)
    except MasterError as exc:
        if exc.result is not None and len(exc.result.data):
            exc.result.to_csv(args.out)
            print(f"wrote the {len(exc.result.data)} rows before the failure to {args.out}",
                  file=sys.stderr)
        raise
    bad = divergence(res)
    if bad is not None:
        k, col, value = bad
        kept = res.head(k + 1)
        kept.to_csv(args.out)
        print(f"error: the run diverged: {col} = {value:.4g} at t = {res.time[k]:.6g} s "
              f"(beyond {DIVERGED:g} m or rad); the loop is unstable at h = {args.step:g} s"
              f"{f' with --delay {args.delay}' if args.delay else ''}. Wrote the "
              f"{len(kept.data)} rows up to it to {args.out}", file=sys.stderr)
        return EXIT_DIVERGED
    res.to_csv(args.out)
    print(f"wrote {args.out} ({len(res.data)} rows, {len(res.columns) - 1} variables)")
    if args.metrics is not None:
        import json

        from .run.metrics import run_metrics
        m = run_metrics(res, spec.metrics)
        doc = {"scenario": args.scenario, "controller": args.controller,
               # non-finite as in the sweep's CSV ("nan", "inf"): JSON has no such numbers
               "metrics": {k: v if isinstance(v, str) or math.isfinite(v) else repr(v)
                           for k, v in m.items()},
               "start_values": res.start_values, "metric_settings": spec.metrics}
        args.metrics.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.metrics}")
    if args.plot is not None:
        from .apps.plotting import time_response
        time_response(res, args.plot, f"{args.scenario}, controller {args.controller}, "
                                      f"h = {args.step:g} s")
        print(f"wrote {args.plot}")
    return 0


PLOT_FORMATS = {".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff",
                ".webp"}


def _n_outputs(spec) -> int:
    from .run.fmi import extracted
    return sum(1 for i in spec.instances for v in extracted(i.fmu)[0].modelVariables
               if v.causality == "output" and v.type == "Real")


def _ensure_fmus(fmus: Path) -> None:
    from .fmu.build import FMU_NAMES, build_all
    needed = [f"{identifier}.fmu" for identifier in FMU_NAMES]
    if not all((fmus / n).exists() for n in needed):
        print(f"building the FMUs into {fmus} (design included) ...", file=sys.stderr)
        build_all(fmus, only_missing=True)     # another process may be building them


def _sweep(args) -> int:
    import re

    from .apps.sweep import SweepSpec, parse_sample, parse_vary, robustness_study, run_sweep
    from .run.start_values import parse_assignments

    _fmu_dir(args.fmus)
    _writable_dir(args.out, "--out")
    if args.scheduler not in (None, "serial") and not re.fullmatch(
            r"(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+(:\d+)?/?|[A-Za-z0-9.\-]+:\d+", args.scheduler):
        raise UsageError(f"--scheduler {args.scheduler!r} is not a dask scheduler address; "
                         "expected tcp://host:port (or 'serial')")
    _ensure_fmus(args.fmus)
    kw = _scenario_kwargs(args)
    if args.scenario == "table" and kw["file"] is None:
        raise UsageError("--scenario table needs --file motion.csv")
    start = parse_assignments(args.set_values, "--set")
    if args.study == "robustness":
        sweep = robustness_study(runs=args.runs, seed=args.seed)
        # the study fixes its scenario; only the step, and a stop given, apply
        sweep.scenario_kwargs.update({"step": kw["step"]} if kw["stop"] is None
                                     else {"step": kw["step"], "stop": kw["stop"]})
        sweep.start = start
    else:
        sweep = SweepSpec(args.scenario, [c.strip() for c in args.controller.split(",")],
                          vary=parse_vary(args.vary), sample=parse_sample(args.sample),
                          runs=args.runs, seed=args.seed, scenario_kwargs=kw, start=start)
    rows, failed = run_sweep(sweep, args.fmus, args.out, scheduler=args.scheduler,
                             workers=args.workers, chunk_size=args.chunk, resume=args.resume,
                             trajectories=args.trajectories)
    print(f"wrote {args.out / 'runs.csv'} and {args.out / 'runs.parquet'}: {len(rows)} runs, "
          f"{failed} failed")
    if args.study == "robustness":
        from .apps.plotting import robustness_figure
        print(f"wrote {robustness_figure(rows, args.out / 'robustness.png')}")
    return EXIT_FAILED if failed else 0


def _bench(args) -> int:
    from .apps.bench import load_requirements, run_bench
    from .run.start_values import parse_assignments

    if args.print_interface:
        from .apps.bench_interface import interface_text, mapping_template
        if args.template is None:
            print(interface_text())
            return 0
        _writable_file(args.template, "--template")
        md = None
        if args.controller is not None:
            from fmpy import read_model_description
            md = read_model_description(str(args.controller))
        args.template.write_text(mapping_template(md))
        print(f"wrote {args.template}")
        return 0
    if args.controller is None:
        raise UsageError("bench needs CONTROLLER.fmu (or --print-interface)")
    if not args.controller.is_file():
        raise UsageError(f"CONTROLLER.fmu {str(args.controller)!r} is not a file")
    _fmu_dir(args.fmus)
    _writable_dir(args.out, "--out")
    start = parse_assignments(args.set_values, "--start")
    requirements = load_requirements(args.requirements)      # before anything runs
    _ensure_fmus(args.fmus)
    rep = run_bench(args.controller, args.fmus, args.out,
                    [s.strip() for s in args.scenarios.split(",")],
                    requirements, start, args.step, args.realtime,
                    faults=not args.no_faults, mapping=args.map, interface=args.interface)
    for c in rep.checks:
        print(f"{c.verdict:<4}  {c.requirement} [{c.scenario}]: {c.value} ({c.limit})")
    print(f"{'PASS' if rep.passed else 'FAIL'}: wrote {args.out / 'report.md'} and "
          f"{args.out / 'report.html'}")
    return 0 if rep.passed else 1


def main(argv=None) -> int:
    """Run a command; return its exit code (0 ok, 1 a failed run, 2 a usage error).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: the process's).
    """
    args = build_parser().parse_args(argv)
    from .apps.workflow import run_design, run_figures
    try:
        if args.command in ("design", "figures", "demo", "build"):
            _writable_dir(args.out, "--out")          # before any work
        if args.command == "design":
            sets = run_design(args.out, _spec(args))
            print(f"wrote {args.out / 'gains.json'} ({', '.join(sets)}) and "
                  f"{args.out / 'design.md'}")
        elif args.command == "figures":
            for path in run_figures(args.out, args.gains):
                print(f"wrote {path}")
        elif args.command == "simulate":
            return _simulate(args)
        elif args.command == "sweep":
            return _sweep(args)
        elif args.command == "bench":
            return _bench(args)
        elif args.command == "build":
            from .fmu.build import build_all
            for path in build_all(args.out, args.gains, gateway=not args.no_gateway):
                print(f"wrote {Path(path).resolve()}")
        elif args.command == "demo":
            from .fmu.build import build_all
            from .run.progress import progress
            with progress(total=5, desc="demo", unit="job") as bar:
                bar.set_postfix_str("design")
                sets = run_design(args.out, _spec(args))
                bar.update()
                bar.set_postfix_str("FMUs")
                fmus = build_all(args.out / "fmus", args.out / "gains.json")
                bar.update()
                bar.set_postfix_str("figures")
                paths = run_figures(args.out, sets)
                bar.update()
                from .apps.demo import run_cosim_figures, write_summary
                bar.set_postfix_str("co-simulated Fig. 4")
                paths += run_cosim_figures(args.out, args.out / "fmus")
                bar.update()
                bar.set_postfix_str("summary")
                paths += write_summary(args.out, args.out / "fmus")
                bar.update()
            out = args.out.resolve()
            for path in [args.out / "gains.json", args.out / "design.md", *fmus, *paths]:
                print(f"wrote {Path(path).resolve()}")
            print(f"demo outputs are in {out}")
    except ValueError as exc:          # UsageError, ParameterError, BenchError: the input
        if not isinstance(exc, CosimError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except CosimError as exc:          # a run or a build that failed
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return 0
