"""The command line's parser: every command and option, with its help."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..apps.controllers import CONTROLLER_HELP
from ..apps.fmus import FMU_RULE
from ..core.ground import VC_CLASSES
from ..design.defaults import CONTROLLER_STEP
from ..run.scenarios import SCENARIOS
from .argtypes import NON_NEGATIVE, NON_NEGATIVE_INT, POSITIVE, POSITIVE_INT
from .design_options import add_design_options

__all__ = ["build_parser", "given_options", "POSITIVE", "NON_NEGATIVE", "POSITIVE_INT",
           "NON_NEGATIVE_INT"]

VC_CHOICES = tuple(VC_CLASSES)
INTERFACES = ("auto", "sensors", "modal")


def _readable_file(text: str) -> Path:
    path = Path(text).expanduser()
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not a file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text!r} cannot be read (permission denied)")
    return path.resolve()          # workers may run in another folder


def _add_scenario_options(p: argparse.ArgumentParser, seed_alias: bool = False) -> None:
    """The scenario options ``simulate`` and ``sweep`` share (same names, same defaults)."""
    g = p.add_argument_group("scenario")
    g.add_argument("--step", type=POSITIVE, default=CONTROLLER_STEP, metavar="H",
                   help=f"communication step [s] (default {CONTROLLER_STEP:g}, the "
                        "controller's design step; a step above the controller's certified "
                        "max_step is refused before the run)")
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
                        "is it over the excited axis's amplitude")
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
                        "(x_b ... omega_zb); read before the run")
    g.add_argument("--set", action="append", default=[], metavar="INST.VAR=VALUE",
                   dest="set_values",
                   help="start value of a parameter or input, INST one of plant, controller, "
                        "ground, e.g. plant.m=300 or controller.force_limit=200; repeatable. "
                        "Unknown names, wrong types and values the FMUs refuse are usage "
                        "errors, before the first step")


def _add_controller_options(p, positional: bool = False, many: bool = False) -> None:
    """``--controller NAME_OR_FMU [--map MAP.toml] [--interface ...]``: one way to name a
    controller in simulate, sweep and bench."""
    g = p.add_argument_group("controller")
    what = "comma-separated controllers, each combined with every parameter point: " \
        if many else ""
    g.add_argument("--controller", default=None if positional else "noninteracting",
                   metavar="NAME_OR_FMU",
                   help=what + CONTROLLER_HELP + (" (default noninteracting)"
                                                  if not positional else ""))
    g.add_argument("--map", type=Path, default=None, metavar="TOML",
                   help="for a controller FMU: mapping of its own variable names and units "
                        "to the interface: [signals] d_x1 = { name = \"pos1_mm\", "
                        "scale = 1000.0 } (`cosim bench --print-interface --template`)")
    g.add_argument("--interface", choices=INTERFACES, default="auto",
                   help="for a controller FMU: sensors (sensors in, actuator forces out) or "
                        "modal (pose and rate in, generalised forces out, mapped by R+ and "
                        "Ba+); auto detects it from its variables (default)")


def _add_fmus(p, what: str = "the project's FMUs") -> None:
    p.add_argument("--fmus", type=Path, default=None, metavar="DIR",
                   help=f"folder of {what}. By default {FMU_RULE}")


def _simulate_parser(sub) -> None:
    s = sub.add_parser("simulate", help="co-simulate a scenario with the FMUs",
                       description="Co-simulate SCENARIO with fmpy at a fixed step: the "
                                   "ground source, the plant and a controller FMU (the "
                                   "project's or your own), Gauss-Seidel in the order of "
                                   "their declared dependencies. Writes a CSV with 'time' "
                                   "and 'instance.variable' columns. Exit code 0, 1 for a "
                                   "run that failed or diverged (its rows up to there are "
                                   "written), 2 for a usage error (found before the first "
                                   "step).")
    s.add_argument("scenario", choices=tuple(SCENARIOS),
                   help="; ".join(f"{k}: {v}" for k, v in SCENARIOS.items()))
    _add_controller_options(s)
    _add_scenario_options(s, seed_alias=True)
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="master algorithm; no FMU output of the project depends on an "
                        "input, so both give the same trajectory (default gauss-seidel)")
    s.add_argument("--delay", type=NON_NEGATIVE_INT, default=0, metavar="N",
                   help="communication delay [steps] of the controller's inputs (sensors, "
                        "ground, references), on top of its own step of computation delay, "
                        "as a bus or a slow host adds; the gains' certified delay_margin_steps "
                        "says how much keeps the loop stable (default 0)")
    s.add_argument("--output-interval", type=POSITIVE, default=None, metavar="DT",
                   help="record every DT seconds, a multiple of --step (default: every step)")
    _add_fmus(s)
    s.add_argument("--out", type=Path, default=Path("results.csv"), metavar="FILE",
                   help="results file, CSV or Parquet (.parquet, .pq), streamed as the run "
                        "goes and renamed into place when it ends; a failed or diverged "
                        "run's rows go to <stem>.partial<suffix>; missing folders are "
                        "created (default results.csv)")
    s.add_argument("--metrics", type=Path, default=None, metavar="JSON",
                   help="also write the run's metrics (the columns of a sweep row, units and "
                        "meaning in docs/sweeps.md) and the start values the FMUs used")
    s.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="also plot the top-plate pose against time")
    s.add_argument("--ssp", type=Path, default=None, metavar="SSP",
                   help="also export the system as SSP 1.0 (SystemStructure.ssd and the "
                        "FMUs), for fmpy.ssp, libcosim and other SSP importers")


def _sweep_parser(sub) -> None:
    w = sub.add_parser(
        "sweep", help="batch co-simulation: grids, random draws, gain sets",
        description="Run many co-simulations of one scenario with varied parameters, on a "
                    "dask LocalCluster (one worker process per core) or an existing "
                    "scheduler. Writes DIR/runs.csv (streamed as runs finish), "
                    "DIR/runs.parquet (with each column's unit and meaning in its metadata; "
                    "the columns table is in docs/sweeps.md), DIR/summary.csv and "
                    "DIR/summary.md (min, median, max and worst run per metric) and "
                    "DIR/spread.png. The exit code is 0 when every run succeeded, 1 when "
                    "any failed (they are in the table), 2 for a usage error (before any "
                    "run), 130 when interrupted (--resume finishes it).")
    w.add_argument("--scenario", default="paper-steps", choices=tuple(SCENARIOS),
                   help="scenario of every run (default paper-steps)")
    _add_controller_options(w, many=True)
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
                        "offset up to 3 cm, noninteracting against ITS, with a plot; "
                        "--sample, --vary and --controller given as well replace the study's "
                        "own for the names they give")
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
                   help="finish the sweep in --out: its definition is read from "
                        "DIR/sweep.json (options given as well must agree with it) and the "
                        "runs already in DIR/runs.csv are skipped")
    w.add_argument("--rerun", nargs=2, metavar=("DIR", "ROW"), default=None,
                   help="run row ROW (its run_id) of the sweep in DIR again, in this "
                        "process, write its trajectory to DIR/rerun_ROW.csv and compare its "
                        "metrics with the stored row, bit for bit (exit 1 if they differ)")
    w.add_argument("--trajectories", action="store_true",
                   help="also write every run's full result to DIR/trajectories/")
    w.add_argument("--no-plot", action="store_true",
                   help="skip DIR/spread.png (and robustness.png): no matplotlib is loaded")
    _add_fmus(w, "the project's FMUs, the same for every run")
    w.add_argument("--out", type=Path, default=Path("sweep"), metavar="DIR",
                   help="output folder (default ./sweep)")


def _bench_parser(sub) -> None:
    b = sub.add_parser(
        "bench", help="controller-in-the-loop bench of a controller FMU",
        description="Check a controller FMU's interface against the project's interface "
                    "(reporting what is missing or mistyped, with units, before anything "
                    "runs), run it in closed loop with our plant and ground source through "
                    "the standard scenarios, and write DIR/report.md and DIR/report.html "
                    "with pass, fail or n/a per requirement, the pictures, and one "
                    "trajectory file per run in DIR/trajectories. Exit code 0 when every "
                    "applicable requirement passes, 1 when one fails or none could be "
                    "judged, 2 when the interface does not fit. docs/bench.md describes "
                    "every requirement.")
    b.add_argument("controller_fmu", type=str, metavar="CONTROLLER.fmu", nargs="?",
                   help="the controller under test: an FMU, or one of the project's "
                        "controllers by name (the same as --controller)")
    b.add_argument("--print-interface", action="store_true",
                   help="print the interface (signals, units, signs, positions, variants, "
                        "mapping files, the nominal M, K, D, Ba, R) and exit; with "
                        "--template, write a mapping file to fill in instead")
    b.add_argument("--template", type=Path, default=None, metavar="TOML",
                   help="with --print-interface: write a mapping template there for the "
                        "variant of --interface (or CONTROLLER.fmu's; names taken from "
                        "CONTROLLER.fmu where they match)")
    _add_controller_options(b, positional=True)
    b.add_argument("--scenarios", default="paper-steps,positioning,sine,transmissibility,vc",
                   help="comma-separated subset of paper-steps, positioning, sine, "
                        "transmissibility, vc (default: all)")
    b.add_argument("--requirements", type=Path, default=None, metavar="TOML",
                   help="thresholds and settings overriding the defaults; tables "
                        "[stability], [attenuation], [cross_axis], [settling], [force], "
                        "[vc], [transmissibility], [realtime], [noise] (docs/bench.md)")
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
    b.add_argument("--no-noise", action="store_true",
                   help="no sensor noise in the controlled runs (default: white noise at "
                        "the [noise] densities, 0.1 nm/sqrt(Hz) and 2 nm/s/sqrt(Hz))")
    b.add_argument("--realtime", action="store_true",
                   help="pace the controlled runs to the wall clock and judge the deadline "
                        "misses against [realtime] (for a controller on hardware or in "
                        "another process); without it the report gives the controller's "
                        "compute time per step as information")
    _add_fmus(b, "our plant and ground FMUs (and of the project's controllers)")
    b.add_argument("--out", type=Path, default=Path("bench"), metavar="DIR",
                   help="report folder (default ./bench)")


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: every command and option, with its help."""
    p = argparse.ArgumentParser(
        prog="python -m cosim",
        description="6-DoF active vibration isolation table: noninteracting control by "
                    "LMI, as FMI co-simulation components.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("design", help="design and certify the gain sets",
                       description="Design the noninteracting set on the sampled loop at the "
                                   "controller step and the ITS by its LMI, certify them and "
                                   "the paper's printed gains, and write DIR/gains.json, "
                                   "DIR/design.md (certificates and trade-off at the step) "
                                   "and the rate-and-latency trade-off DIR/tradeoff.md, "
                                   "DIR/tradeoff.csv and DIR/tradeoff.png (docs/design.md).")
    d.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder (created if missing)")
    add_design_options(d)

    f = sub.add_parser("figures", help="write Fig. 3, 4 and 5 as PNG",
                       description="Write the paper's Fig. 3 (transmissibility), Fig. 5 "
                                   "(positioning) and a Fig. 4-style ground-step response "
                                   "of the continuous closed loop, as PNG files in DIR.")
    f.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder (created if missing)")
    f.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="gains.json to plot; by default the design is run first into DIR")

    _simulate_parser(sub)
    _sweep_parser(sub)
    _bench_parser(sub)

    k = sub.add_parser("build", help="build the four FMUs (as build_fmus.py)",
                       description="Build AvisPlant.fmu, GroundVibration.fmu, "
                                   "NoninteractingController.fmu (noninteracting gains, "
                                   "ground feedforward on) and ItsController.fmu (ITS gains, "
                                   "feedforward off) with pythonfmu, and validate each with "
                                   "fmpy. Works from a checkout and from an installed wheel.")
    k.add_argument("--out", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="output folder (default build/fmus)")
    k.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="gains.json from 'python -m cosim design', checked before anything "
                        "is built; by default the design is run first (said on the console) "
                        "and its gains.json written into DIR")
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
    add_design_options(m)
    return p


def given_options(argv, command: str) -> set[str]:
    """The destinations of the options ``argv`` gives explicitly to ``command`` (not the
    defaults): what a resumed sweep compares with its stored definition.

    Parameters
    ----------
    argv : list of str
        The arguments.
    command : str
        The command.
    """
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    for action in sub.choices[command]._actions:
        action.default = argparse.SUPPRESS
        action.required = False
    return set(vars(p.parse_args(argv))) - {"command"}
