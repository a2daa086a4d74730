"""Runs streamed to disk: the same rows as in memory, bounded memory, partial rows on a
failure or a divergence, the earlier file intact under kill -9; FMU extraction."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.run import master as master_mod
from cosim.run.master import DivergedError, Master, MasterError, simulate
from cosim.run.metrics import DIVERGED, divergence
from cosim.run.results import read_result
from cosim.run.scenarios import scenario
from cosim.run.system import InputEvent

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_streamed_equals_in_memory(fmu_dir, tmp_path, monkeypatch, suffix):
    """In chunks of 1000 rows (28 flushes) the file holds exactly the in-memory rows."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=7.0)
    mem = simulate(spec)
    monkeypatch.setattr(master_mod, "CHUNK_BYTES", 1000 * 8 * len(mem.columns))
    out = tmp_path / f"r{suffix}"
    w = Master(spec).run(out=out)
    assert w.path == out and w.rows == len(mem) == 28001 and w.span == (0.0, 7.0)
    assert w.columns == mem.columns and w.start_values == mem.start_values
    back = w.load()
    np.testing.assert_array_equal(back.rows().view(np.int64), mem.rows().view(np.int64))
    kept = Master(spec).run(out=tmp_path / f"k{suffix}", keep=True)
    np.testing.assert_array_equal(kept.rows(), mem.rows())
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"k{suffix}", f"r{suffix}"]


def test_divergence_stops_a_streamed_run(fmu_dir, tmp_path, monkeypatch):
    """Far beyond the delay margin the loop diverges: the streamed run stops in the
    chunk where the pose leaves 1 m or rad, its rows up to that one go to the partial
    sibling, equal to the in-memory run's, and the earlier complete file stays."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=3.0)
    spec.delays = {"controller": 12}
    mem = simulate(spec)
    k, col, value = divergence(mem)
    monkeypatch.setattr(master_mod, "CHUNK_BYTES", 300 * 8 * len(mem.columns))
    out = tmp_path / "r.csv"
    out.write_text("time\n0\n")
    with pytest.raises(DivergedError, match=rf"the run diverged: {col} = .* at t = "
                                            rf"{mem.time[k]:.6g} s") as exc:
        Master(spec).run(out=out, diverge=DIVERGED)
    e = exc.value
    assert (e.column, e.value, e.time) == (col, value, mem.time[k])
    assert e.written.path == tmp_path / "r.partial.csv" and e.written.rows == k + 1
    assert out.read_text() == "time\n0\n"
    part = read_result(e.written.path)
    assert part.partial
    np.testing.assert_array_equal(part.rows(), mem.head(k + 1).rows())
    with pytest.raises(DivergedError) as exc:                # in memory: the same rows
        Master(spec).run(diverge=DIVERGED)
    np.testing.assert_array_equal(exc.value.result.rows(), part.rows())


def test_failure_keeps_streamed_rows(fmu_dir, tmp_path):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=5e-4, stop=1.0)
    spec.events.append(InputEvent(0.5, "controller.r_x", float("nan")))
    out = tmp_path / "r.parquet"
    with pytest.raises(MasterError, match=r"r_x = nan is not finite") as exc:
        Master(spec).run(out=out)
    e = exc.value
    assert e.result is None and e.written.rows == 1000 and e.step == 1000
    assert not out.exists() and e.written.path.name == "r.partial.parquet"
    part = read_result(e.written.path)
    assert part.partial and part.time[-1] == 999 * 5e-4


_LONG = """
import resource, sys
from cosim.run.master import Master
from cosim.run.scenarios import scenario
spec = scenario("paper-steps", sys.argv[1], "noninteracting", stop=float(sys.argv[2]))
w = Master(spec).run(out=sys.argv[3])
print(w.rows, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)
"""


@pytest.mark.parametrize("suffix, stops", [(".csv", (3.0, 30.0)), (".parquet", (30.0, 150.0))])
def test_memory_stays_bounded_whatever_the_length(fmu_dir, tmp_path, suffix, stops):
    """A longer streamed run (every step, every output) peaks within 20 MB of the
    shorter one: the rows live in a chunk of CHUNK_BYTES (4 MB), not in memory (for
    Parquet both runs fill a row group's buffer, and each group adds ~90 kB)."""
    peaks = {}
    for stop in stops:
        r = subprocess.run([sys.executable, "-c", _LONG, str(fmu_dir), str(stop),
                            str(tmp_path / f"r{stop:g}{suffix}")], capture_output=True,
                           text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-2000:]
        rows, peak = map(int, r.stdout.split())
        assert rows == round(stop / 2.5e-4) + 1
        peaks[stop] = peak
    assert peaks[stops[1]] - peaks[stops[0]] < 20, peaks


def test_kill_9_of_simulate_keeps_the_earlier_file(fmu_dir, tmp_path):
    """Issue 23: `simulate --out r.csv` killed at 6 moments of a rerun (imports, the run,
    the writing) leaves r.csv the complete earlier file; the next run cleans up."""
    out = tmp_path / "r.csv"
    cmd = [sys.executable, "-m", "cosim", "simulate", "paper-steps", "--stop", "4",
           "--out", str(out), "--fmus", str(fmu_dir)]
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir()
    assert subprocess.run(cmd, capture_output=True, env=env, timeout=600).returncode == 0
    before = out.read_bytes()
    t0 = time.monotonic()
    assert subprocess.run(cmd, capture_output=True, env=env, timeout=600).returncode == 0
    whole = time.monotonic() - t0
    assert out.read_bytes() == before                        # the same run, the same bytes
    for i in range(6):
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=env)
        time.sleep(whole * (0.3 + 0.12 * i))
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        assert out.read_bytes() == before, i
    assert not list((tmp_path / "tmp").iterdir())             # no extraction litter
    for q in tmp_path.iterdir():
        if q.name.endswith(".avis-tmp"):
            os.utime(q, (time.time() - 10, time.time() - 10))
    assert subprocess.run(cmd, capture_output=True, env=env, timeout=600).returncode == 0
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.csv", "tmp"]


def test_extraction_is_cached_shared_and_repaired(fmu_dir, tmp_path, monkeypatch):
    """Extracted once into the per-user cache, keyed by content and shared; an entry
    whose files a cleaner removed is extracted again in the same process (issue 23
    item 9), and what a killed extraction left is removed."""
    from cosim.run import fmi
    monkeypatch.setenv("AVIS_COSIM_CACHE", str(tmp_path / "cache"))
    fmi._SEEN.clear()
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.01)
    a = simulate(spec)
    entries = sorted((tmp_path / "cache" / "fmus").iterdir())
    assert len(entries) == 3
    stale = tmp_path / "cache" / "fmus" / ".tmp-dead-1-00"
    stale.mkdir()
    os.utime(stale, (time.time() - 120, time.time() - 120))
    for d in entries:
        shutil.rmtree(d / "binaries")                      # a cleaner took the binaries
    b = simulate(spec)
    np.testing.assert_array_equal(a.rows(), b.rows())
    assert sorted((tmp_path / "cache" / "fmus").iterdir()) == entries   # no stale left
    code = ("import sys; from cosim.run.fmi import extracted; "
            "print(extracted(sys.argv[1])[1])")
    r = subprocess.run([sys.executable, "-c", code, str(fmu_dir / "AvisPlant.fmu")],
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "AVIS_COSIM_CACHE": str(tmp_path / "cache")})
    assert Path(r.stdout.strip()) in entries                 # another process reuses it
    fmi._SEEN.clear()
