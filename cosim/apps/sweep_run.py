"""Running a sweep: the worker's chunk of runs, and the driver, serial or on dask."""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import signal
import tempfile
import traceback
from contextlib import contextmanager
from pathlib import Path

from ..core.errors import ParameterError
from ..run.scenarios import INSTANCES, scenario
from ..run.start_values import group_by_instance
from .columns import row_metrics
from .controllers import ForeignController, resolve_controller
from .sweep_output import read_done, table_columns, write_outputs, write_table

__all__ = ["run_chunk", "run_sweep", "run_system", "SweepInterrupted", "CHUNK_RETRIES",
           "SCHEDULER_TIMEOUT"]

#: Seconds to wait for an existing dask scheduler.
SCHEDULER_TIMEOUT = 10
#: A LocalCluster's HTTP server (no dashboard): any free loopback port, not dask's 8787,
#: which a second sweep at once would find taken and warn about.
_HTTP_ADDRESS = "127.0.0.1:0"
#: How often a chunk whose worker died (or whose task was lost) is submitted again
#: before its runs are recorded as failed.
CHUNK_RETRIES = 2


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: the finished runs are in runs.csv; the message says how to
    finish it (``--resume``)."""


# --- worker side ----------------------------------------------------------------------
_FMU_CACHE: dict[str, str] = {}


def _local_fmus(blobs: dict) -> str:
    """Write the shipped FMU files once per worker process; return their folder."""
    digest = hashlib.sha256(b"".join(hashlib.sha256(v).digest()
                                     for _, v in sorted(blobs.items()))).hexdigest()[:16]
    folder = _FMU_CACHE.get(digest)
    if folder is None:
        folder = tempfile.mkdtemp(prefix=f"avis_fmus_{digest}_")
        for name, data in blobs.items():
            Path(folder, name).write_bytes(data)
        _FMU_CACHE[digest] = folder
    return folder


def run_system(sweep, run, folder, controllers: dict | None = None):
    """The :class:`~cosim.run.system.SystemSpec` of one run of a sweep.

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    run : RunSpec
        The run.
    folder : str or Path
        Folder of the project's FMUs (and of shipped controller FMUs).
    controllers : dict, optional
        Controllers by label, resolved (default: resolved here).
    """
    start = {**sweep.start, **dict(run.params)}
    ctrl = (controllers or {}).get(run.controller)
    if ctrl is None:
        ctrl = resolve_controller(run.controller, sweep.mapping, sweep.interface)
    if isinstance(ctrl, ForeignController):
        fmu = Path(ctrl.fmu) if Path(ctrl.fmu).is_absolute() else Path(folder, ctrl.fmu)
        ctrl = ForeignController(str(fmu), ctrl.interface).custom(
            group_by_instance(start, INSTANCES)["plant"])
    return scenario(sweep.scenario, folder, ctrl, start=start, **sweep.scenario_kwargs)


def run_chunk(runs, sweep, fmus, trajectories: str | None = None,
              controllers: dict | None = None) -> list[dict]:
    """Run a chunk of runs in one process, reusing (resetting) the FMU instances.

    ``fmus`` is a folder or ``{file name: bytes}`` (shipped once to each
    worker). A failing run is recorded with its error; the others go on.

    Parameters
    ----------
    runs : list of RunSpec
        The runs of the chunk.
    sweep : SweepSpec
        The sweep.
    fmus : str or Path or dict
        Folder of the FMUs, or their bytes by file name.
    trajectories : str, optional
        Folder to write every run's result to.
    controllers : dict, optional
        Controllers by label, resolved (a controller FMU's path relative to the folder
        when it was shipped).
    """
    from ..run.master import Session, simulate

    folder = fmus if isinstance(fmus, (str, Path)) else _local_fmus(fmus)
    rows = []
    with Session() as session:
        for run in runs:
            row = {"run_id": run.run_id, "key": run.key, "controller": run.controller,
                   **dict(run.params), "status": "ok", "error": ""}
            try:
                spec = run_system(sweep, run, folder, controllers)
                res = simulate(spec, session=session)
                # the values the FMUs report, not the request (an Integer rounds, say)
                row.update({n: res.start_values.get(n, v) for n, v in run.params})
                row.update(row_metrics(res, spec.metrics))
                if trajectories:
                    res.to_csv(Path(trajectories) / f"run_{run.run_id:05d}.csv")
            except Exception as exc:   # noqa: BLE001 - isolate the failure, keep its message
                row["status"] = "failed"
                row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:2000]
                if os.environ.get("AVIS_SWEEP_TRACEBACK"):
                    row["error"] += " | " + traceback.format_exc().replace("\n", " ")
                session.close()      # an instance in error is not reused
            rows.append(row)
    return rows


# --- driver -----------------------------------------------------------------------------
def _check_resume(out: Path, sweep) -> None:
    from .sweep_spec import _DEFINITION_DEFAULTS, definition
    stored = out / "sweep.json"
    if not stored.exists():
        raise ParameterError(f"--resume: {out} has a runs.csv but no sweep.json, so it "
                             "cannot be checked to be the same sweep; run without --resume "
                             "to start over")
    new = definition(sweep)
    old = {**_DEFINITION_DEFAULTS, **json.loads(stored.read_text())}
    diff = [f"{k}: {old.get(k)!r} there, {new.get(k)!r} here"
            for k in sorted(new) if old.get(k) != new.get(k)]
    if diff:
        raise ParameterError(f"--resume: {out / 'runs.csv'} holds a different sweep ("
                             + "; ".join(diff) + "); use another --out or drop --resume")


def _blobs(fmu_dir, controllers: dict) -> tuple[dict, dict, str]:
    """The FMU files to ship (the project's and the controller FMUs), the controllers
    as the workers see them (shipped FMUs by file name), and a digest of them all."""
    blobs = {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}
    shipped = {}
    for label, ctrl in controllers.items():
        if isinstance(ctrl, ForeignController):
            data = Path(ctrl.fmu).read_bytes()
            name = f"~{hashlib.sha256(data).hexdigest()[:12]}~{Path(ctrl.fmu).name}"
            blobs[name] = data
            ctrl = ForeignController(name, ctrl.interface)
        shipped[label] = ctrl
    digest = hashlib.sha256(b"".join(hashlib.sha256(v).digest()
                                     for _, v in sorted(blobs.items()))).hexdigest()[:16]
    return blobs, shipped, digest


@contextmanager
def _worker_start():
    """How the LocalCluster's processes start: with SIGINT ignored, which they inherit
    (an ignored signal stays ignored across exec, and Python keeps it so), so Ctrl-C
    reaches the driver alone, which stops them in order; and with dask's log at
    errors, so that the tasks cancelled then are not warned about (a lost worker is
    still retried and recorded, see :func:`_run_on_dask`)."""
    env = {"DASK_LOGGING__DISTRIBUTED": "error"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:            # not the main thread: nothing to change
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _quiet_dask():
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def run_sweep(sweep, fmu_dir, out_dir, scheduler: str | None = None,
              workers: int | None = None, chunk_size: int = 4, resume: bool = False,
              trajectories: bool = False, progress: bool = True, processes: bool = True,
              controllers: dict | None = None, docs: dict | None = None, plot: bool = False):
    """Run the sweep and write ``runs.csv`` (streamed), ``runs.parquet`` (units and
    meaning in its metadata), ``summary.csv``, ``summary.md`` and ``sweep.json``.

    ``scheduler=None`` runs on a dask LocalCluster of ``workers`` processes
    (default: one per core); ``"serial"`` runs in this process; any other value
    is the address of an existing dask scheduler. Results are appended to
    ``runs.csv`` as chunks finish, so an interrupted sweep keeps them; with
    ``resume`` the runs already there are skipped (the sweep must be the one in
    ``sweep.json``, with the same FMUs). Returns ``(rows, n_failed)`` with the rows
    sorted by run id. Ctrl-C raises :class:`SweepInterrupted` after the workers stopped.

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    fmu_dir : str or Path
        Folder of the FMUs.
    out_dir : str or Path
        Where the tables and sweep.json go.
    scheduler : str, optional
        ``None`` (a LocalCluster), ``"serial"``, or a dask scheduler's address.
    workers : int, optional
        LocalCluster workers (default: one per core).
    chunk_size : int
        Runs per task.
    resume : bool
        Skip the runs already in runs.csv.
    trajectories : bool
        Also write every run's result.
    progress : bool
        Show progress.
    processes : bool
        LocalCluster workers as processes (default), not threads.
    controllers : dict, optional
        The sweep's controllers by label, resolved (default: resolved here).
    docs : dict, optional
        ``{column: (unit, meaning)}`` of the parameter columns (default: from the FMUs).
    plot : bool
        Also draw ``spread.png`` (matplotlib).
    """
    from .sweep_spec import definition, expand_runs
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "runs.csv"
    cols = table_columns(sweep)
    runs = expand_runs(sweep)
    if controllers is None:
        controllers = {c: resolve_controller(c, sweep.mapping, sweep.interface)
                       for c in dict.fromkeys(sweep.controllers)}
    blobs, shipped, digest = _blobs(fmu_dir, controllers)
    resume = resume and csv_path.exists()
    if resume:
        _check_resume(out, sweep)
        stored = json.loads((out / "sweep.json").read_text()).get("fmu_digest", digest)
        if stored != digest:
            raise ParameterError(f"--resume: the FMUs in {fmu_dir} are not the ones the runs "
                                 f"in {csv_path} used (digest {digest}, not {stored}); "
                                 "resume with the same FMUs (--fmus), or start over")
    done = read_done(csv_path) if resume else {}
    if resume:                       # the good rows only: a torn last line goes
        write_table(csv_path, cols, sorted(done.values(), key=lambda r: int(r["run_id"])))
    doc = {**definition(sweep), "fmus": str(Path(fmu_dir).resolve()), "fmu_digest": digest}
    (out / "sweep.json").write_text(json.dumps(doc, indent=1) + "\n")
    todo = [r for r in runs if r.key not in done]
    traj = None
    if trajectories:
        traj = out / "trajectories"
        traj.mkdir(exist_ok=True)
        traj = str(traj)
    fh = csv_path.open("a" if resume else "w", newline="")
    writer = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
    if not resume:
        writer.writeheader()
        fh.flush()
    chunks = [todo[i:i + chunk_size] for i in range(0, len(todo), chunk_size)]
    bar = None
    if progress:
        from ..run.progress import progress as _progress
        bar = _progress(len(runs), "sweep", "run", initial=len(runs) - len(todo))
    n_done = [len(runs) - len(todo)]

    def emit(rows):
        for row in rows:
            writer.writerow(row)
        fh.flush()
        n_done[0] += len(rows)
        if bar is not None:
            bar.update(len(rows))

    client = cluster = None
    try:
        if scheduler == "serial":
            for ch in chunks:
                emit(run_chunk(ch, sweep, str(fmu_dir), traj, controllers))
        elif chunks:
            from dask.distributed import Client, LocalCluster, as_completed
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                with _worker_start():
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                           processes=processes, dashboard_address=None,
                                           scheduler_kwargs={"dashboard_address": _HTTP_ADDRESS})
                client = Client(cluster)
            else:
                try:
                    client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
                except (OSError, TimeoutError) as exc:
                    raise ParameterError(f"--scheduler {scheduler!r}: cannot reach a dask "
                                         f"scheduler there within {SCHEDULER_TIMEOUT} s "
                                         f"({type(exc).__name__})") from None
            _run_on_dask(client, as_completed, chunks, sweep, blobs, traj, emit, shipped)
    except KeyboardInterrupt:
        _quiet_dask()
        raise SweepInterrupted(
            f"interrupted: {n_done[0]} of {len(runs)} runs are in {csv_path}; "
            f"`cosim sweep --resume --out {out}` runs the other {len(runs) - n_done[0]}"
        ) from None
    finally:
        if bar is not None:
            bar.close()
        fh.close()
        for thing in (client, cluster):
            if thing is not None:
                try:
                    thing.close()
                except BaseException:   # noqa: BLE001 - a second Ctrl-C while stopping
                    pass
    rows = sorted(read_done(csv_path).values(), key=lambda r: int(r["run_id"]))
    write_outputs(out, sweep, cols, rows, docs or _docs(fmu_dir, sweep, controllers), plot)
    failed = sum(1 for r in rows if r["status"] != "ok")
    return rows, failed


def _docs(fmu_dir, sweep, controllers: dict) -> dict:
    """``{column: (unit, meaning)}`` of the parameter columns, from the model
    descriptions: the project's FMUs, and for ``controller.*`` the sweep's controller
    FMUs first (a foreign controller's own parameters)."""
    from ..run.fmi import extracted
    files = {"plant": ["AvisPlant.fmu"], "ground": ["GroundVibration.fmu"],
             "controller": [c.fmu for c in controllers.values()
                            if isinstance(c, ForeignController)]
             + ["NoninteractingController.fmu", "ItsController.fmu"]}
    out = {}
    for name in list(sweep.vary) + list(sweep.sample):
        inst, _, var = name.partition(".")
        out[name] = ("", "start value of the FMU's variable")
        for f in files.get(inst, []):
            try:
                md = extracted(Path(fmu_dir) / f)[0]
            except Exception:   # noqa: BLE001 - an FMU that is not there: the next one
                continue
            v = next((v for v in md.modelVariables if v.name == var), None)
            if v is not None:
                out[name] = (v.unit or "", v.description or "")
                break
    return out


def _lost_rows(chunk, exc) -> list[dict]:
    """Rows for the runs of a chunk that no worker finished."""
    msg = (f"lost: the chunk's worker died or its task was lost {CHUNK_RETRIES + 1} times "
           f"({type(exc).__name__}: {exc})").replace("\n", " ")[:2000]
    return [{"run_id": r.run_id, "key": r.key, "controller": r.controller, **dict(r.params),
             "status": "failed", "error": msg} for r in chunk]


def _run_on_dask(client, as_completed, chunks, sweep, blobs, traj, emit, controllers) -> None:
    """Submit the chunks and emit their rows as they finish.

    A chunk whose worker is killed, or whose task or input the cluster lost
    (``KilledWorker``, ``CancelledError``, a lost connection), is submitted again,
    with the FMU files scattered anew; after :data:`CHUNK_RETRIES` retries its runs
    are recorded as failed. The sweep itself never aborts for it.
    """
    def scatter():
        # shipped once to every worker, not once per run
        [fut] = client.scatter([blobs], broadcast=True)
        return fut

    def submit(i, fut):
        return client.submit(run_chunk, chunks[i], sweep, fut, traj, controllers, pure=False)

    fut = scatter()
    pending = {submit(i, fut): (i, 0) for i in range(len(chunks))}
    queue = as_completed(list(pending))
    for f in queue:
        i, tries = pending.pop(f)
        try:
            rows = f.result()
        except Exception as exc:   # noqa: BLE001 - a lost worker or task, not a failed run
            if tries < CHUNK_RETRIES:
                try:
                    fut = scatter()
                    g = submit(i, fut)
                except Exception as exc2:   # noqa: BLE001 - the cluster itself is gone
                    emit(_lost_rows(chunks[i], exc2))
                    continue
                pending[g] = (i, tries + 1)
                queue.add(g)
                continue
            rows = _lost_rows(chunks[i], exc)
        emit(rows)
