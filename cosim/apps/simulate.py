"""The simulate job: one scenario run with a checked set-up, its files, and its outcome."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..run.scenarios import INSTANCES
from ..run.scenarios import scenario as _scenario
from ..run.start_values import group_by_instance, parse_assignments
from ..run.writers import atomic_write_text
from .controllers import ForeignController, controller_label, resolve_controller
from .fmus import ensure_fmus
from .paths import UsageError, writable_file

__all__ = ["scenario", "run_scenario", "Outcome", "write_result", "check_step",
           "start_dict", "refused_at_start", "MAX_RECORD_BYTES", "PLOT_FORMATS"]

#: Largest recording a run allocates [bytes]; above it, record less often.
MAX_RECORD_BYTES = 2 * 1024 ** 3
PLOT_FORMATS = {".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff",
                ".webp"}


def start_dict(start, option: str = "--set") -> dict:
    """Start values named ``instance.variable``, from a dict or from ``INST.VAR=VALUE``
    items (the command line's form).

    Parameters
    ----------
    start : dict or iterable of str, optional
        ``{"plant.m": 300}`` or ``["plant.m=300"]``.
    option : str
        The option, for messages.
    """
    if start is None:
        return {}
    if isinstance(start, dict):
        group_by_instance(start, INSTANCES)           # an unknown instance, named
        return dict(start)
    return parse_assignments(list(start), option)


def scenario(name: str, controller="noninteracting", *, fmus=None, start=None, mapping=None,
             interface: str = "auto", say=None, **options):
    """The :class:`~cosim.run.system.SystemSpec` of a scenario, as ``simulate`` builds it.

    The controller is one of the project's (``"its"``) or a controller FMU of one's
    own (``"My.fmu"``, with ``mapping`` and ``interface`` as ``--map`` and
    ``--interface``), checked first. The FMUs come from ``fmus`` or the command
    line's search (:data:`cosim.apps.fmus.FMU_RULE`), built when there are none.

    Parameters
    ----------
    name : str
        A scenario (:data:`cosim.run.scenarios.SCENARIOS`).
    controller : str or Path
        A controller name or FMU.
    fmus : str or Path, optional
        Folder of the project's FMUs.
    start : dict or list of str, optional
        Start values, ``{"plant.m": 300}`` or ``["plant.m=300"]``.
    mapping : str or Path or dict, optional
        The FMU's names and units (a mapping file).
    interface : str
        ``auto``, ``sensors`` or ``modal``.
    say : callable, optional
        Where the announcement of a build goes.
    **options
        Options of :func:`cosim.run.scenarios.scenario` (``step``, ``stop``, ...).
    """
    ctrl = resolve_controller(controller, mapping, interface)
    start = start_dict(start)
    folder = ensure_fmus(fmus, getattr(ctrl, "fmu", None),
                         **({} if say is None else {"say": say}))
    if isinstance(ctrl, ForeignController):
        ctrl = ctrl.custom(group_by_instance(start, INSTANCES)["plant"])
    return _scenario(name, folder, ctrl, start=start, **options)


def check_step(spec, mds: dict, start_values: dict) -> None:
    """Refuse a step above an instance's ``max_step`` parameter (the controller's
    certified step: its start value, or the FMU's), before anything runs.

    Parameters
    ----------
    spec : SystemSpec
        The system.
    mds : dict
        Model descriptions by instance name.
    start_values : dict
        Typed start values by instance name.
    """
    for inst in spec.instances:
        var = next((v for v in mds[inst.name].modelVariables
                    if v.name == "max_step" and v.type == "Real"), None)
        if var is None:
            continue
        limit = start_values.get(inst.name, {}).get("max_step", var.start)
        try:
            limit = float(limit)
        except (TypeError, ValueError):
            continue
        if limit > 0 and spec.step > limit * (1 + 1e-9):
            raise UsageError(f"--step {spec.step:g} s is above {inst.name}.max_step = "
                             f"{limit:.6g} s, the largest step its gains are certified for; "
                             f"take --step {limit:.6g} or less (or --set {inst.name}."
                             "max_step=0 to lift the limit at your own risk)")


def refused_at_start(exc) -> bool:
    """Whether a :class:`~cosim.run.system.MasterError` came before the first step:
    an FMU refused its start values or its set-up (a usage error, not a failed run).

    Parameters
    ----------
    exc : MasterError
        The error.
    """
    return exc.step in (0, None) and exc.function != "fmi2DoStep" and \
        (exc.result is None or len(exc.result.data) == 0)


def write_result(result, path) -> Path:
    """Write a run's rows to ``path`` (the one place results are written).

    Parameters
    ----------
    result : Result
        The rows.
    path : str or Path
        The file; its folder is created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return result.to_csv(path)


@dataclass
class Outcome:
    """What a run came to: ``status`` ``ok``, ``diverged`` or ``failed``, the result
    (``None`` when nothing ran), the files written, and a message for a bad end.

    Parameters
    ----------
    status : str
        ``ok``, ``diverged`` or ``failed``.
    result : Result, optional
        The rows (up to the failure).
    written : list of Path
        The files written.
    message : str
        What went wrong.
    metrics : dict, optional
        The run's metrics (with ``metrics=``).
    """

    status: str
    result: object = None
    written: list = field(default_factory=list)
    message: str = ""
    metrics: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _n_outputs(spec) -> int:
    from ..run.fmi import extracted
    return sum(1 for i in spec.instances for v in extracted(i.fmu)[0].modelVariables
               if v.causality == "output" and v.type == "Real")


def _check_outputs(out, plot, ssp, metrics):
    writable_file(out, "--out")
    if plot is not None:
        if Path(plot).suffix.lower() not in PLOT_FORMATS:
            raise UsageError(f"--plot {str(plot)!r}: unknown image format "
                             f"{Path(plot).suffix!r}; expected one of {sorted(PLOT_FORMATS)}")
        writable_file(plot, "--plot")
    for path, option in ((ssp, "--ssp"), (metrics, "--metrics")):
        if path is not None:
            writable_file(path, option)


def run_scenario(name: str, controller="noninteracting", *, out="results.csv", fmus=None,
                 start=None, mapping=None, interface: str = "auto",
                 algorithm: str = "gauss-seidel", delay: int = 0, metrics=None, plot=None,
                 ssp=None, progress: bool = False, say=print, **options) -> Outcome:
    """Run a scenario as ``simulate`` does, and write its files.

    Everything known before the first step is checked first and raised as
    :class:`~cosim.apps.paths.UsageError` (or another ``ValueError`` of cosim): the
    output paths, the controller and its interface, the FMU folder, the start values
    (names, types, the FMUs' own range checks at initialisation), the step against the
    controller's ``max_step``, the disk (and, with ``metrics`` or ``plot``, the memory)
    the recording needs. The rows stream to ``out`` through a temporary file renamed
    at the end; a run that diverges (pose beyond 1 m or rad, or non-finite) or fails
    leaves ``out`` as it was and keeps its rows up to there in
    ``<stem>.partial<suffix>``; the outcome says so. The outcome's ``result`` is the
    :class:`~cosim.run.results.Result` with ``metrics`` or ``plot``, else the
    :class:`~cosim.run.results.Written` file.

    Parameters
    ----------
    name : str
        The scenario.
    controller : str or Path
        A controller name or FMU (:func:`scenario`).
    out : str or Path
        The results file.
    fmus : str or Path, optional
        Folder of the project's FMUs.
    start : dict or list of str, optional
        Start values ``instance.variable``.
    mapping : str or Path, optional
        A mapping file for a controller FMU.
    interface : str
        ``auto``, ``sensors`` or ``modal``.
    algorithm : str
        ``gauss-seidel`` or ``jacobi``.
    delay : int
        Communication delay of the controller's inputs [steps].
    metrics : str or Path, optional
        Also write the metrics JSON.
    plot : str or Path, optional
        Also plot the pose.
    ssp : str or Path, optional
        Also export the system as SSP.
    progress : bool
        Show progress.
    say : callable
        Where the lines naming the files go.
    **options
        Scenario options (``step``, ``stop``, ``rise_time``, ...).
    """
    from ..run.master import DivergedError, Master, MasterError
    from ..run.metrics import DIVERGED
    from ..run.writers import estimated_bytes, free_bytes

    _check_outputs(out, plot, ssp, metrics)
    ctrl = resolve_controller(controller, mapping, interface)
    start = start_dict(start)
    if delay and ctrl == "none":
        raise UsageError("--delay needs a controller (--controller none has none)")
    spec = scenario(name, ctrl, fmus=fmus, start=start, **options)
    spec.algorithm = algorithm
    rows, cols = spec.n_steps // spec.output_every + 1, 1 + _n_outputs(spec)
    # the rows stream to the file; the metrics and the plot need them in memory as well
    keep = metrics is not None or plot is not None
    size, free = estimated_bytes(out, rows, cols), free_bytes(out)
    if (keep and rows * cols * 8 > MAX_RECORD_BYTES) or size > free:
        where = ("--metrics and --plot hold the run in memory" if size <= free else
                 f"{Path(out).resolve().parent} has {free / 1024 ** 3:.1f} GiB free")
        raise UsageError(f"--step {spec.step:g} to --stop {spec.stop:g} records {rows} rows of "
                         f"{cols} values ({max(size, rows * cols * 8) / 1024 ** 3:.1f} GiB); "
                         "record less often with --output-interval, or shorten --stop "
                         f"({where})")
    if delay:
        spec.delays = {"controller": delay}
    master = Master(spec)             # names, types and wiring checked here
    check_step(spec, master.mds, master.start_values)
    written = []
    if ssp is not None:
        from ..run.ssp import export_ssp
        written.append(export_ssp(spec, ssp))
        say(f"wrote {written[-1]}")
    for path in (out, metrics, plot):
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
    try:
        res = master.run(progress=progress, out=out, keep=keep, diverge=DIVERGED)
    except DivergedError as exc:
        kept = ""
        if exc.written is not None:
            written.append(exc.written.path)
            kept = f" Wrote the {exc.written.rows} rows up to it to {exc.written.path}"
        return Outcome("diverged", exc.result, written,
                       f"the run diverged: {exc.column} = {exc.value:.4g} at t = "
                       f"{exc.time:.6g} s (beyond {DIVERGED:g} m or rad); the loop is unstable "
                       f"at h = {spec.step:g} s{f' with --delay {delay}' if delay else ''}."
                       f"{kept}")
    except MasterError as exc:
        if refused_at_start(exc):
            raise UsageError(f"refused before the first step: {exc}") from None
        if exc.written is not None:
            written.append(exc.written.path)
            print(f"wrote the {exc.written.rows} rows before the failure to "
                  f"{exc.written.path}", file=sys.stderr)
        return Outcome("failed", exc.result, written, str(exc))
    written.append(Path(out))
    say(f"wrote {out} ({len(res)} rows, {len(res.columns) - 1} variables)")
    outcome = Outcome("ok", res, written)
    if metrics is not None:
        from .columns import json_safe, row_metrics
        outcome.metrics = row_metrics(res, spec.metrics)
        doc = {"scenario": name, "controller": controller_label(ctrl),
               "metrics": json_safe(outcome.metrics), "start_values": res.start_values,
               "metric_settings": spec.metrics}
        written.append(atomic_write_text(metrics, json.dumps(doc, indent=1) + "\n"))
        say(f"wrote {metrics}")
    if plot is not None:
        from .plotting.runs import time_response
        written.append(time_response(res, plot, f"{name}, controller "
                                     f"{Path(controller_label(ctrl)).name}, h = {spec.step:g} s"))
        say(f"wrote {plot}")
    return outcome
