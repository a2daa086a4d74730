"""Command line: ``python -m cosim design|figures|demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["main", "build_parser"]


def _add_design_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("LMI design")
    g.add_argument("--alpha", type=float, default=15.0,
                   help="pole region: minimum decay rate, Re s <= -alpha [rad/s] (default 15)")
    g.add_argument("--omega-max", type=float, default=800.0,
                   help="pole region: disc radius, |s| <= omega_max [rad/s] (default 800)")
    g.add_argument("--zeta-min", type=float, default=0.7,
                   help="pole region: minimum damping ratio of every pole (default 0.7)")
    g.add_argument("--effort-weight", type=float, default=0.01,
                   help="rho, weight on the actuator effort diag(K)^-1 U in the L2-gain "
                        "objective (default 0.01)")
    g.add_argument("--solver", choices=("CLARABEL", "SCS"), default="CLARABEL",
                   help="SDP solver used through cvxpy (default CLARABEL)")
    g.add_argument("--controller-step", type=float, default=1e-3,
                   help="controller sample time [s] at which the sampled-data loop must "
                        "be stable (default 1e-3)")


def _spec(args):
    from .design import DesignSpec
    from .lmi import PoleRegion, SolverOptions
    return DesignSpec(PoleRegion(args.alpha, args.omega_max, args.zeta_min),
                      args.effort_weight, SolverOptions(solver=args.solver),
                      args.controller_step)


def build_parser() -> argparse.ArgumentParser:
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
    s.add_argument("scenario", choices=("paper-steps", "positioning", "sine", "vc", "table"),
                   help="paper-steps: Fig. 4 ground steps; positioning: reference steps of "
                        "0.01 m / 0.01 rad at t = 1..6 s; sine: ground sine (--freq, --axis, "
                        "--amplitude); vc: floor vibration (--vc-class); table: recorded "
                        "motion (--file)")
    s.add_argument("--controller", default="noninteracting",
                   choices=("noninteracting", "its", "paper-noninteracting", "paper-its",
                            "none"),
                   help="controller FMU and gain set; 'none' runs plant and source only "
                        "(default noninteracting)")
    s.add_argument("--step", type=float, default=1e-3, metavar="H",
                   help="communication step [s] (default 1e-3)")
    s.add_argument("--stop", type=float, default=None, metavar="T",
                   help="stop time [s] (default: 7 for the step scenarios, 3 for sine, "
                        "10 for vc and table)")
    s.add_argument("--rise-time", type=float, default=0.0, metavar="S",
                   help="paper-steps: raised-cosine rise time of the ground steps [s] "
                        "(default 0, ideal steps)")
    s.add_argument("--freq", type=float, default=5.0, metavar="HZ",
                   help="sine: frequency [Hz] (default 5)")
    s.add_argument("--amplitude", type=float, default=1e-4, metavar="A",
                   help="sine: amplitude [m or rad] (default 1e-4)")
    s.add_argument("--axis", default="z", choices=("x", "y", "z", "phi_x", "phi_y", "phi_z"),
                   help="sine: ground axis (default z)")
    s.add_argument("--vc-class", default="VC-A",
                   help="vc: floor class VC-A .. VC-G or ISO-OR (default VC-A)")
    s.add_argument("--seed", type=int, default=0, help="vc: random seed (default 0)")
    s.add_argument("--file", default=None, metavar="CSV",
                   help="table: CSV with 'time' and any of the twelve ground columns")
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="master algorithm; jacobi adds one step of delay (default "
                        "gauss-seidel)")
    s.add_argument("--output-interval", type=float, default=None, metavar="DT",
                   help="record every DT seconds, a multiple of --step (default: every step)")
    s.add_argument("--fmus", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="folder of the FMUs; built there (design included) if missing "
                        "(default build/fmus)")
    s.add_argument("--out", type=Path, default=Path("results.csv"), metavar="CSV",
                   help="results file (default results.csv)")
    s.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="also plot the top-plate pose against time")
    s.add_argument("--ssp", type=Path, default=None, metavar="SSP",
                   help="also export the system as SSP 1.0 (SystemStructure.ssd and the "
                        "FMUs), for fmpy.ssp, libcosim and other SSP importers")

    m = sub.add_parser("demo", help="the main job: design, FMUs, figures",
                       description="Design and certify the gains, build the four FMUs into "
                                   "DIR/fmus (as build_fmus.py does), and write the figures. "
                                   "The co-simulated scenarios come with the master.")
    m.add_argument("--out", type=Path, default=Path("demo-output"), metavar="DIR",
                   help="output folder (default ./demo-output)")
    _add_design_options(m)
    return p


def _simulate(args) -> int:
    from .fmu_build import build_all
    from .master import MasterError, simulate
    from .scenarios import scenario

    fmus = args.fmus
    needed = ["AvisPlant.fmu", "GroundVibration.fmu", "NoninteractingController.fmu",
              "ItsController.fmu"]
    if not all((fmus / n).exists() for n in needed):
        print(f"building the FMUs into {fmus} (design included) ...", file=sys.stderr)
        build_all(fmus)
    spec = scenario(args.scenario, fmus, args.controller, step=args.step, stop=args.stop,
                    rise_time=args.rise_time, freq=args.freq, amplitude=args.amplitude,
                    axis=args.axis, vc_class=args.vc_class, file=args.file, seed=args.seed,
                    output_interval=args.output_interval)
    spec.algorithm = args.algorithm
    if args.ssp is not None:
        from .ssp import export_ssp
        print(f"wrote {export_ssp(spec, args.ssp)}")
    try:
        res = simulate(spec, progress=True)
    except MasterError as exc:
        if exc.result is not None and len(exc.result.data):
            exc.result.to_csv(args.out)
            print(f"wrote the {len(exc.result.data)} rows before the failure to {args.out}",
                  file=sys.stderr)
        raise
    res.to_csv(args.out)
    print(f"wrote {args.out} ({len(res.data)} rows, {len(res.columns) - 1} variables)")
    if args.plot is not None:
        from .plotting import time_response
        time_response(res, args.plot, f"{args.scenario}, controller {args.controller}, "
                                      f"h = {args.step:g} s")
        print(f"wrote {args.plot}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .errors import CosimError
    from .workflow import run_design, run_figures
    try:
        if args.command == "design":
            sets = run_design(args.out, _spec(args))
            print(f"wrote {args.out / 'gains.json'} ({', '.join(sets)}) and "
                  f"{args.out / 'design.md'}")
        elif args.command == "figures":
            for path in run_figures(args.out, args.gains):
                print(f"wrote {path}")
        elif args.command == "simulate":
            return _simulate(args)
        elif args.command == "demo":
            from tqdm import tqdm

            from .fmu_build import build_all
            with tqdm(total=5, desc="demo", unit="job") as bar:
                bar.set_postfix_str("design")
                sets = run_design(args.out, _spec(args))
                bar.update()
                bar.set_postfix_str("FMUs")
                fmus = build_all(args.out / "fmus", args.out / "gains.json")
                bar.update()
                bar.set_postfix_str("figures")
                paths = run_figures(args.out, sets)
                bar.update()
                from .cosim_demo import run_cosim_figures, write_summary
                bar.set_postfix_str("co-simulated Fig. 4")
                paths += run_cosim_figures(args.out, args.out / "fmus")
                bar.update()
                bar.set_postfix_str("summary")
                paths += write_summary(args.out, args.out / "fmus")
                bar.update()
            print(f"wrote {args.out / 'gains.json'}, {args.out / 'design.md'}")
            for path in fmus + paths:
                print(f"wrote {path}")
    except CosimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
