"""Command line usage errors: bad option values, unusable paths, unknown start values."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("argv, match", [
    (["simulate", "paper-steps", "--stop", "inf"], r"argument --stop: 'inf' is not a positive"),
    (["simulate", "paper-steps", "--step", "-1"], r"argument --step: '-1' is not a positive"),
    (["sweep", "--chunk", "0"], r"argument --chunk: '0' is not a positive integer"),
    (["sweep", "--chunk", "-1"], r"argument --chunk: '-1' is not a positive integer"),
    (["sweep", "--workers", "-1"], r"argument --workers: '-1' is not a positive integer"),
    (["simulate", "paper-steps", "--delay", "-1"],
     r"argument --delay: '-1' is not a non-negative integer"),
])
def test_bad_option_values_are_usage_errors(capsys, argv, match):
    """One line naming the option and the value, exit code 2, before anything runs."""
    import re
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert re.search(match, capsys.readouterr().err)


def _readonly(tmp_path):
    """A folder this process cannot create files in. Root writes through permission
    bits, so for root it is /sys (sysfs: no new files, even for root)."""
    import os
    if os.geteuid() == 0:
        try:
            open("/sys/.avis-probe", "w").close()
        except OSError:
            return Path("/sys")
        os.unlink("/sys/.avis-probe")
        pytest.skip("root, and /sys takes new files here")
    d = tmp_path / "ro"
    d.mkdir(exist_ok=True)
    d.chmod(0o555)
    return d


@pytest.mark.parametrize("case", ["under_a_file", "readonly", "directory", "plot", "ssp",
                                  "fmus", "huge"])
def test_simulate_checks_its_paths_first(fmu_dir, tmp_path, capsys, case):
    (tmp_path / "file.txt").write_text("x")
    args = {"under_a_file": ["--out", str(tmp_path / "file.txt" / "a" / "r.csv")],
            "readonly": ["--out", str(_readonly(tmp_path) / "r.csv")],
            "directory": ["--out", str(tmp_path)],
            "plot": ["--out", str(tmp_path / "r.csv"), "--plot", str(tmp_path / "p.xyz")],
            "ssp": ["--out", str(tmp_path / "r.csv"), "--ssp", str(_readonly(tmp_path) / "s")],
            "fmus": ["--out", str(tmp_path / "r.csv"), "--fmus", str(fmu_dir / "gains.json")],
            # streamed to --out, a run is refused only when the disk lacks room;
            # --metrics holds it in memory as well
            "huge": ["--out", str(tmp_path / "r.csv"), "--step", "1e-7", "--metrics",
                     str(tmp_path / "m.json")]}[case]
    if case != "fmus":
        args += ["--fmus", str(fmu_dir)]
    expect = {"under_a_file": r"--out .*: '.*file.txt' is a file, not a folder",
              "readonly": r"--out .* cannot be written \(permission denied\)",
              "directory": r"--out .* is a folder; expected a file name",
              "plot": r"--plot .*: unknown image format '.xyz'",
              "ssp": r"--ssp .* cannot be written",
              "fmus": r"--fmus .* is a file; expected the folder of the FMUs",
              "huge": r"--step 1e-07 to --stop 7 records 70000001 rows of \d+ values "
                      r"\(\d+\.\d GiB\); record less often with --output-interval"}[case]
    import re
    assert main(["simulate", "paper-steps", *args]) == 2
    assert re.search(expect, capsys.readouterr().err)
    assert not (tmp_path / "r.csv").exists()


def test_simulate_out_creates_its_folders(fmu_dir, tmp_path):
    """``simulate --out a/b/r.csv`` creates a/b (and the metrics' folder too)."""
    out = tmp_path / "a" / "b" / "r.csv"
    assert main(["simulate", "paper-steps", "--stop", "0.01", "--fmus", str(fmu_dir),
                 "--out", str(out), "--metrics", str(tmp_path / "m" / "m.json")]) == 0
    assert len(out.read_text().splitlines()) == 1 + 41 and (tmp_path / "m" / "m.json").is_file()


def test_sweep_and_bench_input_errors(fmu_dir, tmp_path, capsys):
    import re
    cases = [
        (["sweep", "--sample", "plant.m=normal:288:-5", "--scheduler", "serial"],
         r"normal:288:-5 needs a positive standard deviation"),
        (["sweep", "--out", str(fmu_dir / "gains.json")], r"--out .* is a file"),
        (["sweep", "--scheduler", "not a url"], r"--scheduler 'not a url' is not a dask"),
        (["bench", str(fmu_dir / "ItsController.fmu"), "--start", "F[1,1]=abc"],
         r"--start 'F\[1,1\]=abc': expected INSTANCE.VARIABLE=VALUE, for example "
         r"plant.m=300; did you mean controller.F\[1,1\]\?"),
        (["bench", str(fmu_dir / "ItsController.fmu"), "--start", "controller.F[1,1]=abc"],
         r"start values refused: controller.F\[1,1\] = 'abc': expected a real number"),
        (["bench", str(fmu_dir / "ItsController.fmu"), "--requirements",
          str(tmp_path / "none.toml")], r"--requirements .*none.toml' cannot be read"),
    ]
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[stability\nmax_pose = 1\n")
    cases.append((["bench", str(fmu_dir / "ItsController.fmu"), "--requirements",
                   str(bad_toml)], r"is not valid TOML"))
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('[stability]\nmax_pose = "abc"\n')
    cases.append((["bench", str(fmu_dir / "ItsController.fmu"), "--requirements", str(wrong)],
                  r"\[stability\] max_pose = 'abc'; expected a finite number"))
    for argv, match in cases:
        code = main([*argv, "--fmus", str(fmu_dir), *([] if "--out" in argv else
                                                    ["--out", str(tmp_path / "o")])])
        assert code == 2, argv
        assert re.search(match, capsys.readouterr().err), argv


def test_sweep_on_an_unreachable_scheduler_is_a_message(fmu_dir, tmp_path, capsys,
                                                        monkeypatch):
    import cosim.apps.sweep_run as sweep_run
    assert sweep_run.SCHEDULER_TIMEOUT == 10
    monkeypatch.setattr(sweep_run, "SCHEDULER_TIMEOUT", 1)    # the same path, 9 s sooner
    code = main(["sweep", "--scheduler", "tcp://127.0.0.1:1", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path / "o"), "--vary", "plant.m=288", "--stop", "1.01"])
    assert code == 2
    assert "cannot reach a dask scheduler there within 1 s" in capsys.readouterr().err


@pytest.mark.parametrize("content, match", [
    (b"\x00\x01garbage", r"cannot read gains file"),
    (b'{"noninteracting": 3, "its": 4}', r"the entries \['noninteracting', 'its'\] are not"),
    (b"MODEL_M", r"parameter 'm' must be positive, got -1"),
    (b"UNKNOWN", r"unknown parameter\(s\) \['mass'\]"),
])
def test_build_fmus_refuses_bad_gains(fmu_dir, tmp_path, content, match):
    import re
    g = tmp_path / "gains.json"
    data = json.loads((fmu_dir / "gains.json").read_text())
    if content == b"MODEL_M":
        for e in data.values():
            e["model"]["m"] = -1
        content = json.dumps(data).encode()
    elif content == b"UNKNOWN":
        for e in data.values():
            e["model"]["mass"] = 1
        content = json.dumps(data).encode()
    g.write_bytes(content)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "build_fmus.py", "--gains", str(g), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    assert re.search(match, r.stderr), r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert not list(out.glob("*.fmu")) and not (out / "gains.json").exists()


def test_progress_in_a_log_is_plain_lines(fmu_dir, tmp_path, capfd):
    """Without a terminal the co-simulation's progress is a few lines, with no \\r."""
    assert main(["simulate", "paper-steps", "--stop", "1.0", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path / "r.csv")]) == 0
    out, err = capfd.readouterr()
    assert "\r" not in err and "\r" not in out
    lines = [ln for ln in err.splitlines() if ln.startswith("co-simulation:")]
    assert lines[-1].startswith("co-simulation: 4000/4000 steps (100 %)")
    assert 2 <= len(lines) <= 5
    assert f"wrote {tmp_path / 'r.csv'}" in out


def test_simulate_refuses_unknown_start_values_before_the_run(fmu_dir, tmp_path, capsys):
    code = main(["simulate", "paper-steps", "--fmus", str(fmu_dir), "--out",
                 str(tmp_path / "r.csv"), "--set", "plant.mass=300", "--set", "plant.Jx=1",
                 "--set", "controller.force_limt=5", "--set", "ground.seed=x"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: start values refused: ")
    assert "plant.mass: no such variable;" in err
    assert "plant.Jx: no such variable (did you mean plant.Jxx" in err
    assert "controller.force_limt: no such variable (did you mean controller.force_limit?)" \
        in err
    assert "ground.seed = 'x': expected an integer" in err
    assert not (tmp_path / "r.csv").exists()


def test_simulate_set_changes_the_run(fmu_dir, tmp_path):
    """--set reaches the FMU: a heavier plate moves less under the same ground step."""
    import csv

    peaks = []
    for m in ("288", "576"):
        out = tmp_path / f"{m}.csv"
        assert main(["simulate", "paper-steps", "--stop", "1.1", "--controller", "none",
                     "--fmus", str(fmu_dir), "--out", str(out), "--set", f"plant.m={m}"]) == 0
        with out.open() as fh:
            rows = list(csv.DictReader(fh))
        peaks.append(np.abs([float(r["plant.v_x"]) for r in rows]).max())
    assert peaks[1] < peaks[0]


@pytest.mark.parametrize("command", ["sweep", "bench", "build", "design"])
def test_read_only_output_folders_are_refused_first(fmu_dir, tmp_path, capsys, command):
    ro = _readonly(tmp_path) / "out"
    args = {"sweep": ["sweep", "--fmus", str(fmu_dir), "--scheduler", "serial"],
            "bench": ["bench", str(fmu_dir / "ItsController.fmu"), "--fmus", str(fmu_dir)],
            "build": ["build", "--gains", str(fmu_dir / "gains.json")],
            "design": ["design"]}[command]
    assert main([*args, "--out", str(ro)]) == 2
    assert f"--out {str(ro)!r} cannot be written (permission denied)" in capsys.readouterr().err
