"""Batch runs: dask LocalCluster, failure isolation, resume, determinism, metrics."""

import csv

import numpy as np
import pytest

from cosim.apps.sweep import SweepSpec, expand_runs, parse_sample, parse_vary, run_sweep
from cosim.cli import main
from cosim.core.errors import ParameterError
from cosim.run.metrics import band_rms, vc_class_reached

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_on_local_cluster(fmu_dir, tmp_path):
    # 20 ms rises: with ideal steps the damper impulse moves the tilts under any sampled
    # controller, and the ratio to an x the noninteracting set isolates better says little
    sweep = SweepSpec("paper-steps", ["noninteracting", "its"],
                      sample={"plant.m": ("uniform", 250.0, 350.0)}, runs=3, seed=4,
                      scenario_kwargs={"stop": 1.5, "rise_time": 0.02})
    rows, failed = run_sweep(sweep, fmu_dir, tmp_path, workers=2, chunk_size=2,
                             progress=False)
    assert failed == 0 and len(rows) == 6
    assert [int(r["run_id"]) for r in rows] == list(range(6))
    # the same draws for both controllers; NI decouples better on every perturbed plant
    ni, its = rows[:3], rows[3:]
    for a, b in zip(ni, its, strict=True):
        assert a["plant.m"] == b["plant.m"]
        assert float(a["cross_axis_ratio"]) < float(b["cross_axis_ratio"])
    import pyarrow.parquet as pq
    table = pq.read_table(tmp_path / "runs.parquet")
    assert table.num_rows == 6 and "peak_phi_y" in table.column_names


def test_a_second_sweep_at_once_gives_no_port_warning(fmu_dir, tmp_path):
    """Two sweeps on one machine: the LocalCluster's HTTP server takes a free port, so
    one that finds dask's default port (8787) taken says nothing about it (dask warned
    "Port 8787 is already in use. Perhaps you already have a cluster running?")."""
    import socket
    import warnings
    taken = socket.socket()
    try:
        taken.bind(("127.0.0.1", 8787))
        taken.listen()
    except OSError:                # taken already, by another process: the same case
        pass
    sweep = SweepSpec("paper-steps", ["noninteracting"], vary={"plant.m": [300.0]},
                      scenario_kwargs={"stop": 0.05})
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            rows, failed = run_sweep(sweep, fmu_dir, tmp_path, workers=1, progress=False)
    finally:
        taken.close()
    assert failed == 0 and len(rows) == 1
    assert not [w for w in seen if "already in use" in str(w.message)], \
        [str(w.message) for w in seen]


def test_failure_isolated_and_counted(fmu_dir, tmp_path):
    """A bad parameter fails its run with the FMU's message; the sweep goes on; the exit
    code is the number of failed runs."""
    code = main(["sweep", "--vary", "plant.m=-1,288,300", "--stop", "1.2", "--scheduler",
                 "serial", "--fmus", str(fmu_dir), "--out", str(tmp_path)])
    assert code == 1
    rows = _rows(tmp_path / "runs.csv")
    assert [r["status"] for r in rows] == ["failed", "ok", "ok"]
    assert "m = -1.0 is out of range; expected > 0" in rows[0]["error"]
    assert float(rows[1]["peak_x"]) > 0


def test_resume_skips_finished_runs(fmu_dir, tmp_path):
    sweep = SweepSpec("paper-steps", ["noninteracting"], vary={"plant.m": [260.0, 288.0, 320.0]},
                      scenario_kwargs={"stop": 1.2})
    run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", progress=False)
    rows = _rows(tmp_path / "runs.csv")
    # an interrupted sweep: the last run never finished; mark a kept one
    rows[0]["error"] = "kept from the first pass"
    with open(tmp_path / "runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows[:2])
    again, failed = run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", resume=True,
                              progress=False)
    assert failed == 0 and len(again) == 3
    assert again[0]["error"] == "kept from the first pass"     # not run again
    assert again[2]["status"] == "ok" and again[2]["peak_x"] == rows[2]["peak_x"]


def test_resume_after_a_torn_last_line(fmu_dir, tmp_path):
    """A kill mid-write leaves half a row: resume drops it, reruns that run, keeps the
    others, and the final table is whole (before: every new run was lost)."""
    sweep = SweepSpec("paper-steps", ["noninteracting"],
                      vary={"plant.m": [250.0, 270.0, 288.0, 300.0, 320.0]},
                      scenario_kwargs={"stop": 1.05})
    run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", progress=False)
    lines = (tmp_path / "runs.csv").read_text().splitlines(keepends=True)
    torn = "".join(lines[:3]) + lines[3][:len(lines[3]) // 2]       # header, 2 rows, half
    (tmp_path / "runs.csv").write_text(torn)
    again, failed = run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", resume=True,
                              progress=False)
    assert failed == 0 and [int(r["run_id"]) for r in again] == [0, 1, 2, 3, 4]
    table = _rows(tmp_path / "runs.csv")
    assert len(table) == 5 and all(r["status"] == "ok" for r in table)
    assert not list(tmp_path.glob(".runs.csv.*.tmp"))


def test_resume_refuses_a_different_sweep(fmu_dir, tmp_path):
    sweep = SweepSpec("paper-steps", ["its"], sample={"plant.m": ("uniform", 250.0, 350.0)},
                      runs=2, seed=1, scenario_kwargs={"stop": 1.05})
    run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", progress=False)
    before = (tmp_path / "runs.csv").read_text()
    other = SweepSpec("paper-steps", ["its"], sample={"plant.m": ("uniform", 250.0, 350.0)},
                      runs=2, seed=2, scenario_kwargs={"stop": 1.2})
    with pytest.raises(ParameterError, match=r"holds a different sweep \(scenario_kwargs: "
                                             r"\{'stop': 1.05\} there, \{'stop': 1.2\} "
                                             r"here; seed: 1 there, 2 here\)"):
        run_sweep(other, fmu_dir, tmp_path, scheduler="serial", resume=True, progress=False)
    assert (tmp_path / "runs.csv").read_text() == before       # untouched


def test_resume_of_a_sweep_written_before_shared_start_values(fmu_dir, tmp_path):
    """A sweep.json without the ``start`` field (older versions) is the same sweep as one
    with no shared start values; a different ``start`` is refused."""
    import json
    sweep = SweepSpec("paper-steps", ["its"], vary={"plant.m": [288.0, 300.0]},
                      scenario_kwargs={"stop": 1.05})
    run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", progress=False)
    stored = json.loads((tmp_path / "sweep.json").read_text())
    del stored["start"]
    (tmp_path / "sweep.json").write_text(json.dumps(stored))
    rows, failed = run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", resume=True,
                             progress=False)
    assert failed == 0 and len(rows) == 2
    sweep.start = {"plant.force_limit": 200.0}
    with pytest.raises(ParameterError, match=r"start: \{\} there, \{'plant.force_limit': "
                                             r"200.0\} here"):
        run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", resume=True, progress=False)


def test_same_seed_same_table(fmu_dir, tmp_path):
    sweep = SweepSpec("paper-steps", ["its"], sample={"plant.Jyy": ("normal", 15.6, 1.0)},
                      runs=3, seed=11, scenario_kwargs={"stop": 1.2})
    run_sweep(sweep, fmu_dir, tmp_path / "a", scheduler="serial", progress=False)
    run_sweep(sweep, fmu_dir, tmp_path / "b", workers=2, chunk_size=1, progress=False)
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
    sweep.seed = 12
    run_sweep(sweep, fmu_dir, tmp_path / "c", scheduler="serial", progress=False)
    assert (tmp_path / "a" / "runs.csv").read_bytes() != (tmp_path / "c" / "runs.csv").read_bytes()


def test_vc_scenario_metrics(fmu_dir, tmp_path):
    sweep = SweepSpec("vc", ["noninteracting", "none"], scenario_kwargs={"stop": 4.0,
                                                                          "vc_class": "VC-A"})
    rows, failed = run_sweep(sweep, fmu_dir, tmp_path, scheduler="serial", progress=False)
    assert failed == 0
    ni, passive = rows
    assert ni["vc_class"] in ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E", "VC-F", "VC-G")
    assert float(ni["vc_band_max"]) < float(passive["vc_band_max"])
    # the bench's sign: positive = the table moves less than the floor
    assert float(ni["attenuation_dB"]) > 0 > float(passive["attenuation_dB"]) - 30


def test_expand_and_parse():
    s = SweepSpec(controllers=["noninteracting", "its"], vary={"plant.m": [1.0, 2.0]},
                  sample={"plant.Jxx": ("uniform", 30.0, 40.0)}, runs=2, seed=0)
    runs = expand_runs(s)
    assert len(runs) == 8 and [r.run_id for r in runs] == list(range(8))
    assert parse_vary(["plant.m=250,288"]) == {"plant.m": [250.0, 288.0]}
    assert parse_sample(["plant.m=uniform:1:2"]) == {"plant.m": ("uniform", 1.0, 2.0)}
    with pytest.raises(ValueError, match=r"--vary 'plant.m': expected instance.variable=v1"):
        parse_vary(["plant.m"])
    with pytest.raises(ValueError, match=r"must read instance.variable with instance one of"):
        SweepSpec(vary={"table.m": [1.0]})


def test_band_rms_and_vc_classes():
    t = np.arange(0, 20, 1e-3)
    v = np.sqrt(2) * 3e-6 * np.sin(2 * np.pi * 12.5 * t)    # RMS 3 µm/s at a band centre
    fc, b = band_rms(t, v)
    assert fc[np.argmax(b)] == pytest.approx(12.59, rel=1e-3)
    assert b.max() == pytest.approx(3e-6, rel=1e-9)
    assert vc_class_reached(3e-6) == "VC-E" and vc_class_reached(3.2e-6) == "VC-D"
    assert vc_class_reached(150e-6) == "none"


def test_sweep_on_an_existing_scheduler(fmu_dir, tmp_path):
    """``--scheduler ADDRESS``: the path a real cluster takes (here a local one's address)."""
    from dask.distributed import LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        code = main(["sweep", "--vary", "plant.m=280,300", "--stop", "1.2", "--scheduler",
                     cluster.scheduler_address, "--fmus", str(fmu_dir), "--out", str(tmp_path)])
    assert code == 0
    rows = _rows(tmp_path / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "ok"]


SCENARIO_RUNS = {          # long enough for each metric's window (the x step at 1 s, settle 1 s)
    "paper-steps": ["--stop", "1.2", "--rise-time", "0.02"],
    "positioning": ["--stop", "1.2"],
    "sine": ["--stop", "3", "--freq", "8", "--axis", "x", "--amplitude", "2e-4"],  # 2 x 1 s
    "vc": ["--stop", "1.5", "--vc-class", "VC-B", "--vc-seed", "3"],
    "table": ["--stop", "1.3"],
}


def _table_file(path):
    t = np.arange(0, 1.5, 1e-3)
    with open(path, "w") as fh:
        fh.write("time,x_b,phi_zb\n")
        for ti in t:
            fh.write(f"{ti:.17g},{1e-4 * np.sin(2 * np.pi * 3 * ti):.17g},{2e-5 * ti:.17g}\n")
    return path


@pytest.mark.parametrize("name", list(SCENARIO_RUNS))
def test_a_sweep_row_equals_a_direct_simulate(fmu_dir, tmp_path, name):
    """The sweep judges each run as `simulate --metrics` does: the scenario's own metric
    settings (amplitude, excited axis, window) and the same start values."""
    import json
    opts = SCENARIO_RUNS[name] + ["--fmus", str(fmu_dir)]
    if name == "table":
        opts += ["--file", str(_table_file(tmp_path / "motion.csv"))]
    m_json = tmp_path / "m.json"
    assert main(["simulate", name, *opts, "--set", "plant.m=300", "--set", "plant.noise_seed=2",
                 "--out", str(tmp_path / "r.csv"), "--metrics", str(m_json)]) == 0
    direct = json.loads(m_json.read_text())
    used = direct["start_values"]        # the scenario's own start values, and ours
    assert (used["plant.m"], used["plant.noise_seed"]) == (300.0, 2)
    assert main(["sweep", "--scenario", name, *opts, "--vary", "plant.m=300",
                 "--vary", "plant.noise_seed=2", "--scheduler", "serial",
                 "--out", str(tmp_path / "s")]) == 0
    [row] = _rows(tmp_path / "s" / "runs.csv")
    assert row["status"] == "ok", row["error"]
    assert row["plant.noise_seed"] == "2"          # read back from the FMU: an Integer
    from cosim.apps.columns import metric_columns
    assert list(direct["metrics"]) == metric_columns(name)     # the scenario's columns only
    assert [c for c in row if c in direct["metrics"]] == metric_columns(name)
    for key, value in direct["metrics"].items():
        if isinstance(value, str):            # a class name, or "nan" where not defined
            assert row[key] == value, key
        else:   # the same run, to the last bit: CSV keeps repr() of every float
            assert float(row[key]) == value, key
    if name != "positioning":
        assert np.isfinite(direct["metrics"]["attenuation_dB"])
    assert ("vc_class" in row) == (name == "vc")


def test_sine_attenuation_is_relative_to_the_scenario_amplitude(fmu_dir, tmp_path):
    """The loop is linear: doubling the ground amplitude leaves the attenuation as it is
    (the sweep used to divide by 0.01 whatever the amplitude)."""
    got = []
    for amp in ("1e-4", "2e-4"):
        out = tmp_path / amp
        assert main(["sweep", "--scenario", "sine", "--stop", "3", "--amplitude", amp,
                     "--controller", "its", "--vary", "plant.m=288", "--scheduler", "serial",
                     "--fmus", str(fmu_dir), "--out", str(out)]) == 0
        got.append(float(_rows(out / "runs.csv")[0]["attenuation_dB"]))
    # 5 Hz, controlled: steady by 3 s (test_sine_metric), isolated by some 60 dB
    assert got[0] == pytest.approx(got[1], abs=1e-9)
    assert 40 < got[0] < 90


def test_killed_workers_do_not_abort_the_sweep(fmu_dir, tmp_path):
    """Workers killed (SIGKILL) mid-sweep: their chunks are submitted again, and the
    sweep finishes with every run in the table."""
    import os
    import signal
    import threading
    import time

    from dask.distributed import Client, LocalCluster

    sweep = SweepSpec("paper-steps", ["noninteracting"],
                      sample={"plant.m": ("uniform", 250.0, 350.0)}, runs=12, seed=5,
                      scenario_kwargs={"stop": 1.05})
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    watcher = Client(cluster)
    killed = []

    def kill_workers():
        csv_path = tmp_path / "runs.csv"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:     # wait for the first finished chunk
            if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
        for _ in range(2):                     # kill every worker, twice over
            try:
                pids = list(watcher.run(os.getpid).values())
            except Exception:                  # noqa: BLE001 - workers still restarting
                pids = []
            for pid in pids:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(1.0)

    try:
        t = threading.Thread(target=kill_workers)
        t.start()
        rows, failed = run_sweep(sweep, fmu_dir, tmp_path, scheduler=cluster.scheduler_address,
                                 chunk_size=1, progress=False)
        t.join()
    finally:
        watcher.close()
        cluster.close()
    assert len(killed) >= 2
    assert [int(r["run_id"]) for r in rows] == list(range(12))
    lost = [r for r in rows if r["status"] != "ok"]
    assert all(r["error"].startswith("lost: ") for r in lost)
    assert failed == len(lost) <= 2            # retried: at most the unlucky ones
    serial, _ = run_sweep(sweep, fmu_dir, tmp_path / "serial", scheduler="serial",
                          progress=False)
    for a, b in zip(rows, serial, strict=True):  # the runs that finished are the same runs
        if a["status"] == "ok":
            assert a["peak_x"] == b["peak_x"]
