"""The README's two commands on a fresh clone, with no virtual environment active."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


def _bare_environment() -> dict:
    """The environment of a new shell: no virtual environment, nothing on PYTHONPATH."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "CONDA_PREFIX")}
    # drop every PATH entry that belongs to a virtual environment (this test's own among them)
    keep = [d for d in env.get("PATH", "").split(os.pathsep)
            if d and not (Path(d).parent / "pyvenv.cfg").exists()]
    env["PATH"] = os.pathsep.join(keep)
    return env


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout to clone")
@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_fresh_clone_demo_and_tests(tmp_path):
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    env = _bare_environment()
    assert shutil.which("python3", path=env["PATH"]), "no base python3 on PATH"
    elsewhere = tmp_path / "elsewhere"            # the commands work from any folder
    elsewhere.mkdir()

    demo = subprocess.run([str(clone / "run"), "demo"], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert demo.returncode == 0, demo.stdout[-3000:] + demo.stderr[-3000:]
    out = elsewhere / "demo-output"
    assert f"demo outputs are in {out.resolve()}" in demo.stdout
    # it made its own environment in the clone and used it
    assert (clone / ".venv" / "pyvenv.cfg").exists()
    assert "creating the virtual environment" in demo.stderr
    gains = json.loads((out / "gains.json").read_text())
    assert set(gains) == {"noninteracting", "its", "paper-noninteracting", "paper-its"}
    for name in ("fig3_transmissibility.png", "fig4_cosim_ideal.png", "summary.md",
                 "fmus/AvisPlant.fmu", "fmus/NoninteractingController.fmu"):
        assert (out / name).stat().st_size > 0, name

    quick = ["-q", "-p", "no:cacheprovider", "-m", "not slow and not integration"]
    test = subprocess.run([str(clone / "run"), "test", *quick], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert test.returncode == 0, test.stdout[-3000:] + test.stderr[-3000:]
    assert " passed" in test.stdout and " failed" not in test.stdout
    # the test extras were installed on top of the demo's install
    assert "installing the project" in test.stderr

    again = subprocess.run([str(clone / "run"), "python", "-c",
                            "import sys, cosim, pytest; print(sys.prefix)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "installing" not in again.stderr          # nothing changed: no second install
    assert Path(again.stdout.strip()).resolve() == (clone / ".venv").resolve()
