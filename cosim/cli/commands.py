"""The commands: each turns its parsed options into one job of :mod:`cosim.apps`."""

from __future__ import annotations

import sys
from pathlib import Path

from ..apps.paths import UsageError, writable_dir

__all__ = ["design", "figures", "build", "demo", "simulate", "sweep", "bench"]


def _spec(args):
    from ..design.lmi import PoleRegion, SolverOptions
    from ..design.synthesis import DesignSpec
    return DesignSpec(PoleRegion(args.alpha, args.omega_max, args.zeta_min),
                      args.effort_weight, SolverOptions(),
                      args.controller_step, effort_corner_hz=args.effort_corner,
                      delay_steps=args.delay_steps, effort_limit=args.effort_limit,
                      max_step_target=args.max_step_target,
                      reference_step=args.reference_step,
                      reference_force_limit=args.reference_force_limit,
                      reference_settling_time=args.reference_settling_time)


def _wrote(paths) -> None:
    for path in paths:
        print(f"wrote {Path(path).resolve()}")


def design(args, argv) -> int:
    from ..apps.workflow import run_design
    writable_dir(args.out, "--out")
    sets = run_design(args.out, _spec(args))
    print(f"wrote {(args.out / 'gains.json').resolve()} ({', '.join(sets)})")
    _wrote(args.out / name for name in ("design.md", "tradeoff.md", "tradeoff.csv",
                                        "tradeoff.png"))
    return 0


def figures(args, argv) -> int:
    from ..apps.workflow import run_figures
    writable_dir(args.out, "--out")
    for path in run_figures(args.out, args.gains):
        print(f"wrote {path}")
    return 0


def build(args, argv) -> int:
    from ..apps.fmus import build_fmus
    writable_dir(args.out, "--out")
    _wrote(build_fmus(args.out, args.gains, gateway=not args.no_gateway))
    return 0


def demo(args, argv) -> int:
    from ..apps.demo import run_demo
    writable_dir(args.out, "--out")
    _wrote(run_demo(args.out, _spec(args)))
    print(f"demo outputs are in {args.out.resolve()}")
    return 0


def _scenario_options(args) -> dict:
    """Keyword arguments of :func:`cosim.run.scenarios.scenario` from the scenario options."""
    return {"step": args.step, "stop": args.stop, "rise_time": args.rise_time,
            "freq": args.freq, "amplitude": args.amplitude, "axis": args.axis,
            "vc_class": args.vc_class, "seed": args.vc_seed,
            "file": None if args.file is None else str(args.file)}


def simulate(args, argv) -> int:
    from ..apps.paths import fmu_folder_arg
    from ..apps.simulate import run_scenario
    fmu_folder_arg(args.fmus)
    outcome = run_scenario(args.scenario, args.controller, out=args.out, fmus=args.fmus,
                           start=args.set_values, mapping=args.map, interface=args.interface,
                           algorithm=args.algorithm, delay=args.delay, metrics=args.metrics,
                           plot=args.plot, ssp=args.ssp, progress=True,
                           output_interval=args.output_interval, **_scenario_options(args))
    if not outcome.ok:
        print(f"error: {outcome.message}", file=sys.stderr)
        return 1
    return 0


def sweep(args, argv) -> int:
    from ..apps.paths import fmu_folder_arg
    from ..apps.sweep_job import rerun_row, sweep_job
    from .parser import given_options
    fmu_folder_arg(args.fmus)
    if args.rerun is not None:
        folder, row = args.rerun
        same = rerun_row(Path(folder), row, fmus=args.fmus)
        return 0 if same else 1
    options = {k: getattr(args, k) for k in (
        "scenario", "controller", "map", "interface", "vary", "sample", "set_values", "runs",
        "seed", "study", "step", "stop", "rise_time", "freq", "amplitude", "axis", "vc_class",
        "vc_seed")}
    options["file"] = None if args.file is None else str(args.file)
    rows, failed = sweep_job(options, given_options(argv, "sweep"), args.out,
                             resume=args.resume, fmus=args.fmus, scheduler=args.scheduler,
                             workers=args.workers, chunk=args.chunk,
                             trajectories=args.trajectories, plot=not args.no_plot)
    return 1 if failed else 0


def bench(args, argv) -> int:
    if args.print_interface:
        from ..apps.bench_text import interface_text, mapping_template
        if args.template is None:
            print(interface_text())
            return 0
        from ..apps.paths import writable_file
        writable_file(args.template, "--template")
        md = None
        fmu = args.controller_fmu or args.controller
        if fmu is not None:
            from fmpy import read_model_description
            md = read_model_description(str(fmu))
        args.template.write_text(mapping_template(md, args.interface))
        print(f"wrote {args.template}")
        return 0
    from ..apps.bench import SCENARIOS, load_requirements, run_bench
    from ..apps.controllers import bench_controller, resolve_controller
    from ..apps.fmus import ensure_fmus
    from ..apps.paths import fmu_folder_arg
    from ..run.start_values import parse_assignments

    named = [c for c in (args.controller_fmu, args.controller) if c is not None]
    if not named:
        raise UsageError("bench needs CONTROLLER.fmu or --controller NAME_OR_FMU (or "
                         "--print-interface)")
    if len(named) == 2 and named[0] != named[1]:
        raise UsageError(f"bench: CONTROLLER.fmu {named[0]!r} and --controller {named[1]!r} "
                         "name two controllers; give one")
    fmu_folder_arg(args.fmus)
    writable_dir(args.out, "--out")
    start = parse_assignments(args.set_values, "--start")
    requirements = load_requirements(args.requirements)      # before anything runs
    scenarios = [s.strip() for s in args.scenarios.split(",")]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise UsageError(f"--scenarios: unknown {unknown}; expected some of {list(SCENARIOS)}")
    ctrl = resolve_controller(named[0], args.map, args.interface)   # before any build
    fmus = ensure_fmus(args.fmus, getattr(ctrl, "fmu", None))
    fmu, gain_start = bench_controller(ctrl, fmus)
    rep = run_bench(fmu, fmus, args.out, scenarios, requirements, {**gain_start, **start},
                    args.step, args.realtime, faults=not args.no_faults, mapping=args.map,
                    interface=args.interface, noise=not args.no_noise)
    for c in rep.checks:
        print(f"{c.verdict:<4}  {c.requirement} [{c.scenario}]: {c.value} ({c.limit})")
    for note in rep.notes:
        print(f"note: {note}")
    if rep.compute is not None and not args.realtime:
        from ..apps.bench_timing import compute_text
        print(f"compute time: {compute_text(rep.compute)}")
    from ..apps.bench_report import summary_line
    print(f"{rep.verdict}: {summary_line(rep)} Wrote {args.out / 'report.md'}, "
          f"{args.out / 'report.html'} and {len(rep.outcomes)} trajectories in "
          f"{args.out / 'trajectories'} ({rep.wall_s:.0f} s)")
    return 0 if rep.verdict == "PASS" else 1
