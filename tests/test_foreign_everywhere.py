"""Your controller everywhere: a controller FMU built apart from the project runs through
simulate and sweep as it does through the bench (its mapping, on every worker)."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from tests.test_bench_foreign import MAPPING, _build

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _cosim(*argv, cwd=None):
    # in a subprocess: these FMUs carry pythonfmu's own binary (see test_bench_foreign)
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, timeout=900)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def pd_fmu(tmp_path_factory):
    return _build("colocated_pd.py", tmp_path_factory.mktemp("pd"))


def test_simulate_a_foreign_controller(pd_fmu, fmu_dir, tmp_path):
    out = tmp_path / "pd.csv"
    r = _cosim("simulate", "paper-steps", "--controller", pd_fmu, "--stop", "2", "--fmus",
               fmu_dir, "--out", out, "--metrics", tmp_path / "m.json")
    assert r.returncode == 0, r.stderr[-3000:]
    header = out.read_text().splitlines()[0].split(",")
    assert header[0] == "time"
    assert [c for c in header if c.startswith("controller.")] == [
        f"controller.f_{a}" for a in ("x1", "x2", "y1", "y2", "z1", "z2", "z3", "z4")]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (8001, len(header)) and np.isfinite(data).all()
    # the PD pushes back: the controller's x forces oppose the plate's x motion
    col = {c: data[:, i] for i, c in enumerate(header)}
    assert np.abs(col["plant.x"]).max() > 1e-4
    assert np.corrcoef(col["controller.f_x1"], col["plant.x"])[0, 1] < -0.5
    # the metrics name it by its path
    import json
    assert json.loads((tmp_path / "m.json").read_text())["controller"] == str(pd_fmu.resolve())


def test_sweep_a_foreign_controller_over_the_mass(pd_fmu, fmu_dir, tmp_path):
    """Done when of issue 27: plant.m uniform 250-350, 8 runs, no failed row (on dask
    workers), and the renamed controller in mm and kN, mapped, gives the same rows."""
    out = tmp_path / "pd"
    r = _cosim("sweep", "--controller", pd_fmu, "--sample", "plant.m=uniform:250:350",
               "--runs", "8", "--stop", "1.5", "--workers", "2", "--fmus", fmu_dir,
               "--out", out, "--no-plot")
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _rows(out / "runs.csv")
    assert len(rows) == 8 and all(row["status"] == "ok" for row in rows)
    m = np.array([float(row["plant.m"]) for row in rows])
    assert ((250 <= m) & (m <= 350)).all() and len(set(m)) == 8
    peak = np.array([float(row["peak_x"]) for row in rows])
    assert np.corrcoef(m, peak)[0, 1] > 0.9        # a heavier plate, a larger x peak
    renamed = _build("colocated_pd.py", tmp_path / "renamed", renamed=True)
    (tmp_path / "map.toml").write_text(MAPPING)
    r = _cosim("sweep", "--controller", renamed, "--map", tmp_path / "map.toml", "--sample",
               "plant.m=uniform:250:350", "--runs", "8", "--stop", "1.5", "--workers", "2",
               "--fmus", fmu_dir, "--out", tmp_path / "mapped", "--no-plot")
    assert r.returncode == 0, r.stderr[-3000:]
    mapped = _rows(tmp_path / "mapped" / "runs.csv")
    assert all(row["status"] == "ok" for row in mapped)
    for a, b in zip(rows, mapped, strict=True):
        assert a["plant.m"] == b["plant.m"]
        # scaling by 1000 and 1e-3 rounds at 1e-16 per operation (test_bench_foreign)
        np.testing.assert_allclose(float(b["peak_x"]), float(a["peak_x"]), rtol=1e-10)
        np.testing.assert_allclose(float(b["attenuation_dB"]), float(a["attenuation_dB"]),
                                   rtol=1e-10)
    # without the mapping it does not fit: a usage error before any run
    r = _cosim("sweep", "--controller", renamed, "--fmus", fmu_dir, "--out", tmp_path / "no")
    assert r.returncode == 2 and "missing input d_x1 [m]" in r.stderr
    assert not (tmp_path / "no" / "runs.csv").exists()


def test_no_command_builds_into_the_folder_of_ones_own_fmu(pd_fmu, tmp_path):
    for argv in (["simulate", "paper-steps"], ["sweep"], ["bench"]):
        r = _cosim(*argv, "--controller", pd_fmu, "--fmus", pd_fmu.parent,
                   "--out", tmp_path / "o")
        assert r.returncode == 2, (argv, r.stderr[-2000:])
        assert "is the folder of the controller ColocatedPD.fmu" in r.stderr, r.stderr
    assert sorted(p.name for p in pd_fmu.parent.glob("*.fmu")) == ["ColocatedPD.fmu"]


def test_bench_takes_a_name_or_an_fmu_as_controller(fmu_dir, tmp_path):
    r = _cosim("bench", "--controller", "its", "--scenarios", "paper-steps", "--no-faults",
               "--fmus", fmu_dir, "--out", tmp_path / "b")
    assert r.returncode in (0, 1), r.stderr[-3000:]
    assert "ItsController.fmu" in (tmp_path / "b" / "report.md").read_text()
    r = _cosim("bench", fmu_dir / "ItsController.fmu", "--controller", "noninteracting",
               "--fmus", fmu_dir, "--out", tmp_path / "c")
    assert r.returncode == 2 and "name two controllers; give one" in r.stderr
