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

    m = sub.add_parser("demo", help="the main job: design, FMUs, figures",
                       description="Design and certify the gains, build the four FMUs into "
                                   "DIR/fmus (as build_fmus.py does), and write the figures. "
                                   "The co-simulated scenarios come with the master.")
    m.add_argument("--out", type=Path, default=Path("demo-output"), metavar="DIR",
                   help="output folder (default ./demo-output)")
    _add_design_options(m)
    return p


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
        elif args.command == "demo":
            from tqdm import tqdm

            from .fmu_build import build_all
            with tqdm(total=3, desc="demo", unit="job") as bar:
                bar.set_postfix_str("design")
                sets = run_design(args.out, _spec(args))
                bar.update()
                bar.set_postfix_str("FMUs")
                fmus = build_all(args.out / "fmus", args.out / "gains.json")
                bar.update()
                bar.set_postfix_str("figures")
                paths = run_figures(args.out, sets)
                bar.update()
            print(f"wrote {args.out / 'gains.json'}, {args.out / 'design.md'}")
            for path in fmus + paths:
                print(f"wrote {path}")
    except CosimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
