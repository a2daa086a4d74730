"""Controller-in-the-loop bench: interface check, requirements, our controllers, broken ones."""

import re

import numpy as np
import pytest

from cosim.apps.bench import BenchError, check_interface, load_requirements, run_bench
from cosim.cli import main
from cosim.run.master import Master
from cosim.run.scenarios import scenario

from .reference import rewrite_fmu

pytestmark = [pytest.mark.integration, pytest.mark.slow]


#: Rows of the default bench, the same for every controller: paper-steps 4, positioning
#: 3, sine 1 + 2 x 4, transmissibility 1, vc 2, real time 1.
N_ROWS = 20


@pytest.fixture(scope="module")
def full_bench(fmu_dir, tmp_path_factory):
    """The default bench of our noninteracting controller, once."""
    out = tmp_path_factory.mktemp("bench")
    return run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, out), out


def test_our_controller_on_the_default_bench(full_bench):
    """Every requirement judged, and all pass: the 1 mm reference step asks about 400 N
    of an actuator (the loop is linear: a tenth of the 0.01 m step's 4 kN)."""
    rep, out = full_bench
    assert len(rep.checks) == N_ROWS
    failed = [c for c in rep.checks if c.passed is False]
    assert failed == []
    [force] = [c for c in rep.checks if c.requirement == "peak actuator force (reference steps)"]
    assert 100.0 < float(force.value.split(" N")[0]) < 1000.0
    [na] = [c for c in rep.checks if c.passed is None]
    assert na.scenario == "real time" and "doStep takes" in na.value
    assert rep.verdict == "PASS"
    text = (out / "report.md").read_text()
    assert text.startswith("# Controller bench: NoninteractingController.fmu — PASS")
    assert '<header class="banner pass"><h1>PASS' in (out / "report.html").read_text()
    assert (out / "bench_paper_steps.png").stat().st_size > 10_000
    _check_html(out / "report.html", rep)
    # the VC chart's controlled curve is what decides the VC requirement
    [vc] = [c for c in rep.checks if c.requirement.startswith("VC class")]
    assert max(rep.vc["controlled"]) == rep.vc["band_max"] == max(rep.vc["levels"])
    assert len(rep.vc["levels"]) == 3 and vc.value.startswith(rep.vc["class"])
    assert rep.vc["passive"] and max(rep.vc["passive"]) > rep.vc["band_max"]
    # every value states its unit
    for c in rep.checks:
        if c.passed is not None and c.scenario != "real time":
            assert re.search(r"\b(m|rad|N|s|dB|µm/s|of the peak)\b", c.value), c


def test_the_bench_writes_every_run_as_a_trajectory(full_bench):
    import pyarrow.parquet as pq
    rep, out = full_bench
    files = sorted((out / "trajectories").glob("*.parquet"))
    assert len(files) == len(rep.outcomes) >= 20
    text = (out / "report.md").read_text()
    for o in rep.outcomes:
        assert f"| {o.label} | trajectories/{o.trajectory.name} |" in text
    table = pq.read_table(out / "trajectories" / "paper-steps.parquet")
    assert table.column_names[0] == "time" and "plant.x" in table.column_names
    assert "controller.f_x1" in table.column_names                  # the force outputs
    t = table.column("time").to_numpy()
    np.testing.assert_allclose(np.diff(t), 2.5e-4, rtol=1e-9)
    assert t[-1] == pytest.approx(7.0)


def test_its_controller_on_the_step_scenarios(fmu_dir, tmp_path):
    rep = run_bench(fmu_dir / "ItsController.fmu", fmu_dir, tmp_path,
                    scenarios=["paper-steps", "positioning"], faults=False)
    verdicts = {c.requirement: c.verdict for c in rep.checks}
    assert verdicts["stability: bounded pose"] == "pass"
    assert verdicts["peak cross-axis motion (x ground step, 1-2 s)"] == "pass"
    assert verdicts["peak actuator force (reference steps)"] == "pass"
    assert len(rep.checks) == 4 + 3 + 1


class _Page:
    """What an HTML page contains, from the standard library's parser."""

    def __init__(self, text):
        from html.parser import HTMLParser
        self.refs, self.images, self.cells = [], [], []
        page = self

        class P(HTMLParser):
            cell = None

            def handle_starttag(self, tag, attrs):
                a = dict(attrs)
                for key in ("src", "href"):
                    if key in a:
                        page.refs.append(a[key])
                if tag == "img":
                    page.images.append(a.get("src", ""))
                if tag == "link" or tag == "script" and "src" in a:
                    page.refs.append(a.get("href") or a.get("src"))
                if tag == "td":
                    self.cell = ""

            def handle_data(self, data):
                if self.cell is not None:
                    self.cell += data

            def handle_endtag(self, tag):
                if tag == "td" and self.cell is not None:
                    page.cells.append(self.cell)
                    self.cell = None

        P().feed(text)


def _check_html(path, rep):
    """One self-contained file: it parses, holds every requirement row and every figure
    as an embedded image, and refers to no other file."""
    import base64

    html5lib = pytest.importorskip("html5lib")
    text = path.read_text()
    parser = html5lib.HTMLParser(strict=True)
    parser.parse(text)                               # raises on a parse error
    page = _Page(text)
    assert page.refs and all(r.startswith("data:") for r in page.refs), page.refs
    assert len(page.images) == len(rep.figures) >= 4
    for src in page.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    for c in rep.checks:
        assert c.requirement in page.cells and c.value in page.cells
    assert "5.3870000000000005" not in text and "0000000001" not in text


def test_report_renders_in_a_headless_browser(fmu_dir, tmp_path):
    import shutil
    import subprocess
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or \
        shutil.which("google-chrome")
    if browser is None:
        pytest.skip("no Chromium on this machine: the headless render is not checked here")
    run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path,
              scenarios=["paper-steps"], faults=False)
    r = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                        "--enable-logging=stderr", "--v=0", "--dump-dom",
                        (tmp_path / "report.html").as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "PASS" in r.stdout, r.stderr[-2000:]
    assert "Uncaught" not in r.stderr and ":ERROR:CONSOLE" not in r.stderr


def test_wrong_signs_fail(fmu_dir, tmp_path, capsys):
    """F[1,1] with the wrong sign destabilises x: the bench says so, exit code 1."""
    code = main(["bench", str(fmu_dir / "ItsController.fmu"), "--scenarios",
                 "paper-steps,positioning", "--start", "controller.F[1,1]=-2e7",
                 "--no-faults", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path)])
    assert code == 1
    assert re.search(r"^note: paper-steps: diverged at t = [0-9.]+ s", capsys.readouterr().out,
                     re.M)
    text = (tmp_path / "report.md").read_text()
    assert "— FAIL" in text
    assert "## Fault injection" not in text                 # --no-faults
    paper = text.split("## paper-steps")[1].split("## ")[0]
    assert re.search(r"\| stability: bounded pose \| diverged at t = [0-9.]+ s[^|]* \| <= 0.05 "
                     r"m \(x, y, z\) or rad \(phi\) \| FAIL \|", paper)
    assert "- **paper-steps: diverged at t = " in text
    # no row disappears: the rows of a stable controller, judged or n/a with the reason
    rows = [line for line in text.split("## Sensor noise")[0].splitlines()
            if line.startswith("| ") and line.rstrip().endswith(("| FAIL |", "| pass |",
                                                                  "| n/a |"))]
    assert len(rows) == 4 + 3 + 1, rows
    assert "| stability: settled at the end | diverged at t = " in text
    # failing rows first within the scenario
    results = [line.rsplit("|", 2)[-2].strip() for line in paper.splitlines()
               if line.startswith("| ") and "requirement" not in line]
    assert results == sorted(results, key=lambda r: {"FAIL": 0, "pass": 1, "n/a": 2}[r])


def _renamed(src, dst, renames):
    def rename(data):
        text = data.decode()
        for a, b in renames.items():
            text = text.replace(f'name="{a}"', f'name="{b}"')
        return text.encode()
    return rewrite_fmu(src, dst, "modelDescription.xml", rename)


def test_missing_sensors_refused_before_running(fmu_dir, tmp_path):
    bad = _renamed(fmu_dir / "NoninteractingController.fmu", tmp_path / "NoS.fmu",
                   {"d_x1": "dx1", "s_z4": "sz4"})
    problems = check_interface(bad)
    assert problems == ["missing input d_x1 [m] (did you mean 'dx1'?)",
                        "missing input s_z4 [m/s] (did you mean 'sz4'?)"]
    with pytest.raises(BenchError, match=r"NoS.fmu does not fit the interface: missing "
                                         r"input d_x1 \[m\] \(did you mean 'dx1'\?\).*"
                                         r"--template map.toml"):
        run_bench(bad, fmu_dir, tmp_path / "out")
    assert not (tmp_path / "out").exists()                 # nothing ran
    assert main(["bench", str(bad), "--fmus", str(fmu_dir), "--out", str(tmp_path)]) == 2


def test_ground_signals_are_optional(fmu_dir):
    """A controller without the ground inputs fits; they are listed as unused, and its
    renamed inputs stay unconnected."""
    from cosim.apps.bench import resolve_interface
    bad = _renamed(fmu_dir / "NoninteractingController.fmu",
                   fmu_dir.parent / "NoFF.fmu", {"x_b": "xb", "omega_zb": "wzb"})
    assert check_interface(bad) == []
    iface = resolve_interface(bad)
    assert iface.variant == "sensors"
    assert "x_b" in iface.unused and "omega_zb" in iface.unused and "y_b" not in iface.unused
    assert iface.unconnected == ["wzb", "xb"]


def test_mistyped_unit_reported(fmu_dir, tmp_path):
    import xml.etree.ElementTree as ET

    def force_in_metres(data):
        root = ET.fromstring(data)
        for sv in root.find("ModelVariables"):
            if sv.get("name") == "f_x1":
                sv[0].set("unit", "m")                  # a defined unit, but not a force
        return ET.tostring(root)

    dst = rewrite_fmu(fmu_dir / "ItsController.fmu", tmp_path / "Units.fmu",
                      "modelDescription.xml", force_in_metres)
    assert check_interface(dst) == ["'f_x1' has unit 'm', expected 'N' (or map it with a "
                                    "scale)"]


def test_requirements_from_toml(fmu_dir, tmp_path):
    toml = tmp_path / "req.toml"
    toml.write_text("[force]\nlimit_N = 100.0\n[settling]\nmax_time_s = 2.0\n")
    req = load_requirements(toml)
    assert req["force"]["limit_N"] == 100.0 and req["cross_axis"]["max_peak"] == 1e-4
    rep = run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path / "r",
                    scenarios=["paper-steps"], requirements=req, faults=False)
    assert rep.faults == []                          # skipped on request
    force = [c for c in rep.checks if c.requirement == "peak actuator force"][0]
    assert not force.passed and not rep.passed
    bad = tmp_path / "bad.toml"
    bad.write_text("[force]\nlimit = 1\n")
    with pytest.raises(BenchError, match=r"\[force\] has unknown keys \['limit'\]"):
        load_requirements(bad)


def test_a_late_controller_fails_the_realtime_requirement(fmu_dir, tmp_path):
    """Paced by a clock that runs 4x faster than the simulated time (each reading 1 ms on,
    for 0.25 ms steps): nearly every step is late, and the real-time row fails with the
    figures; the other rows are judged as usual."""
    import itertools
    clock = itertools.count(0.0, 1e-3).__next__
    rep = run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path,
                    scenarios=["paper-steps"], faults=False, realtime=True, clock=clock,
                    progress=False)
    [rt] = [c for c in rep.checks if c.scenario == "real time"]
    assert rt.passed is False, rt
    m = re.match(r"(\d+) of (\d+) steps missed \(([0-9.e-]+)\); worst ([0-9.e+]+) s late "
                 r"\(paper-steps\)", rt.value)
    assert m and int(m[2]) == 28001 and int(m[1]) > 0.9 * 28001, rt.value
    assert [label for label, _ in rep.realtime] == ["paper-steps"]   # the passive run: not
    assert "| paper-steps | 28001 |" in (tmp_path / "report.md").read_text()


def test_mapping_names_that_match_nothing_are_refused(fmu_dir, tmp_path, capsys):
    """A misspelt optional signal in --map is refused (it would silently drop the
    feedforward), with the closest name, on either side of the mapping."""
    m = tmp_path / "map.toml"
    m.write_text('[signals]\nx_b = { name = "xb" }\n')
    code = main(["bench", str(fmu_dir / "NoninteractingController.fmu"), "--map", str(m),
                 "--fmus", str(fmu_dir), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "out").exists()
    assert "the mapping's x_b = 'xb' is not a variable of the controller (did you mean " \
           "'x_b'?)" in err
    m.write_text('[signals]\nforce_x1 = { name = "f_x1" }\n')
    assert main(["bench", str(fmu_dir / "NoninteractingController.fmu"), "--map", str(m),
                 "--fmus", str(fmu_dir), "--out", str(tmp_path / "out")]) == 2
    assert "'force_x1' is not a signal of the interface (did you mean 'f_x1'?)" in \
        capsys.readouterr().err


def test_missing_signals_error_is_short_and_points_to_the_template(fmu_dir, tmp_path):
    """A controller with none of our names: a few lines' worth, with the counts and the
    way out (a mapping template), not every signal."""
    names = {f"{p}_{a}": f"sig{i}{j}" for i, p in enumerate("ds")
             for j, a in enumerate(("x1", "x2", "y1", "y2", "z1", "z2", "z3", "z4"))}
    names.update({f"f_{a}": f"out{j}" for j, a in enumerate(("x1", "x2", "y1", "y2", "z1",
                                                               "z2", "z3", "z4"))})
    bad = _renamed(fmu_dir / "ItsController.fmu", tmp_path / "Other.fmu", names)
    with pytest.raises(BenchError) as exc:
        run_bench(bad, fmu_dir, tmp_path / "out")
    text = str(exc.value)
    assert len(text) < 600, text
    assert "24 required signals missing" in text and "--template map.toml" in text
    assert len(check_interface(bad)) == 24            # the full list stays available


def test_nothing_judged_is_not_a_pass(fmu_dir, tmp_path, capsys):
    """A run with no applicable requirement (the ITS controller without references, on
    the positioning scenario alone) is neither PASS nor FAIL: NOT JUDGED, exit 1."""
    bad = _renamed(fmu_dir / "ItsController.fmu", tmp_path / "NoRef.fmu",
                   {"r_x": "rx", "r_y": "ry"})
    code = main(["bench", str(bad), "--scenarios", "positioning", "--no-faults",
                 "--fmus", str(fmu_dir), "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert code == 1
    assert "NOT JUDGED: No applicable requirement: nothing was judged (4 of 4 not " \
           "applicable). This is not a pass." in out
    text = (tmp_path / "out" / "report.md").read_text()
    assert text.startswith("# Controller bench: NoRef.fmu — NOT JUDGED")


def test_realtime_pacing_counts_misses(fmu_dir):
    """A clock that makes steps 3 and 7 start 2.5 steps late and step 5 exactly one step
    late (a miss is more than one step): 2 misses, and the lateness statistics."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.005, record=["plant.x"])
    h, n = spec.step, spec.n_steps
    late = {3: 2.5 * h, 7: 2.5 * h, 5: h}
    reads = iter([0.0] + [k * h + late.get(k, 0.0) for k in range(n + 1)] + [n * h])
    slept = []
    m = Master(spec)
    m.run(realtime=True, clock=lambda: next(reads), sleep=slept.append)
    s = m.realtime_stats
    assert s["steps"] == n + 1 == 21
    assert s["deadline_misses"] == 2
    assert s["lateness_max_s"] == pytest.approx(2.5 * h, rel=1e-12)
    assert s["lateness_mean_s"] == pytest.approx(6 * h / 21, rel=1e-12)
    assert s["wall_s"] == pytest.approx(n * h, rel=1e-12)
    assert slept == []              # never early, so it never waited


def test_realtime_waits_for_the_clock(fmu_dir):
    """Steps due later than now wait: the master sleeps until about 1 ms before the
    target and reads the clock again."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.01, record=["plant.x"])
    h = spec.step
    now = [0.0]

    def sleep(dt):
        now[0] += dt

    def clock():
        now[0] += 1e-4              # each reading advances the fake clock a little
        return now[0]

    m = Master(spec)
    m.run(realtime=True, clock=clock, sleep=sleep)
    s = m.realtime_stats
    assert s["deadline_misses"] == 0
    assert 0.0 <= s["lateness_max_s"] <= 1e-4 + 1e-12
    assert s["wall_s"] >= spec.n_steps * h


def test_fault_schedule_meets_a_step_of_every_axis():
    from cosim.apps.bench_faults import FAULTS
    from cosim.core.ground import PAPER_STEPS
    assert len({f.label for f in FAULTS}) == len(FAULTS) == 9
    assert all(0.0 <= f.onset_s < min(t for t, _, _ in PAPER_STEPS) for f in FAULTS)
    payload = [f for f in FAULTS if f.plant.get("payload_mass")]
    assert [f.plant["payload_time"] for f in payload] == [0.5]


def test_fault_table_shows_how_the_controller_copes(full_bench):
    rep, out = full_bench
    labels = [f.fault.label for f in rep.faults]
    assert labels == ["sensor z1 stuck from 0.5 s", "sensor x1 biased by 10 µm",
                      "sensor y1 dropped out from 0.5 s", "sensor s_z2 noisy (1 µm/s)",
                      "actuator x1 failed", "actuators saturated at 200 N",
                      "communication delay of 2 steps", "communication delay of 8 steps",
                      "payload +30 % at 0.5 s"]
    by = {f.fault.label: f for f in rep.faults}
    assert by["sensor x1 biased by 10 µm"].bounded and by["payload +30 % at 0.5 s"].bounded
    # the payload change (at 0.5 s) meets the x step at 1 s: the x response differs from
    # the fault-free run's by about 2 % (the peak over all axes is phi_y's, which a mass
    # change leaves alone)
    import pyarrow.parquet as pq
    runs = {o.label: o for o in rep.outcomes}
    x0 = pq.read_table(runs["paper-steps"].trajectory).column("plant.x").to_numpy()
    x1 = pq.read_table(runs["fault payload +30 % at 0.5 s"].trajectory).column(
        "plant.x").to_numpy()
    window = slice(4000, 8000)                              # 1-2 s
    assert abs(np.abs(x1[window]).max() / np.abs(x0[window]).max() - 1) > 0.005
    # within the certified delay margin (3 steps at 0.25 ms) the loop copes; beyond, not
    assert by["communication delay of 2 steps"].bounded
    delay = by["communication delay of 8 steps"]
    assert not delay.bounded and "outputs are not finite" in delay.problem
    text = (out / "report.md").read_text()
    assert "## Fault injection" in text and "| communication delay of 8 steps | 0 | NO |" in text
