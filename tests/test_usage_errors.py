"""Usage errors known before the first step: exit 2, one line, no traceback, no run."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import main

from .terminal import foreground, sigint_state

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[1]


def _cases(fmu_dir, tmp):
    garbage = tmp / "garbage.csv"
    garbage.write_bytes(b"\xff\xfe\x00binary\x81")
    words = tmp / "words.csv"
    words.write_text("time,x_b\n0,0\n0.5,abc\n")
    no_its = tmp / "no_its.json"
    gains = json.loads((fmu_dir / "gains.json").read_text())
    no_its.write_text(json.dumps({k: v for k, v in gains.items() if k != "its"}))
    sweep = ["sweep", "--scheduler", "serial", "--fmus", str(fmu_dir), "--out", str(tmp / "s")]
    sim = ["--fmus", str(fmu_dir), "--out", str(tmp / "r.csv")]
    return {
        "sweep --vary plant.nonexistent": (sweep + ["--vary", "plant.nonexistent=1,2"],
                                           r"plant\.nonexistent: no such variable"),
        "sweep --controller bogus": (sweep + ["--controller", "bogus"],
                                     r"'bogus' is neither one of the project's controllers "
                                     r"\(noninteracting, its, paper-noninteracting, "
                                     r"paper-its, none\) nor an FMU file"),
        "sweep --set plant.m=-1": (sweep + ["--set", "plant.m=-1"],
                                   r"instance 'plant' refused the sweep's shared start values "
                                   r"before any run: setReal: m = -1.0 is out of range"),
        "simulate --set plant.m=-1": (["simulate", "paper-steps", "--set", "plant.m=-1", *sim],
                                      r"refused before the first step: .*m = -1.0 is out of "
                                      r"range; expected > 0"),
        "simulate --step 1e-3": (["simulate", "paper-steps", "--step", "1e-3", *sim],
                                 r"--step 0.001 s is above controller.max_step = 0\.000\d+ s"),
        "simulate table, binary file": (["simulate", "table", "--file", str(garbage), *sim],
                                        r"is not a UTF-8 CSV text file"),
        "simulate table, words": (["simulate", "table", "--file", str(words), *sim],
                                  r"holds a non-numeric value"),
        "build --gains without its": (["build", "--gains", str(no_its), "--out",
                                       str(tmp / "b")],
                                      r"lacks the gain set\(s\) \['its'\] that the controller "
                                      r"FMUs bake"),
    }


CASES = ["sweep --vary plant.nonexistent", "sweep --controller bogus", "sweep --set plant.m=-1",
         "simulate --set plant.m=-1", "simulate --step 1e-3", "simulate table, binary file",
         "simulate table, words", "build --gains without its"]


@pytest.mark.parametrize("case", CASES)
def test_usage_errors_exit_2_with_one_line_before_any_run(fmu_dir, tmp_path, capsys, case):
    argv, match = _cases(fmu_dir, tmp_path)[case]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(match, lines[0]), lines[0]
    assert "Traceback" not in err and out == ""
    # nothing ran: no results, no sweep table, no FMU built
    assert not (tmp_path / "r.csv").exists() and not (tmp_path / "s" / "runs.csv").exists()
    assert not list((tmp_path / "b").glob("*.fmu")) if (tmp_path / "b").exists() else True


def test_build_fmus_script_with_binary_gains(tmp_path):
    """``build_fmus.py --gains garbage.json`` of binary bytes: one line, exit 2."""
    g = tmp_path / "garbage.json"
    g.write_bytes(b"\xff\xfe\x81\x00garbage")
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--gains", str(g),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "UnicodeDecodeError" in r.stderr
    assert re.fullmatch(r"error: --gains .*garbage.json': cannot read gains file: not JSON "
                        r"text \(UnicodeDecodeError at byte 0\); expected the gains.json of "
                        r"`cosim design`\n", r.stderr), r.stderr


def test_empty_read_only_fmu_folder_is_a_usage_error(tmp_path, capsys):
    """``simulate --fmus`` on an empty folder that cannot be written: no PermissionError
    on .build.lock, a line saying so."""
    if os.geteuid() == 0:
        ro = Path("/sys")          # root writes through permission bits; sysfs takes no file
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
    code = main(["simulate", "paper-steps", "--fmus", str(ro), "--out", str(tmp_path / "r.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert re.fullmatch(rf"error: --fmus '{re.escape(str(ro))}' lacks AvisPlant.fmu, .* and "
                        r"cannot be written to build them \(permission denied\); .*\n", err)


@pytest.mark.slow
def test_ctrl_c_on_a_sweep(fmu_dir, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while dask
    workers run: no traceback, no dask warnings, one line with the --resume hint, 130."""
    out = tmp_path / "s"
    p = foreground([sys.executable, "-m", "cosim", "sweep", "--vary",
                    "plant.m=" + ",".join(str(250 + 10 * i) for i in range(12)),
                    "--stop", "40", "--fmus", str(fmu_dir), "--out", str(out),
                    "--workers", "2", "--chunk", "1", "--no-plot"],
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        csv = out / "runs.csv"
        if csv.exists() and len(csv.read_text().splitlines()) >= 3:   # two runs done
            break
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()
    state = sigint_state(p.pid)               # what the child does with it, when sent
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=300)
    assert p.returncode == 130, (state, stderr)
    assert "Traceback" not in stderr and "CancelledError" not in stderr, stderr
    assert "WARNING" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    [hint] = [ln for ln in stderr.splitlines() if ln.startswith("interrupted: ")]
    assert re.fullmatch(rf"interrupted: \d+ of 12 runs are in {re.escape(str(out))}/runs.csv; "
                        rf"`cosim sweep --resume --out {re.escape(str(out))}` runs the other "
                        r"\d+", hint)
