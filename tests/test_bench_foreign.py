"""The bench with controllers written apart from the project, as plain pythonfmu FMUs.

The controllers live in ``tests/foreign`` and import nothing of the project. They run
in a subprocess: they carry pythonfmu's own binary, whose exit-time code this test
process should not depend on.
"""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FOREIGN = Path(__file__).parent / "foreign"
#: A short bench: one attenuation point, a 2 s VC run (the full one is the same code).
REQUIREMENTS = """[attenuation]
frequencies_hz = [2.0]
min_dB = [10.0]
axes = ["z"]
[vc]
duration_s = 2.0
"""
MAPPING = "[signals]\n" + "".join(
    f'd_{a} = {{ name = "pos_{a}_mm", scale = 1000.0 }}\n'
    f's_{a} = {{ name = "vel_{a}_mm_s", scale = 1000.0 }}\n'
    f'f_{a} = {{ name = "F_{a}_kN", scale = 0.001 }}\n'
    for a in ("x1", "x2", "y1", "y2", "z1", "z2", "z3", "z4"))


def _build(script, folder: Path, renamed=False, files=()) -> Path:
    """Build ``tests/foreign/<script>`` with pythonfmu's own builder, as its author would."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (FOREIGN / script).read_text()
    if renamed:
        text = text.replace("RENAMED = False", "RENAMED = True")
    (folder / script).write_text(text)
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(folder / script),
           "-d", str(folder)] + [str(f) for f in files]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    [fmu] = [p for p in folder.glob("*.fmu")]
    return fmu


def _bench(fmu, fmu_dir, out, *extra):
    req = out.parent / "req.toml"
    req.write_text(REQUIREMENTS)
    return subprocess.run([sys.executable, "-m", "cosim", "bench", str(fmu), "--fmus",
                           str(fmu_dir), "--requirements", str(req), "--out", str(out),
                           *extra], capture_output=True, text=True, timeout=900)


def _rows(report: Path) -> list[list[str]]:
    """The requirement rows of report.md: scenario, requirement, value, limit, result."""
    rows, scenario = [], None
    for line in report.read_text().splitlines():
        if line.startswith("## "):
            scenario = line[3:]
        elif scenario in ("paper-steps", "positioning", "sine", "vc") and \
                line.startswith("| ") and not line.startswith("| requirement"):
            rows.append([scenario] + [c.strip() for c in line.strip("|").split("|")])
    return rows


def _trajectory(pairs, fmu_dir, rise=0.02):
    """Run the bench's paper-steps system for each (fmu, mapping, interface), each in a
    subprocess of its own (two pythonfmu FMUs built from one script share a module
    name, so one process would run both with the first one's code); return their pose
    columns."""
    if len(pairs) > 1:
        return [x for p in pairs for x in _trajectory([p], fmu_dir, rise)]
    code = f"""
import json, sys
import numpy as np
from cosim.apps.bench import _Harness, resolve_interface
from cosim.run.master import Master
out = []
for fmu, mapping, variant in {pairs!r}:
    iface = resolve_interface(fmu, mapping, variant)
    h = _Harness(fmu, {str(fmu_dir)!r}, iface, {{"plant": {{}}, "controller": {{}},
                 "ground": {{}}}}, 2.5e-4)
    spec = h.system("paper-steps", rise_time={rise!r})
    spec.record = ["plant." + a for a in ("x", "y", "z", "phi_x", "phi_y", "phi_z")]
    res = Master(spec).run()
    out.append(np.column_stack([res[c] for c in spec.record]).tolist())
json.dump(out, sys.stdout)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    import numpy as np
    return [np.array(x) for x in json.loads(r.stdout)]


@pytest.fixture(scope="module")
def pd_bench(fmu_dir, tmp_path_factory):
    """The co-located PD controller, our names: the full bench, once."""
    base = tmp_path_factory.mktemp("pd")
    fmu = _build("colocated_pd.py", base / "build")
    r = _bench(fmu, fmu_dir, base / "out")
    return fmu, base / "out", r


def test_a_foreign_controller_gets_a_complete_report(pd_bench):
    """Sensors in, forces out, no ground or reference inputs: it runs the bench, is
    stable, and gets a verdict or 'not applicable' for every requirement."""
    fmu, out, r = pd_bench
    assert r.returncode in (0, 1), r.stderr[-3000:]          # a verdict, not a usage error
    rows = _rows(out / "report.md")
    assert len(rows) >= 8
    assert all(row[4] in ("pass", "FAIL", "n/a") for row in rows), rows
    verdicts = {(row[1], row[0]): row[4] for row in rows}
    assert verdicts[("stability: bounded pose", "paper-steps")] == "pass"
    assert verdicts[("stability: bounded pose", "vc")] == "pass"
    [na] = [row for row in rows if row[4] == "n/a"]
    assert na[0] == "positioning" and na[2] == "the controller has no reference input r_x"
    text = (out / "report.md").read_text()
    assert "Variant sensors." in text
    assert "Signals the controller does not read: x_b, y_b, z_b, phi_xb" in text
    assert "r_x, r_y, r_z, r_phi_x, r_phi_y, r_phi_z." in text
    assert "| d_x1 | d_x1 | 1 | m |" in text
    # the exit code follows the applicable requirements only
    failed = [row for row in rows if row[4] == "FAIL"]
    assert r.returncode == (1 if failed else 0)


def test_renamed_controller_in_mm_and_kN_through_a_mapping(pd_bench, fmu_dir, tmp_path):
    """The same controller with its own names, positions in mm and forces in kN: with a
    mapping file it gets the same report, and the same trajectory to round-off."""
    fmu, out, _ = pd_bench
    renamed = _build("colocated_pd.py", tmp_path / "build", renamed=True)
    plain = _bench(renamed, fmu_dir, tmp_path / "refused")
    assert plain.returncode == 2
    assert "missing input d_x1 [m]" in plain.stderr
    (tmp_path / "map.toml").write_text(MAPPING)
    r = _bench(renamed, fmu_dir, tmp_path / "out", "--map", str(tmp_path / "map.toml"))
    assert r.returncode in (0, 1), r.stderr[-3000:]
    assert _rows(tmp_path / "out" / "report.md") == _rows(out / "report.md")
    text = (tmp_path / "out" / "report.md").read_text()
    assert f"| interface | sensors, mapping {tmp_path / 'map.toml'} |" in text
    assert "| d_x1 | pos_x1_mm | 1000 | m |" in text and "| f_z4 | F_z4_kN | 0.001 | N |" in text
    a, b = _trajectory([(str(fmu), None, "auto"),
                        (str(renamed), str(tmp_path / "map.toml"), "auto")], fmu_dir)
    # scaling by 1000 and 1e-3 rounds at 1e-16 per operation; the loop is stable, so the
    # difference stays at round-off of the peak over the 7 s
    assert abs(a - b).max() <= 1e-12 * abs(a).max()
    assert abs(a).max() > 1e-3


def test_a_modal_controller_runs_through_R_and_Ba(fmu_dir, tmp_path):
    """Our noninteracting law written in the paper's coordinates (pose and rate in,
    generalised forces out): the bench forms its inputs by R⁺ and its forces by Ba⁺,
    and the trajectory is our controller FMU's."""
    gains = json.loads((fmu_dir / "gains.json").read_text())["noninteracting"]
    files = tmp_path / "modal_gains.json"
    files.write_text(json.dumps({k: gains[k] for k in ("F", "G", "Kff")}))
    modal = _build("modal_law.py", tmp_path / "build", files=[files])
    ours = fmu_dir / "NoninteractingController.fmu"
    a, b = _trajectory([(str(ours), None, "auto"), (str(modal), None, "auto")], fmu_dir)
    # the same law with the products in another order (R⁺ and Ba⁺ applied apart, not
    # folded into the gains): round-off of the peak (2e-5: feedforward isolates the
    # steps, so the peak is small but well above round-off)
    assert abs(a - b).max() <= 1e-10 * abs(a).max()
    assert abs(a).max() > 1e-6
    r = _bench(modal, fmu_dir, tmp_path / "out", "--scenarios", "paper-steps,positioning")
    text = (tmp_path / "out" / "report.md").read_text()
    assert "Variant modal (pose and rate formed by R⁺" in text, r.stderr[-2000:]
    assert not [row for row in _rows(tmp_path / "out" / "report.md") if row[4] == "n/a"]
    assert r.returncode == 0, text


def test_print_interface_and_template(tmp_path):
    r = subprocess.run([sys.executable, "-m", "cosim", "bench", "--print-interface"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0
    for sig in ("d_x1", "s_z4", "f_x1", "x_b", "omega_zb", "r_phi_z", "tau_z", "omega_z"):
        assert f"| `{sig}` |" in r.stdout
    assert "## Frame, units and signs" in r.stdout and "## Mapping file" in r.stdout
    doc = (Path(__file__).parents[1] / "docs" / "interface.md").read_text()
    assert r.stdout.strip() in doc          # the document carries the same text
    t = tmp_path / "map.toml"
    r = subprocess.run([sys.executable, "-m", "cosim", "bench", "--print-interface",
                        "--template", str(t)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and t.is_file()
    from cosim.apps.bench_interface import SIGNALS, load_mapping
    assert set(load_mapping(t)) == set(SIGNALS)
    assert re.search(r'^d_x1 = \{ name = "d_x1", scale = 1.0 \}', t.read_text(), re.M)
    shutil.rmtree(tmp_path, ignore_errors=True)
