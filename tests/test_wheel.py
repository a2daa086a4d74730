"""A non-editable install (a wheel) builds the FMUs and runs the demo, outside the checkout."""

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


def _source_copy(dest: Path) -> Path:
    """The checkout's files (tracked and new, not ignored), without build outputs."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _members(fmu: Path) -> dict:
    """An FMU's files, but for what each build makes new (the GUID and the date)."""
    with zipfile.ZipFile(fmu) as z:
        files = {n: z.read(n) for n in z.namelist() if n != "resources/guid.txt"}
    files["modelDescription.xml"] = re.sub(rb'(guid|generationDateAndTime)="[^"]*"', rb"\1",
                                           files["modelDescription.xml"])
    return files


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_installed_wheel_builds_fmus_and_runs_the_demo(tmp_path):
    src = _source_copy(tmp_path / "src")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    # the dependencies come from this environment (a .pth line adds its site-packages,
    # where the project itself is only an editable link, which a .pth line does not
    # follow); the project is installed from its source as a wheel, not editable
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True,
                          check=True).stdout.strip()
    Path(site, "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    pip = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", str(src)],
                         capture_output=True, text=True, timeout=600)
    assert pip.returncode == 0, pip.stdout[-3000:] + pip.stderr[-3000:]
    shutil.rmtree(src)                               # nothing may come from the source
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}

    def run(*args, timeout=900):
        r = subprocess.run([str(py), "-m", "cosim", *args], cwd=work, env=env,
                           capture_output=True, text=True, timeout=timeout)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        return r

    where = subprocess.run([str(py), "-c", "import cosim; print(cosim.__file__)"], cwd=work,
                           env=env, capture_output=True, text=True, check=True).stdout
    assert where.startswith(site), where              # the installed copy, not the checkout
    run("demo", "--out", "demo")
    for name in ("gains.json", "design.md", "fig4_cosim_rise20ms.png", "summary.md"):
        assert (work / "demo" / name).is_file(), name
    # the demo's design, built again by the build command (a second design would test
    # nothing the demo did not)
    run("build", "--out", "fmus", "--gains", "demo/gains.json")
    for name in ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController"):
        assert _members(work / "fmus" / f"{name}.fmu") == \
            _members(work / "demo" / "fmus" / f"{name}.fmu"), name
    run("simulate", "paper-steps", "--stop", "1.2", "--fmus", "fmus", "--out", "r.csv")
    assert (work / "r.csv").read_text().startswith("time,")
