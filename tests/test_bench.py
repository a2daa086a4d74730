"""Controller-in-the-loop bench: interface check, requirements, our controllers, broken ones."""

import re

import pytest

from cosim.bench import BenchError, check_interface, load_requirements, run_bench
from cosim.cli import main
from cosim.master import Master
from cosim.scenarios import scenario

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
    assert "<td style='color:green'>pass</td>" in (tmp_path / "report.html").read_text()
    assert (tmp_path / "bench_paper_steps.png").stat().st_size > 10_000


def test_wrong_signs_fail(fmu_dir, tmp_path):
    """F[1,1] with the wrong sign destabilises x: the bench says so, exit code 1."""
    code = main(["bench", str(fmu_dir / "ItsController.fmu"), "--scenarios",
                 "paper-steps,positioning", "--start", "controller.F[1,1]=-2e7",
                 "--fmus", str(fmu_dir),
                 "--out", str(tmp_path)])
    assert code == 1
    text = (tmp_path / "report.md").read_text()
    assert "— FAIL" in text
    assert re.search(r"stability: bounded pose \| paper-steps \| [0-9.e+]+ \| <= 0.05 m or rad "
                     r"\| FAIL", text)


def _renamed(src, dst, renames):
    def rename(data):
        text = data.decode()
        for a, b in renames.items():
            text = text.replace(f'name="{a}"', f'name="{b}"')
        return text.encode()
    return rewrite_fmu(src, dst, "modelDescription.xml", rename)


def test_missing_feedforward_inputs_refused_before_running(fmu_dir, tmp_path):
    bad = _renamed(fmu_dir / "NoninteractingController.fmu", tmp_path / "NoFF.fmu",
                   {"x_b": "xb", "omega_zb": "wzb"})
    problems = check_interface(bad)
    assert problems == ["missing input 'x_b' [m]", "missing input 'omega_zb' [rad/s]"]
    with pytest.raises(BenchError, match=r"NoFF.fmu does not fit the interface \(README, The "
                                         r"FMUs: Interface\): missing input 'x_b' \[m\]"):
        run_bench(bad, fmu_dir, tmp_path / "out")
    assert not (tmp_path / "out").exists()                 # nothing ran
    assert main(["bench", str(bad), "--fmus", str(fmu_dir), "--out", str(tmp_path)]) == 2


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
    assert check_interface(dst) == ["'f_x1' has unit 'm', expected 'N'"]


def test_requirements_from_toml(fmu_dir, tmp_path):
    toml = tmp_path / "req.toml"
    toml.write_text("[force]\nlimit_N = 100.0\n[settling]\nmax_time_s = 2.0\n")
    req = load_requirements(toml)
    assert req["force"]["limit_N"] == 100.0 and req["cross_axis"]["max_peak"] == 1e-4
    rep = run_bench(fmu_dir / "NoninteractingController.fmu", fmu_dir, tmp_path / "r",
                    scenarios=["paper-steps"], requirements=req)
    force = [c for c in rep.checks if c.requirement == "peak actuator force"][0]
    assert not force.passed and not rep.passed
    bad = tmp_path / "bad.toml"
    bad.write_text("[force]\nlimit = 1\n")
    with pytest.raises(BenchError, match=r"\[force\] has unknown keys \['limit'\]"):
        load_requirements(bad)


def test_realtime_pacing_counts_misses(fmu_dir):
    """Wall time follows simulated time; misses and lateness are reported."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.3, record=["plant.x"])
    m = Master(spec)
    m.run(realtime=True)
    s = m.realtime_stats
    assert s["steps"] == round(0.3 / spec.step) + 1 and s["simulated_s"] == pytest.approx(0.3)
    assert s["wall_s"] >= 0.3 - 1e-3                       # never ahead of the clock
    assert 0 <= s["deadline_misses"] <= s["steps"]
    assert s["lateness_max_s"] >= s["lateness_p99_s"] >= 0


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
