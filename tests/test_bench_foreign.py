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
#: A short bench: one attenuation point, one 2 s VC run, a short broadband run (the full
#: one is the same code).
REQUIREMENTS = """[attenuation]
frequencies_hz = [2.0]
min_dB = [10.0]
axes = ["z"]
[vc]
duration_s = 2.0
seeds = 1
[transmissibility]
duration_s = 8.0
segment_s = 2.0
passive_settle_s = 4.0
"""
#: The rows of that bench, for every controller: paper-steps 4, positioning 3, sine 2,
#: transmissibility 1, vc 2, real time 1.
N_ROWS = 13
SCENARIO_HEADINGS = ("paper-steps", "positioning", "sine", "transmissibility", "vc",
                     "real time")
MAPPING = "[signals]\n" + "".join(
    f'd_{a} = {{ name = "pos_{a}_mm", scale = 1000.0 }}\n'
    f's_{a} = {{ name = "vel_{a}_mm_s", scale = 1000.0 }}\n'
    f'f_{a} = {{ name = "F_{a}_kN", scale = 0.001 }}\n'
    for a in ("x1", "x2", "y1", "y2", "z1", "z2", "z3", "z4"))


def _build(script, folder: Path, renamed=False, files=(), nan_from=None, sleep_s=None) -> Path:
    """Build ``tests/foreign/<script>`` with pythonfmu's own builder, as its author would
    (``renamed``, ``nan_from`` and ``sleep_s`` switch the PD's variants)."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (FOREIGN / script).read_text()
    if renamed:
        text = text.replace("RENAMED = False", "RENAMED = True")
    if nan_from is not None:
        text = text.replace("NAN_FROM = -1.0", f"NAN_FROM = {nan_from!r}")
    if sleep_s is not None:
        text = text.replace("SLEEP_S = 0.0", f"SLEEP_S = {sleep_s!r}")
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
        elif scenario in SCENARIO_HEADINGS and \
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
from cosim.apps.bench import resolve_interface
from cosim.apps.bench_harness import Harness
from cosim.run.master import Master
out = []
for fmu, mapping, variant in {pairs!r}:
    iface = resolve_interface(fmu, mapping, variant)
    h = Harness(fmu, {str(fmu_dir)!r}, iface, {{"plant": {{}}, "controller": {{}},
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
    assert len(rows) == N_ROWS, rows
    assert all(row[4] in ("pass", "FAIL", "n/a") for row in rows), rows
    verdicts = {(row[1], row[0]): row[4] for row in rows}
    assert verdicts[("stability: bounded pose", "paper-steps")] == "pass"
    assert verdicts[("stability: bounded pose (every seed)", "vc")] == "pass"
    na = [row for row in rows if row[4] == "n/a"]
    assert [r[0] for r in na] == ["positioning"] * 3 + ["real time"]
    assert all(r[2] == "the controller has no reference input r_x" for r in na[:3])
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
    def judged(report):          # the compute-time figures of the real-time row vary
        return [row for row in _rows(report) if row[0] != "real time"]
    assert judged(tmp_path / "out" / "report.md") == judged(out / "report.md")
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
    rows = _rows(tmp_path / "out" / "report.md")
    assert [row[0] for row in rows if row[4] == "n/a"] == ["real time"]
    # our law, in modal coordinates: it passes as our controller FMU does (the 1 mm
    # reference step asks about 400 N of an actuator)
    assert [row[1] for row in rows if row[4] == "FAIL"] == [], text
    assert r.returncode == 0


def test_a_controller_that_turns_nan_gets_a_complete_report(fmu_dir, tmp_path):
    """The renamed PD, mapped, whose first force output F_x1_kN turns NaN at 2 s: exit 1,
    and a complete report that fails naming that output and the time, with the rows and
    the trajectory up to the failure."""
    import pyarrow.parquet as pq
    fmu = _build("colocated_pd.py", tmp_path / "build", renamed=True, nan_from=2.0)
    (tmp_path / "map.toml").write_text(MAPPING)
    r = _bench(fmu, fmu_dir, tmp_path / "out", "--map", str(tmp_path / "map.toml"),
               "--no-faults")
    assert r.returncode == 1, r.stderr[-3000:]
    rows = _rows(tmp_path / "out" / "report.md")
    assert len(rows) == N_ROWS                       # no row disappears
    verdicts = {(row[0], row[1]): row for row in rows}
    bounded = verdicts[("paper-steps", "stability: bounded pose")]
    assert bounded[4] == "FAIL"
    assert bounded[2] == "stopped at t = 2 s: the controller's output F_x1_kN is not finite " \
                         "(nan)"
    assert "the controller's output F_x1_kN is not finite" in r.stdout
    assert "plant.f_x1" not in r.stdout and "f_x1 = nan" not in r.stdout
    settled = verdicts[("paper-steps", "stability: settled at the end")]
    assert settled[4] == "n/a" and settled[2].startswith("stopped at t = 2 s")
    # the x step's window 1-2 s was recorded whole: judged
    assert verdicts[("paper-steps", "peak cross-axis motion (x ground step, 1-2 s)")][4] \
        in ("pass", "FAIL")
    t = pq.read_table(tmp_path / "out" / "trajectories" / "paper-steps.parquet").column(
        "time").to_numpy()
    assert t[-1] == pytest.approx(2.0 - 2.5e-4) and t.size == 8000


def test_a_controller_too_slow_for_real_time_fails_under_realtime(fmu_dir, tmp_path):
    """The PD sleeping 1.25 ms in each 1 ms step, paced: the real-time row fails with
    the figures on the console (every step late, the last by 7000 x 0.25 ms = 1.75 s or
    more); without --realtime it is n/a with the compute time."""
    fmu = _build("colocated_pd.py", tmp_path / "build", sleep_s=0.00125)
    r = subprocess.run([sys.executable, "-m", "cosim", "bench", str(fmu), "--fmus",
                        str(fmu_dir), "--out", str(tmp_path / "out"), "--scenarios",
                        "paper-steps", "--no-faults", "--step", "0.001", "--realtime"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 1, r.stderr[-3000:]
    line = [x for x in r.stdout.splitlines() if x.startswith("FAIL  real time")]
    assert line, r.stdout
    m = re.search(r"(\d+) of (\d+) steps missed \(([0-9.e-]+)\); worst ([0-9.e+]+) s late",
                  line[0])
    assert m and int(m[2]) == 7001 and int(m[1]) > 0.9 * 7001 and float(m[4]) > 1.7, line
    assert "compute time:" not in r.stdout          # paced: the row is the verdict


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
    groups = {name: g for name, (_, _, g, _) in SIGNALS.items()}
    sensors = {n for n, g in groups.items() if g in ("sensors", "forces", "ground",
                                                       "references")}
    assert set(load_mapping(t)) == sensors               # the default variant's signals
    assert re.search(r'^d_x1 = \{ name = "d_x1", scale = 1.0 \}', t.read_text(), re.M)
    r = subprocess.run([sys.executable, "-m", "cosim", "bench", "--print-interface",
                        "--template", str(t), "--interface", "modal"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0
    modal = {n for n, g in groups.items() if g in ("modal", "generalised", "ground",
                                                     "references")}
    assert set(load_mapping(t)) == modal and "variant modal" in t.read_text()
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_print_interface_states_the_nominal_model():
    """M, K, D, Ba and R in SI units, as a modal-controller designer needs them."""
    from cosim.apps.bench_text import interface_text
    from cosim.core.model import AvisModel
    text = interface_text()
    m = AvisModel()
    for name, A in (("M", m.M), ("K", m.K), ("D", m.D), ("Ba", m.Ba)):
        block = text.split(f"**{name}**")[1].split("**")[0]
        rows = [line.split("|")[2:-1] for line in block.splitlines()
                if line.startswith("| ") and not line.startswith("| |")]
        import numpy as np
        np.testing.assert_allclose(np.array(rows, float), np.asarray(A), rtol=1e-5)
    assert "M ddq + D (dq - dq_b) + K (q - q_b) = Ba f" in text and "`d = R q`" in text
