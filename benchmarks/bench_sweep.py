"""Benchmark of batch runs: runs per second on 1 and 2 dask workers, threads, serial.

Run: ``python benchmarks/bench_sweep.py [--fmus DIR] [--runs 64] [--stop 0.5]``. All
cases run the same runs (paper-steps to ``--stop`` s at the default step) in one
process, so the ratios are measured in the same run:

* serial: the runs in this process, one after the other (``run_chunk``), the
  baseline of a plain loop over fmpy;
* serial, the master's Python loop (``AVIS_COSIM_C_LOOP=0``) instead of its C loop;
* serial, every step in Python (``native_step = false`` on the three FMUs): the
  FMUs as they ran before their C binary ran linear steps natively;
* dask, 1 worker process and 2 worker processes (LocalCluster): the speedup;
* dask, 1 process with 2 threads: the master's loop holds the GIL, and so does a
  step that runs in Python; a native step does not.

Cluster start-up is excluded: the cluster is started, warmed with one chunk,
then timed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim.apps.sweep import SweepSpec, expand_runs, run_chunk  # noqa: E402
from cosim.core.parameters import CONTROLLER_STEP  # noqa: E402


def _sweep(n, native=True, stop=0.5):
    start = {} if native else {f"{i}.native_step": False
                               for i in ("ground", "plant", "controller")}
    return SweepSpec("paper-steps", ["noninteracting"],
                     sample={"plant.m": ("uniform", 250.0, 350.0)}, runs=n, seed=0,
                     scenario_kwargs={"stop": stop}, start=start)


def serial(fmus, n, chunk, stop, native=True, c_loop=True):
    """Runs per second of a serial loop; ``c_loop=False``: the master's Python loop."""
    import os
    sweep = _sweep(n, native, stop)
    runs = expand_runs(sweep)
    old = os.environ.get("AVIS_COSIM_C_LOOP")
    os.environ["AVIS_COSIM_C_LOOP"] = "1" if c_loop else "0"
    try:
        t = time.perf_counter()
        for i in range(0, n, chunk):
            rows = run_chunk(runs[i:i + chunk], sweep, str(fmus))
            assert all(r["status"] == "ok" for r in rows), rows
        return n / (time.perf_counter() - t)
    finally:
        if old is None:
            os.environ.pop("AVIS_COSIM_C_LOOP", None)
        else:
            os.environ["AVIS_COSIM_C_LOOP"] = old


def dask_rate(fmus, n, chunk, stop, workers, threads):
    from dask.distributed import Client, LocalCluster, wait
    processes = threads == 1
    cluster = LocalCluster(n_workers=workers if processes else 1,
                           threads_per_worker=threads, processes=processes,
                           dashboard_address=None)
    client = Client(cluster)
    try:
        blobs = {p.name: p.read_bytes() for p in Path(fmus).glob("*.fmu")}
        [fut] = client.scatter([blobs], broadcast=True)
        sweep = _sweep(n, stop=stop)
        runs = expand_runs(sweep)
        wait([client.submit(run_chunk, runs[:1], sweep, fut, None, pure=False)
              for _ in range(max(workers, threads))])                          # warm up
        t = time.perf_counter()
        futs = [client.submit(run_chunk, runs[i:i + chunk], sweep, fut, None, pure=False)
                for i in range(0, n, chunk)]
        for f in futs:
            rows = f.result()
            assert all(r["status"] == "ok" for r in rows), rows
        return n / (time.perf_counter() - t)
    finally:
        client.close()
        cluster.close()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fmus", type=Path, default=Path("build/fmus"),
                   help="folder with the four FMUs (default build/fmus; built if missing)")
    p.add_argument("--runs", type=int, default=64, help="runs per case (default 64)")
    p.add_argument("--chunk", type=int, default=4, help="runs per task (default 4)")
    p.add_argument("--stop", type=float, default=0.5,
                   help="length of each run [s] (default 0.5; each run also pays a fixed "
                        "cost: reset, start values, initialisation)")
    a = p.parse_args(argv)
    if not (a.fmus / "AvisPlant.fmu").exists():
        from cosim.apps.fmus import build_fmus
        build_fmus(a.fmus)          # the design first: build_all needs a gains file
    n, c, T = a.runs, a.chunk, a.stop
    r = {"serial loop in this process": serial(a.fmus, n, c, T),
         "serial, master's Python loop": serial(a.fmus, n, c, T, c_loop=False),
         "serial, every step in Python": serial(a.fmus, n, c, T, native=False),
         "dask, 1 worker process": dask_rate(a.fmus, n, c, T, 1, 1),
         "dask, 2 worker processes": dask_rate(a.fmus, n, c, T, 2, 1),
         "dask, 1 process x 2 threads": dask_rate(a.fmus, n, c, T, 1, 2)}
    print(f"{n} runs of paper-steps to {T:g} s at h = {CONTROLLER_STEP:g} s, {c} runs "
          "per task")
    for k, v in r.items():
        print(f"  {k:32s} {v:7.2f} runs/s")
    one, two = r["dask, 1 worker process"], r["dask, 2 worker processes"]
    print(f"  speedup, 2 workers / 1 worker      = {two / one:.2f}")
    print(f"  speedup, 2 threads / 1 worker      = {r['dask, 1 process x 2 threads'] / one:.2f}")
    print(f"  2 workers / serial loop            = {two / r['serial loop in this process']:.2f}")
    py_loop = r["serial, master's Python loop"]
    print(f"  serial: C loop / Python loop          = "
          f"{r['serial loop in this process'] / py_loop:.2f}")
    print(f"  serial: native / every step in Python = "
          f"{r['serial loop in this process'] / r['serial, every step in Python']:.2f}")


if __name__ == "__main__":
    main()
