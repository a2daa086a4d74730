"""Batch co-simulation: parameter grids, Monte-Carlo draws and gain sets, serial or on dask."""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import tempfile
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import ParameterError
from ..run.metrics import METRIC_COLUMNS, run_metrics
from ..run.start_values import group_by_instance

__all__ = ["SweepSpec", "RunSpec", "expand_runs", "run_sweep", "parse_vary", "parse_sample",
           "robustness_study", "run_chunk"]

INSTANCES = ("plant", "controller", "ground")
#: Seconds to wait for an existing dask scheduler.
SCHEDULER_TIMEOUT = 10


@dataclass(frozen=True)
class RunSpec:
    """One run: its index, controller and start values ``{"plant.m": 300.0, ...}``.

    Parameters
    ----------
    run_id : int
        The run's index.
    controller : str
        Its controller.
    params : tuple
        Sorted ``(instance.variable, value)`` pairs.
    """

    run_id: int
    controller: str
    params: tuple            # sorted ((name, value), ...)

    @property
    def key(self) -> str:
        """Identity of the run for ``--resume``: controller and parameter values."""
        return json.dumps({"controller": self.controller, **dict(self.params)},
                          sort_keys=True)


@dataclass
class SweepSpec:
    """What to sweep.

    ``vary`` is a grid (every combination): ``{"plant.m": [250, 288, 350]}``;
    ``sample`` draws ``runs`` random points with generator seed ``seed``:
    ``{"plant.m": ("uniform", 250, 350)}`` (``uniform``, ``normal``
    mean:std). Each grid point is combined with each draw and each
    controller. ``scenario_kwargs`` go to :func:`cosim.run.scenarios.scenario`;
    ``start`` holds start values every run shares, ``{"plant.force_limit": 200}``.
    Every name reads ``instance.variable``.

    Parameters
    ----------
    scenario : str
        The scenario of every run.
    controllers : list of str
        The controllers, each combined with every point.
    vary : dict
        Grid values per start value.
    sample : dict
        Distributions per start value.
    runs : int
        Number of random draws.
    seed : int
        Seed of the draws.
    scenario_kwargs : dict
        Options of :func:`cosim.run.scenarios.scenario`.
    start : dict
        Start values every run shares.
    """

    scenario: str = "paper-steps"
    controllers: list = field(default_factory=lambda: ["noninteracting"])
    vary: dict = field(default_factory=dict)
    sample: dict = field(default_factory=dict)
    runs: int = 1
    seed: int = 0
    scenario_kwargs: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in list(self.vary) + list(self.sample) + list(self.start):
            inst, _, var = name.partition(".")
            if inst not in INSTANCES or not var:
                raise ParameterError(f"sweep parameter {name!r} must read instance.variable "
                                     f"with instance one of {list(INSTANCES)}")
        for name, dist in self.sample.items():
            if dist[0] not in ("uniform", "normal") or len(dist) != 3:
                raise ParameterError(f"sample {name!r}: expected ('uniform', lo, hi) or "
                                     f"('normal', mean, std), got {dist!r}")
            kind, a, b = dist
            if not (np.isfinite(a) and np.isfinite(b)):
                raise ParameterError(f"sample {name!r}: {kind}:{a:g}:{b:g} must be finite")
            if kind == "normal" and not b > 0:
                raise ParameterError(f"sample {name!r}: normal:{a:g}:{b:g} needs a positive "
                                     "standard deviation")
            if kind == "uniform" and not b > a:
                raise ParameterError(f"sample {name!r}: uniform:{a:g}:{b:g} needs lo < hi")
        if self.runs < 1:
            raise ParameterError(f"runs must be >= 1, got {self.runs!r}")


def parse_vary(items) -> dict:
    """``["plant.m=250,288,350"]`` -> ``{"plant.m": [250.0, 288.0, 350.0]}``.

    Parameters
    ----------
    items : iterable of str
        ``INST.VAR=V1,V2,...`` items.
    """
    out = {}
    for item in items or []:
        name, sep, values = item.partition("=")
        try:
            out[name] = [float(v) for v in values.split(",")]
        except ValueError:
            sep = ""
        if not sep or not out.get(name):
            raise ParameterError(f"--vary {item!r}: expected instance.variable=v1,v2,...")
    return out


def parse_sample(items) -> dict:
    """``["plant.m=uniform:250:350"]`` -> ``{"plant.m": ("uniform", 250.0, 350.0)}``.

    Parameters
    ----------
    items : iterable of str
        ``INST.VAR=DIST:A:B`` items.
    """
    out = {}
    for item in items or []:
        name, sep, spec = item.partition("=")
        parts = spec.split(":")
        try:
            if not sep or len(parts) != 3:
                raise ValueError
            out[name] = (parts[0], float(parts[1]), float(parts[2]))
        except ValueError:
            raise ParameterError(f"--sample {item!r}: expected instance.variable="
                                 "uniform:lo:hi or normal:mean:std") from None
    return out


def expand_runs(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the sweep, in a fixed order (the run ids).

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    """
    grid_names = sorted(spec.vary)
    grid = list(itertools.product(*[spec.vary[n] for n in grid_names])) or [()]
    rng = np.random.default_rng(spec.seed)
    draws = []
    names = sorted(spec.sample)
    n_draws = spec.runs if spec.sample else 1
    for _ in range(n_draws):
        d = {}
        for n in names:
            kind, a, b = spec.sample[n]
            d[n] = float(rng.uniform(a, b) if kind == "uniform" else rng.normal(a, b))
        draws.append(d)
    runs = []
    for ctrl in spec.controllers:
        for point in grid:
            for d in draws:
                params = dict(zip(grid_names, map(float, point), strict=True))
                params.update(d)
                runs.append(RunSpec(len(runs), ctrl, tuple(sorted(params.items()))))
    return runs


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


def run_chunk(runs, sweep: SweepSpec, fmus, trajectories: str | None = None) -> list[dict]:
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
    """
    from ..run.master import Session, simulate
    from ..run.scenarios import scenario

    folder = fmus if isinstance(fmus, (str, Path)) else _local_fmus(fmus)
    rows = []
    with Session() as session:
        for run in runs:
            row = {"run_id": run.run_id, "key": run.key, "controller": run.controller,
                   **dict(run.params), "status": "ok", "error": ""}
            try:
                start = group_by_instance({**sweep.start, **dict(run.params)}, INSTANCES)
                if start["controller"] and run.controller == "none":
                    raise ParameterError("controller parameters given with --controller none")
                spec = scenario(sweep.scenario, folder, run.controller,
                                plant_start=start["plant"], controller_start=start["controller"],
                                ground_start=start["ground"], **sweep.scenario_kwargs)
                res = simulate(spec, session=session)
                # the values the FMUs report, not the request (an Integer rounds, say)
                row.update({n: res.start_values.get(n, v) for n, v in run.params})
                row.update(run_metrics(res, spec.metrics))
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
def _columns(sweep: SweepSpec) -> list[str]:
    return (["run_id", "key", "controller"] + sorted(set(sweep.vary) | set(sweep.sample))
            + ["status", "error"] + METRIC_COLUMNS)


def _read_done(path: Path) -> dict[str, dict]:
    """Finished runs by key; a row that a kill or a full disk tore is dropped (rerun)."""
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        n = len(reader.fieldnames or [])
        out = {}
        for r in reader:
            if None in r or len(r) != n or any(v is None for v in r.values()) \
                    or r.get("status") not in ("ok", "failed"):
                continue
            out[r["key"]] = r
        return out


def _write_table(path: Path, cols, rows) -> None:
    """Write ``runs.csv`` through a temporary file and an atomic rename: a failure while
    writing leaves the previous table as it was."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _definition(sweep: SweepSpec) -> dict:
    """The sweep as plain JSON (what a resumed sweep must equal)."""
    return json.loads(json.dumps({
        "scenario": sweep.scenario, "controllers": list(sweep.controllers),
        "vary": sweep.vary, "sample": sweep.sample, "runs": sweep.runs, "seed": sweep.seed,
        "scenario_kwargs": sweep.scenario_kwargs, "start": sweep.start}))


def _check_resume(out: Path, sweep: SweepSpec) -> None:
    stored = out / "sweep.json"
    if not stored.exists():
        raise ParameterError(f"--resume: {out} has a runs.csv but no sweep.json, so it "
                             "cannot be checked to be the same sweep; run without --resume "
                             "to start over")
    old, new = json.loads(stored.read_text()), _definition(sweep)
    old.setdefault("start", {})     # written before sweeps had shared start values
    diff = [f"{k}: {old.get(k)!r} there, {new.get(k)!r} here"
            for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    if diff:
        raise ParameterError(f"--resume: {out / 'runs.csv'} holds a different sweep ("
                             + "; ".join(diff) + "); use another --out or drop --resume")


def run_sweep(sweep: SweepSpec, fmu_dir, out_dir, scheduler: str | None = None,
              workers: int | None = None, chunk_size: int = 4, resume: bool = False,
              trajectories: bool = False, progress: bool = True, processes: bool = True):
    """Run the sweep and write ``runs.csv`` (streamed) and ``runs.parquet``.

    ``scheduler=None`` runs on a dask LocalCluster of ``workers`` processes
    (default: one per core); ``"serial"`` runs in this process; any other value
    is the address of an existing dask scheduler. Results are appended to
    ``runs.csv`` as chunks finish, so an interrupted sweep keeps them; with
    ``resume`` the runs already there are skipped. Returns ``(rows, n_failed)``
    with the rows sorted by run id.

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    fmu_dir : str or Path
        Folder of the FMUs.
    out_dir : str or Path
        Where runs.csv, runs.parquet and sweep.json go.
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
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "runs.csv"
    cols = _columns(sweep)
    runs = expand_runs(sweep)
    resume = resume and csv_path.exists()
    if resume:
        _check_resume(out, sweep)
    done = _read_done(csv_path) if resume else {}
    if resume:                       # the good rows only: a torn last line goes
        _write_table(csv_path, cols, sorted(done.values(), key=lambda r: int(r["run_id"])))
    (out / "sweep.json").write_text(json.dumps(_definition(sweep), indent=1) + "\n")
    todo = [r for r in runs if r.key not in done]
    traj = None
    if trajectories:
        traj = out / "trajectories"
        traj.mkdir(exist_ok=True)
        traj = str(traj)
    mode = "a" if resume else "w"
    fh = csv_path.open(mode, newline="")
    writer = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
    if mode == "w":
        writer.writeheader()
        fh.flush()
    chunks = [todo[i:i + chunk_size] for i in range(0, len(todo), chunk_size)]
    bar = None
    if progress:
        from ..run.progress import progress as _progress
        bar = _progress(len(runs), "sweep", "run", initial=len(runs) - len(todo))

    def emit(rows):
        for row in rows:
            writer.writerow(row)
        fh.flush()
        if bar is not None:
            bar.update(len(rows))

    try:
        if scheduler == "serial":
            for ch in chunks:
                emit(run_chunk(ch, sweep, str(fmu_dir), traj))
        elif chunks:
            from dask.distributed import Client, LocalCluster, as_completed
            cluster = None
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                                       dashboard_address=None)
                client = Client(cluster)
            else:
                try:
                    client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
                except (OSError, TimeoutError) as exc:
                    raise ParameterError(f"--scheduler {scheduler!r}: cannot reach a dask "
                                         f"scheduler there within {SCHEDULER_TIMEOUT} s "
                                         f"({type(exc).__name__})") from None
            try:
                blobs = {p.name: p.read_bytes() for p in Path(fmu_dir).glob("*.fmu")}
                _run_on_dask(client, as_completed, chunks, sweep, blobs, traj, emit)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        if bar is not None:
            bar.close()
        fh.close()
    rows = sorted(_read_done(csv_path).values(), key=lambda r: int(r["run_id"]))
    # rewrite sorted by run id, so that a sweep's table does not depend on the scheduling
    _write_table(csv_path, cols, rows)
    _write_parquet(rows, cols, out / "runs.parquet")
    failed = sum(1 for r in rows if r["status"] != "ok")
    return rows, failed


#: How often a chunk whose worker died (or whose task was lost) is submitted again
#: before its runs are recorded as failed.
CHUNK_RETRIES = 2


def _lost_rows(chunk, exc) -> list[dict]:
    """Rows for the runs of a chunk that no worker finished."""
    msg = (f"lost: the chunk's worker died or its task was lost {CHUNK_RETRIES + 1} times "
           f"({type(exc).__name__}: {exc})").replace("\n", " ")[:2000]
    return [{"run_id": r.run_id, "key": r.key, "controller": r.controller, **dict(r.params),
             "status": "failed", "error": msg} for r in chunk]


def _run_on_dask(client, as_completed, chunks, sweep, blobs, traj, emit) -> None:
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

    fut = scatter()
    pending = {}
    for i, ch in enumerate(chunks):
        pending[client.submit(run_chunk, ch, sweep, fut, traj, pure=False)] = (i, 0)
    queue = as_completed(list(pending))
    for f in queue:
        i, tries = pending.pop(f)
        try:
            rows = f.result()
        except Exception as exc:   # noqa: BLE001 - a lost worker or task, not a failed run
            if tries < CHUNK_RETRIES:
                try:
                    fut = scatter()
                    g = client.submit(run_chunk, chunks[i], sweep, fut, traj, pure=False)
                except Exception as exc2:   # noqa: BLE001 - the cluster itself is gone
                    emit(_lost_rows(chunks[i], exc2))
                    continue
                pending[g] = (i, tries + 1)
                queue.add(g)
                continue
            rows = _lost_rows(chunks[i], exc)
        emit(rows)


def _write_parquet(rows, cols, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {}
    for c in cols:
        vals = [r.get(c, "") for r in rows]
        if c in ("key", "controller", "status", "error", "vc_class"):
            data[c] = pa.array([str(v) for v in vals], pa.string())
        elif c == "run_id":
            data[c] = pa.array([int(v) for v in vals], pa.int64())
        else:
            data[c] = pa.array([float(v) if v not in ("", None) else None for v in vals],
                               pa.float64())
    pq.write_table(pa.table(data), path)


def robustness_study(runs: int = 32, seed: int = 0, spread: float = 0.3,
                     com: float = 0.03) -> SweepSpec:
    """The built-in example: payload mass and inertia ±``spread``, centre of mass offset
    up to ``com`` m along x and y, noninteracting against ITS (nominal controllers).

    Parameters
    ----------
    runs : int
        Number of draws.
    seed : int
        Seed of the draws.
    spread : float
        Relative spread of the mass and inertias.
    com : float
        Largest centre-of-mass offset [m].
    """
    from ..core.parameters import AvisParameters
    p = AvisParameters()
    sample = {"plant.m": ("uniform", p.m * (1 - spread), p.m * (1 + spread))}
    for n in ("Jxx", "Jyy", "Jzz"):
        v = getattr(p, n)
        sample[f"plant.{n}"] = ("uniform", v * (1 - spread), v * (1 + spread))
    sample["plant.com_offset[1]"] = ("uniform", -com, com)
    sample["plant.com_offset[2]"] = ("uniform", -com, com)
    return SweepSpec("paper-steps", ["noninteracting", "its"], sample=sample, runs=runs,
                     seed=seed, scenario_kwargs={"stop": 2.0, "rise_time": 0.02})
