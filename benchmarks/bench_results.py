"""Benchmark of the result writers, and of a long run streamed to disk (time, peak memory).

Run: ``python benchmarks/bench_results.py [--fmus DIR] [--long SECONDS] [--format csv]``.

* Writers, in one run, on the rows of the 7 s of Fig. 4 recorded at every step (28 001
  rows of 49 values): ``np.savetxt(fmt="%.17g")`` (what ``Result.to_csv`` used), the
  CSV writer (:class:`cosim.run.writers.CsvWriter`, shortest round-trip digits, through
  an fsync'ed temporary renamed at the end) and the Parquet writer; best of
  ``--repeat``; each file read back and compared bit for bit.
* With ``--long S``: a run of ``S`` seconds at every step, every output, streamed by
  ``Master.run(out=...)`` in a fresh process: its wall time, rows, file size and peak
  resident memory (``ru_maxrss``), and the same for a run of ``S/10`` seconds.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim.run.master import Master  # noqa: E402
from cosim.run.results import read_result  # noqa: E402
from cosim.run.scenarios import scenario  # noqa: E402
from cosim.run.writers import open_writer  # noqa: E402

_LONG = """
import resource, sys, time
from cosim.run.master import Master
from cosim.run.scenarios import scenario
spec = scenario("paper-steps", sys.argv[1], "noninteracting", stop=float(sys.argv[2]))
t = time.perf_counter()
w = Master(spec).run(out=sys.argv[3])
print(w.rows, time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def writers(fmus, repeat):
    res = Master(scenario("paper-steps", fmus, "noninteracting", stop=7.0)).run()
    rows = res.rows()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        def savetxt():
            np.savetxt(Path(tmp) / "s.csv", rows, delimiter=",", fmt="%.17g",
                       header=",".join(res.columns), comments="")

        def stream(name):
            def run():
                w = open_writer(Path(tmp) / name, res.columns)
                w.write(rows)
                w.close()
            return run
        cases = {"np.savetxt %.17g": savetxt, "CsvWriter": stream("w.csv"),
                 "ParquetWriter": stream("w.parquet")}
        best = {k: float("inf") for k in cases}
        for _ in range(repeat):
            for k, f in cases.items():
                t = time.perf_counter()
                f()
                best[k] = min(best[k], time.perf_counter() - t)
        for name in ("w.csv", "w.parquet"):
            back = read_result(Path(tmp) / name).rows()
            assert np.array_equal(back.view(np.int64), rows.view(np.int64)), name
        sizes = {k: (Path(tmp) / f).stat().st_size for k, f in
                 zip(cases, ("s.csv", "w.csv", "w.parquet"), strict=True)}
        out = {k: (best[k], sizes[k]) for k in cases}
    print(f"writers: {rows.shape[0]} rows x {rows.shape[1]} values (7 s of Fig. 4), best of "
          f"{repeat}; both files read back bit for bit")
    for k, (sec, size) in out.items():
        print(f"  {k:20s} {sec:7.3f} s  {size / 1e6:7.1f} MB")
    base = out["np.savetxt %.17g"][0]
    print(f"  np.savetxt / CsvWriter     = {base / out['CsvWriter'][0]:.1f}   (target >= 5)")
    print(f"  np.savetxt / ParquetWriter = {base / out['ParquetWriter'][0]:.1f}")


def long_run(fmus, seconds, fmt):
    with tempfile.TemporaryDirectory(dir=".") as tmp:
        for s in (seconds / 10, seconds):
            path = Path(tmp) / f"long.{fmt}"
            r = subprocess.run([sys.executable, "-c", _LONG, str(fmus), repr(s), str(path)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise SystemExit(r.stderr[-2000:])
            rows, wall, rss_kb = r.stdout.split()
            print(f"streamed run of {s:g} s at every step ({fmt}): {int(rows)} rows, "
                  f"{path.stat().st_size / 1e9:.2f} GB, {float(wall):.1f} s, peak RSS "
                  f"{int(rss_kb) / 1024:.0f} MB")
            path.unlink()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fmus", type=Path, default=Path("build/fmus"),
                   help="folder with the FMUs (default build/fmus; built if missing)")
    p.add_argument("--repeat", type=int, default=3, help="repeats; the best is reported")
    p.add_argument("--long", type=float, default=None, metavar="SECONDS",
                   help="also stream a run this long (and one a tenth as long) in a fresh "
                        "process and report its time and peak memory, e.g. 3600")
    p.add_argument("--format", choices=["csv", "parquet"], default="parquet",
                   help="file format of the --long run (default parquet)")
    a = p.parse_args(argv)
    if not (a.fmus / "AvisPlant.fmu").exists():
        from cosim.fmu.build import build_all
        build_all(a.fmus)
    writers(a.fmus, a.repeat)
    if a.long:
        long_run(a.fmus, a.long, a.format)


if __name__ == "__main__":
    main()
