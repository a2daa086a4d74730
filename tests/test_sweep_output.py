"""A sweep a study can be read from: units and meanings, one attenuation sign, the summary,
the spread figure, the study's merge, resume from the folder alone, and re-running a row."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main

from .terminal import foreground, sigint_state

pytestmark = [pytest.mark.integration, pytest.mark.slow]
DOCS = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def swept(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    assert main(["sweep", "--vary", "plant.m=250,288,340", "--controller", "noninteracting,its",
                 "--stop", "2", "--rise-time", "0.02", "--scheduler", "serial",
                 "--trajectories", "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    return out


def test_every_column_has_its_unit_and_meaning(swept):
    import pyarrow.parquet as pq
    schema = pq.read_schema(swept / "runs.parquet")
    units = {f.name: f.metadata[b"unit"].decode() for f in schema}
    meaning = {f.name: f.metadata[b"description"].decode() for f in schema}
    assert all(meaning.values()) and list(units) == list(_rows(swept / "runs.csv")[0])
    assert units["plant.m"] == "kg" and "sprung mass" in meaning["plant.m"]
    assert units["peak_phi_y"] == "rad" and units["attenuation_dB"] == "dB"
    assert "ideal steps" in meaning["cross_axis_ratio"] and "rise" in meaning["cross_axis_ratio"]
    meta = schema.metadata
    left = json.loads(meta[b"left_out"])
    assert set(left) == {"vc_band_max", "vc_class"} and "vc scenario" in left["vc_class"]
    assert "vc_class" not in units                    # left out, not left empty
    assert json.loads(meta[b"sweep"])["vary"] == {"plant.m": [250.0, 288.0, 340.0]}
    # the docs' columns table is the code's
    from cosim.apps.sweep_output import columns_markdown
    assert columns_markdown() in DOCS.read_text()


def test_attenuation_has_the_bench_sign_and_the_closed_form(swept):
    """attenuation_dB = 20 log10(step / peak x in the 1-2 s window), from the trajectory."""
    for r in _rows(swept / "runs.csv"):
        traj = np.genfromtxt(swept / "trajectories" / f"run_{int(r['run_id']):05d}.csv",
                             delimiter=",", names=True, deletechars="")
        t, x = traj["time"], traj["plant.x"]
        peak = np.abs(x[(t >= 1.0) & (t < 2.0)]).max()
        np.testing.assert_allclose(float(r["attenuation_dB"]), 20 * np.log10(0.01 / peak),
                                   rtol=1e-12)
        assert float(r["attenuation_dB"]) > 20        # the table moves far less than 0.01 m


def test_summary_and_spread(swept):
    rows = _rows(swept / "runs.csv")
    summary = {(s["controller"], s["metric"]): s for s in _rows(swept / "summary.csv")}
    for ctrl in ("noninteracting", "its"):
        mine = [r for r in rows if r["controller"] == ctrl]
        for metric, worst in (("peak_x", np.argmax), ("attenuation_dB", np.argmin),
                              ("cross_axis_ratio", np.argmax)):
            v = np.array([float(r[metric]) for r in mine])
            s = summary[(ctrl, metric)]
            assert (float(s["min"]), float(s["median"]), float(s["max"])) == \
                (v.min(), np.median(v), v.max())
            assert int(s["worst_run_id"]) == int(mine[int(worst(v))]["run_id"])
            assert s["runs"] == "3" and s["failed"] == "0"
    md = (swept / "summary.md").read_text()
    assert "| its | cross_axis_ratio | m/m, rad/m | 3 | 0 |" in md
    assert "cosim sweep --rerun DIR RUN_ID" in md
    png = (swept / "spread.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_rerun_a_row_bit_for_bit(swept, capsys):
    assert main(["sweep", "--rerun", str(swept), "4"]) == 0
    assert "run 4 again: its 15 parameters and metrics equal its row bit for bit" in \
        capsys.readouterr().out
    a = (swept / "rerun_00004.csv").read_bytes()
    assert a == (swept / "trajectories" / "run_00004.csv").read_bytes()
    # a row that does not hold what the run gives is said to differ
    rows = _rows(swept / "runs.csv")
    (swept / "runs.csv").rename(swept / "runs.keep")
    try:
        rows[4]["peak_x"] = repr(float(rows[4]["peak_x"]) * (1 + 1e-15))
        with open(swept / "runs.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        assert main(["sweep", "--rerun", str(swept), "4"]) == 1
        assert "run 4 differs from its row: peak_x:" in capsys.readouterr().err
    finally:
        (swept / "runs.keep").replace(swept / "runs.csv")
    assert main(["sweep", "--rerun", str(swept), "6"]) == 2


def test_the_study_merges_an_explicit_sample(fmu_dir, tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["sweep", "--study", "robustness", "--sample", "plant.m=uniform:250:350",
                 "--runs", "2", "--stop", "0.6", "--scheduler", "serial", "--no-plot",
                 "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "--study robustness: plant.m drawn uniform:250:350 as --sample asks" in said
    d = json.loads((out / "sweep.json").read_text())
    assert d["sample"]["plant.m"] == ["uniform", 250.0, 350.0]
    assert d["sample"]["plant.Jxx"][0] == "uniform" and d["study"] == "robustness"
    assert d["scenario_kwargs"]["stop"] == 0.6 and d["scenario_kwargs"]["rise_time"] == 0.02
    ms = [float(r["plant.m"]) for r in _rows(out / "runs.csv")]
    assert len(ms) == 4 and all(250 <= m <= 350 for m in ms)
    assert main(["sweep", "--study", "robustness", "--scenario", "sine", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path / "x")]) == 2
    assert "--study robustness runs paper-steps; --scenario sine cannot be merged" in \
        capsys.readouterr().err


VARY = "plant.m=" + ",".join(str(250 + 10 * i) for i in range(10))
# runs long enough (160 000 native steps, a few tenths of a second each) that a SIGINT
# after the second lands while the others still run
LONG = "40"


def test_resume_from_the_folder_alone_after_sigint(fmu_dir, tmp_path, capsys):
    """Interrupted by SIGINT midway, `sweep --resume --out DIR` alone completes it; the
    tables equal those of an uninterrupted sweep, byte for byte."""
    out = tmp_path / "int"
    p = foreground([sys.executable, "-m", "cosim", "sweep", "--vary", VARY, "--stop", LONG,
                    "--fmus", str(fmu_dir), "--out", str(out), "--workers", "2", "--chunk",
                    "1", "--no-plot"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                   text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        if (out / "runs.csv").exists() and len((out / "runs.csv").read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    state = sigint_state(p.pid)               # what the child does with it, when sent
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, (state, err)
    kept = len(_rows(out / "runs.csv"))
    assert 2 <= kept < 10, kept                            # interrupted midway
    assert not (out / "runs.parquet").exists()
    # options that disagree are refused, with the differences, before anything is built
    empty = tmp_path / "empty"
    assert main(["sweep", "--resume", "--out", str(out), "--stop", "2", "--seed", "3",
                 "--fmus", str(empty)]) == 2
    assert ("the options given differ from the sweep in sweep.json (seed: 0 there, 3 here; "
            "stop: 40.0 there, 2.0 here)") in capsys.readouterr().err
    assert not empty.exists()
    assert main(["sweep", "--resume", "--out", str(out), "--no-plot"]) == 0
    ref = tmp_path / "ref"
    assert main(["sweep", "--vary", VARY, "--stop", LONG, "--fmus", str(fmu_dir),
                 "--out", str(ref), "--scheduler", "serial", "--no-plot"]) == 0
    for name in ("runs.csv", "runs.parquet", "summary.csv", "summary.md", "sweep.json"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
