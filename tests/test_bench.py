"""Controller-in-the-loop bench: interface check, requirements, our controllers, broken ones."""

import re

import pytest

from cosim.apps.bench import BenchError, check_interface, load_requirements, run_bench
from cosim.cli import main
from cosim.run.master import Master
from cosim.run.scenarios import scenario

from .reference import rewrite_fmu

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.mark.parametrize("name", ["NoninteractingController", "ItsController"])
def test_our_controllers_pass_their_bench(fmu_dir, tmp_path, name):
    rep = run_bench(fmu_dir / f"{name}.fmu", fmu_dir, tmp_path)
    failed = [c for c in rep.checks if not c.passed]
    assert rep.passed, failed
    assert len(rep.checks) >= 14
    text = (tmp_path / "report.md").read_text()
    assert text.startswith(f"# Controller bench: {name}.fmu — PASS")
    assert '<header class="banner pass"><h1>PASS' in (tmp_path / "report.html").read_text()
    assert (tmp_path / "bench_paper_steps.png").stat().st_size > 10_000
    _check_html(tmp_path / "report.html", rep)
    # the VC chart's controlled curve is what decides the VC requirement
    [vc] = [c for c in rep.checks if c.requirement.startswith("VC class")]
    assert max(rep.vc["controlled"]) == rep.vc["band_max"]
    assert vc.value == f"{rep.vc['class']} ({rep.vc['band_max'] * 1e6:.3g} µm/s)"
    assert rep.vc["passive"] and max(rep.vc["passive"]) > rep.vc["band_max"]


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


def test_wrong_signs_fail(fmu_dir, tmp_path):
    """F[1,1] with the wrong sign destabilises x: the bench says so, exit code 1."""
    code = main(["bench", str(fmu_dir / "ItsController.fmu"), "--scenarios",
                 "paper-steps,positioning", "--start", "controller.F[1,1]=-2e7",
                 "--no-faults", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path)])
    assert code == 1
    text = (tmp_path / "report.md").read_text()
    assert "— FAIL" in text
    assert "## Fault injection" not in text                 # --no-faults
    paper = text.split("## paper-steps")[1].split("## ")[0]
    assert re.search(r"\| stability: bounded pose \| [0-9.e+]+ \| <= 0.05 m or rad \| FAIL \|",
                     paper)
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
    assert problems == ["missing input d_x1 [m]", "missing input s_z4 [m/s]"]
    with pytest.raises(BenchError, match=r"NoS.fmu does not fit the interface \(docs/interface"
                                         r".md, or `cosim bench --print-interface`\): missing "
                                         r"input d_x1 \[m\]"):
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


def test_fault_table_shows_how_the_controller_copes(fmu_dir, tmp_path):
    rep = run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path,
                    scenarios=["paper-steps"])
    labels = [f[0] for f in rep.faults]
    assert labels == ["sensor z1 stuck from 0.5 s", "sensor x1 biased by 10 µm",
                      "sensor y1 dropped out from 0.5 s", "sensor s_z2 noisy (1 µm/s)",
                      "actuator x1 failed", "actuators saturated at 200 N",
                      "communication delay of 2 steps", "communication delay of 8 steps",
                      "payload +30 % at 3.5 s"]
    bounded = {f[0]: f[1] for f in rep.faults}
    assert bounded["sensor x1 biased by 10 µm"] and bounded["payload +30 % at 3.5 s"]
    # within the certified delay margin (3 steps at 0.25 ms) the loop copes; beyond, not
    assert bounded["communication delay of 2 steps"]
    delay = [f for f in rep.faults if f[0] == "communication delay of 8 steps"][0]
    assert not delay[1] and "outputs are not finite" in delay[5]
    text = (tmp_path / "report.md").read_text()
    assert "## Fault injection" in text and "| communication delay of 8 steps | NO |" in text
