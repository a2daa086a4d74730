"""The Python API for notebooks (docs/api.md): the three-line route, run from the page."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.integration
DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _three_lines() -> str:
    text = DOC.read_text()
    section = text[text.index("## Three lines"):]
    [block] = re.findall(r"```python\n(.*?)```", section, re.S)[:1]
    return block


def test_the_page_holds_three_lines():
    lines = [ln for ln in _three_lines().splitlines() if ln.strip()]
    assert len(lines) == 3 and lines[-1].startswith("df = res.to_pandas()")


def test_the_readme_shows_the_same_three_lines():
    """The README's notebook example is the page's block, which the next test runs."""
    readme = (DOC.parents[1] / "README.md").read_text()
    section = readme[readme.index("From a notebook:"):]
    [block] = re.findall(r"```python\n(.*?)```", section, re.S)[:1]
    assert block == _three_lines()


def test_the_three_lines_run_as_written(fmu_dir, tmp_path):
    """The page's block, in a fresh process in an empty folder that has the demo's FMUs
    (demo-output/fmus) and nothing else: the default folder is found, the start value
    in the command line's form reaches the FMU, and the run is the direct one."""
    (tmp_path / "demo-output").mkdir()
    (tmp_path / "demo-output" / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    env = {k: v for k, v in os.environ.items() if k != "AVIS_FMUS"}
    code = _three_lines().replace("df = res.to_pandas()", "") + (
        "import json, sys\n"
        "json.dump({'m': res.start_values['plant.m'], 'x': res['plant.x'].tolist(),\n"
        "           'cols': res.columns}, sys.stdout)\n"
        "print()\n"
        "df = res.to_pandas()\n"
        "print('PANDAS', list(df.columns) == res.columns, len(df) == len(res.data))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    import json
    first = r.stdout.splitlines()[0] if r.stdout else ""
    assert first.startswith("{"), r.stderr[-3000:]
    got = json.loads(first)
    assert got["m"] == 300.0 and got["cols"][0] == "time"
    from cosim.run.master import simulate
    from cosim.run.scenarios import scenario
    direct = simulate(scenario("paper-steps", fmu_dir, "its", stop=2.0,
                               plant_start={"m": 300}))
    np.testing.assert_array_equal(got["x"], direct["plant.x"])   # the same run, bit for bit
    assert not (tmp_path / "build").exists()          # nothing was built: the demo's FMUs
    assert r.returncode == 0, r.stderr[-3000:]
    assert "PANDAS True True" in r.stdout


def test_scenario_takes_the_command_lines_forms(fmu_dir):
    from cosim import scenario
    a = scenario("sine", "none", fmus=fmu_dir, start=["plant.m=300", "ground.seed=2"],
                 freq=2.0)
    b = scenario("sine", "none", fmus=fmu_dir, start={"plant.m": "300", "ground.seed": "2"},
                 freq=2.0)
    assert a == b
    inst = {i.name: i.start_values for i in a.instances}
    assert inst["plant"] == {"m": "300"} and inst["ground"]["seed"] == "2"
    assert inst["ground"]["frequency[3]"] == 2.0
    from cosim.core.errors import ParameterError
    from cosim.run.scenarios import scenario as build_only  # finds, never builds
    with pytest.raises(ParameterError, match=r"the FMU folder '.*nowhere' lacks AvisPlant.fmu, "
                                             r"GroundVibration.fmu"):
        build_only("sine", fmu_dir / "nowhere")
    with pytest.raises(ValueError, match=r"unknown instance\(s\) \['plnt'\]"):
        scenario("sine", fmus=fmu_dir, start={"plnt.m": 1})
