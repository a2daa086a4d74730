"""The sweep job: a sweep from its options or from sweep.json, checked before any run."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from ..run.scenarios import CONTROLLERS
from ..run.start_values import out_of_range, parse_assignments
from .controllers import resolve_controller
from .fmus import ensure_fmus
from .paths import UsageError, writable_dir
from .sweep_run import run_sweep, run_system
from .sweep_spec import (
    SweepSpec,
    definition,
    expand_runs,
    from_definition,
    parse_sample,
    parse_vary,
    robustness_study,
)

__all__ = ["sweep_job", "sweep_from_options", "rerun_row", "preflight", "SCENARIO_OPTIONS"]

#: Scenario options (``options`` keys) and the scenario keyword each sets.
SCENARIO_OPTIONS = {"step": "step", "stop": "stop", "rise_time": "rise_time", "freq": "freq",
                    "amplitude": "amplitude", "axis": "axis", "vc_class": "vc_class",
                    "vc_seed": "seed", "file": "file"}
#: Definition options and the sweep.json field each sets.
_FIELDS = {"scenario": "scenario", "controller": "controllers", "map": "mapping",
           "interface": "interface", "vary": "vary", "sample": "sample",
           "set_values": "start", "runs": "runs", "seed": "seed", "study": "study"}


def _label(text: str) -> str:
    """A controller as the table names it: its name, or its FMU's absolute path."""
    text = text.strip()
    path = Path(text).expanduser()
    if text in CONTROLLERS or (path.suffix.lower() != ".fmu" and not path.is_file()):
        return text                  # a name (an unknown one is refused with its choices)
    return str(path.resolve())


def sweep_from_options(o: dict, given: set, say=print) -> SweepSpec:
    """The :class:`SweepSpec` the command line's options define. With ``study``, the
    study's definition, merged with the ``--sample``, ``--vary``, ``--controller``
    and scenario options given explicitly (``given``); a study refuses another scenario.

    Parameters
    ----------
    o : dict
        The options (``scenario``, ``controller``, ``vary``, ``sample``, ...).
    given : set of str
        The options given explicitly.
    say : callable
        Where a note on a merge goes.
    """
    kw = {SCENARIO_OPTIONS[k]: o[k] for k in SCENARIO_OPTIONS}
    controllers = [_label(c) for c in str(o["controller"]).split(",") if c.strip()]
    mapping = None if o.get("map") is None else str(Path(o["map"]).resolve())
    start = parse_assignments(o.get("set_values"), "--set")
    if o.get("study") != "robustness":
        return SweepSpec(o["scenario"], controllers, vary=parse_vary(o.get("vary")),
                         sample=parse_sample(o.get("sample")), runs=o["runs"],
                         seed=o["seed"], scenario_kwargs=kw, start=start, mapping=mapping,
                         interface=o["interface"])
    sweep = robustness_study(runs=o["runs"], seed=o["seed"])
    if "scenario" in given and o["scenario"] != sweep.scenario:
        raise UsageError(f"--study robustness runs {sweep.scenario}; --scenario "
                         f"{o['scenario']} cannot be merged into it (drop one)")
    sweep.scenario_kwargs.update({"step": kw["step"]})
    sweep.scenario_kwargs.update({SCENARIO_OPTIONS[k]: o[k] for k in SCENARIO_OPTIONS
                                  if k in given})
    for name, dist in parse_sample(o.get("sample")).items():
        if name in sweep.sample:
            say(f"--study robustness: {name} drawn {dist[0]}:{dist[1]:g}:{dist[2]:g} as "
                f"--sample asks (the study's own: {sweep.sample[name][0]}:"
                f"{sweep.sample[name][1]:g}:{sweep.sample[name][2]:g})")
        sweep.sample[name] = dist
    sweep.vary = parse_vary(o.get("vary"))
    if "controller" in given:
        sweep.controllers = controllers
    sweep.start, sweep.mapping, sweep.interface = start, mapping, o["interface"]
    sweep.__post_init__()
    return sweep


def _check_given(stored: dict, o: dict, given: set) -> None:
    """Options given with ``--resume`` must agree with the stored definition."""
    touched = sorted(k for k in given if k in _FIELDS or k in SCENARIO_OPTIONS)
    if not touched:
        return
    new = definition(sweep_from_options(o, given, say=lambda _: None))
    diff = []
    for k in touched:
        if k in _FIELDS:
            f = _FIELDS[k]
            if stored.get(f) != new.get(f):
                diff.append(f"{f}: {stored.get(f)!r} there, {new.get(f)!r} here")
        else:
            key = SCENARIO_OPTIONS[k]
            there = stored.get("scenario_kwargs", {}).get(key)
            here = new["scenario_kwargs"].get(key)
            if there != here:
                diff.append(f"{key}: {there!r} there, {here!r} here")
    if diff:
        raise UsageError("--resume: the options given differ from the sweep in sweep.json ("
                         + "; ".join(diff) + "); drop them to resume it as it was, or use "
                         "another --out")


def preflight(sweep: SweepSpec, folder, controllers: dict) -> None:
    """Everything known before the first run, refused as a usage error: the scenario,
    every start value's name and type (and a declared min/max), the step against each
    controller's max_step, and the start values every run shares, which the FMUs
    themselves check at initialisation.

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    folder : str or Path
        Folder of the project's FMUs.
    controllers : dict
        Controllers by label, resolved.
    """
    from ..run.fmi import FmuInstance, fmi2Discard
    from ..run.master import Master
    from .simulate import check_step

    runs = expand_runs(sweep)
    firsts = {}
    for run in runs:
        firsts.setdefault(run.controller, run)
    for run in firsts.values():
        master = Master(run_system(sweep, run, folder, controllers))
        check_step(master.spec, master.mds, master.start_values)
        problems = []
        for r in runs:
            for name, value in r.params:
                inst, _, var = name.partition(".")
                v = next((x for x in master.mds[inst].modelVariables if x.name == var), None)
                why = None if v is None else out_of_range(v, value)
                if why is not None:
                    problems.append(f"run {r.run_id}: {name} = {value!r}: {why}")
        if problems:
            raise UsageError("start values refused: " + "; ".join(problems[:5])
                             + (f"; and {len(problems) - 5} more" if len(problems) > 5 else ""))
        shared = Master(run_system(sweep, type(run)(run.run_id, run.controller, ()), folder,
                                   controllers))
        for ispec in shared.spec.instances:     # the shared values, as the FMUs take them
            inst = FmuInstance(Path(ispec.fmu), ispec.name, shared.start_values[ispec.name],
                               shared.spec.start)
            try:
                inst.initialize()
            except Exception as exc:   # noqa: BLE001 - the FMU's refusal, with its words
                said = inst.messages(min_status=fmi2Discard)
                raise UsageError(f"instance {ispec.name!r} refused the sweep's shared start "
                                 f"values before any run: {said[-1] if said else exc}"
                                 ) from None
            finally:
                inst.close()


def sweep_job(options: dict, given: set, out, resume: bool = False, fmus=None,
              scheduler: str | None = None, workers: int | None = None, chunk: int = 4,
              trajectories: bool = False, plot: bool = True, say=print):
    """The ``sweep`` command: define (or, with ``resume``, read ``out/sweep.json``),
    check, run, and write the tables, the summary and the figures.
    Returns ``(rows, n_failed)``.

    Parameters
    ----------
    options : dict
        The definition's options, as :func:`sweep_from_options` reads them.
    given : set of str
        The options given explicitly (on resume they must agree with sweep.json).
    out : str or Path
        The sweep's folder.
    resume : bool
        Finish the sweep in ``out``.
    fmus : str or Path, optional
        Folder of the project's FMUs (default: the one sweep.json names, else the search).
    scheduler : str, optional
        ``serial``, a dask scheduler's address, or ``None`` for a LocalCluster.
    workers : int, optional
        LocalCluster workers.
    chunk : int
        Runs per task.
    trajectories : bool
        Also write every run's result.
    plot : bool
        Draw spread.png (and robustness.png for the study).
    say : callable
        Where the lines naming the files go.
    """
    out = writable_dir(out, "--out")
    if scheduler not in (None, "serial") and not re.fullmatch(
            r"(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+(:\d+)?/?|[A-Za-z0-9.\-]+:\d+", scheduler):
        raise UsageError(f"--scheduler {scheduler!r} is not a dask scheduler address; "
                         "expected tcp://host:port (or 'serial')")
    stored = out / "sweep.json"
    if resume and stored.exists():
        doc = json.loads(stored.read_text())
        _check_given(doc, options, given)
        sweep = from_definition(doc)
        if fmus is None and doc.get("fmus"):
            fmus = doc["fmus"]
    elif resume and not (out / "runs.csv").exists() and \
            not given & (set(_FIELDS) | set(SCENARIO_OPTIONS)):
        raise UsageError(f"--resume: {out} holds no sweep (no sweep.json) to resume; run the "
                         "sweep without --resume to start it")
    else:
        sweep = sweep_from_options(options, given, say)
    if sweep.scenario == "table" and not sweep.scenario_kwargs.get("file"):
        raise UsageError("--scenario table needs --file motion.csv")
    controllers = {c: resolve_controller(c, sweep.mapping, sweep.interface)
                   for c in dict.fromkeys(sweep.controllers)}
    foreign = [getattr(c, "fmu", None) for c in controllers.values() if hasattr(c, "fmu")]
    folder = ensure_fmus(fmus, foreign[0] if foreign else None)
    preflight(sweep, folder, controllers)
    rows, failed = run_sweep(sweep, folder, out, scheduler=scheduler, workers=workers,
                             chunk_size=chunk, resume=resume, trajectories=trajectories,
                             controllers=controllers, plot=plot)
    say(f"wrote {out / 'runs.csv'}, {out / 'runs.parquet'} and {out / 'summary.md'}: "
        f"{len(rows)} runs, {failed} failed")
    if plot:
        say(f"wrote {out / 'spread.png'}")
    if plot and sweep.study == "robustness":
        from .plotting.runs import robustness_figure
        say(f"wrote {robustness_figure(rows, out / 'robustness.png')}")
    return rows, failed


def rerun_row(folder, row, fmus=None, say=print) -> bool:
    """Run row ``row`` (its ``run_id``) of the sweep in ``folder`` again, in this
    process, with the FMUs it used; write its trajectory to ``rerun_<row>.csv`` and
    compare its parameters and metrics with the stored row, bit for bit. Returns
    whether they are identical.

    Parameters
    ----------
    folder : str or Path
        The sweep's folder (sweep.json, runs.csv).
    row : int or str
        The run id.
    fmus : str or Path, optional
        Folder of the FMUs (default: the one sweep.json names).
    say : callable
        Where the verdict goes.
    """
    from ..run.master import simulate
    from .columns import row_metrics
    from .simulate import write_result
    from .sweep_output import read_done

    folder = Path(folder)
    if not (folder / "sweep.json").is_file():
        raise UsageError(f"--rerun {str(folder)!r}: no sweep.json there")
    doc = json.loads((folder / "sweep.json").read_text())
    sweep = from_definition(doc)
    runs = expand_runs(sweep)
    try:
        run = runs[int(row)]
    except (ValueError, IndexError):
        raise UsageError(f"--rerun {str(folder)!r} {row!r}: expected a run id 0..{len(runs) - 1}"
                         ) from None
    stored = next((r for r in read_done(folder / "runs.csv").values()
                   if int(r["run_id"]) == run.run_id), None)
    controllers = {run.controller: resolve_controller(run.controller, sweep.mapping,
                                                      sweep.interface)}
    fmu_dir = Path(fmus or doc.get("fmus") or ensure_fmus(None))
    spec = run_system(sweep, run, fmu_dir, controllers)
    res = simulate(spec)
    path = write_result(res, folder / f"rerun_{run.run_id:05d}.csv")
    got = {n: res.start_values.get(n, v) for n, v in run.params}
    got.update(row_metrics(res, spec.metrics))
    if stored is None:
        say(f"wrote {path}; run {run.run_id} has no finished row in runs.csv to compare with")
        return False
    diff = [f"{k}: {stored.get(k)!r} stored, {str(v)!r} now" for k, v in got.items()
            if str(v) != stored.get(k)]
    if diff:
        print(f"run {run.run_id} differs from its row: " + "; ".join(diff), file=sys.stderr)
        return False
    say(f"run {run.run_id} again: its {len(got)} parameters and metrics equal its row bit for "
        f"bit; wrote its trajectory to {path}")
    return True
