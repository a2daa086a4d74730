"""SSP export run by three third-party masters with no helper: fmpy's ``simulate_ssp``,
libcosim (libcosimpy) and ecos (ecospy), each given only the file and the step, over the
whole scenario (a slow instability would hide in a short run).

The cases cover every scenario and every controller choice at least once: the start
values the components must carry (printed gains through start values, a sine, a VC
floor, a table file, a rise time), the reference steps played by a source component,
and a system with no controller.
"""

import ctypes
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.run.master import simulate
from cosim.run.scenarios import scenario
from cosim.run.ssp import NS, REFERENCE_SOURCE, SspExportError, export_ssp
from cosim.run.system import InstanceSpec, SystemSpec

pytestmark = [pytest.mark.integration, pytest.mark.slow]

POSE = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
#: (scenario, controller, options): each scenario and each controller at least once.
CASES = [("paper-steps", "paper-its", {}), ("positioning", "noninteracting", {}),
         ("sine", "its", {"freq": 2.0}), ("vc", "none", {}),
         ("table", "paper-noninteracting", {}),
         ("paper-steps", "its", {"rise_time": 0.02, "plant_start": {"m": 320.0, "Jzz": 50.0}})]
IDS = [f"{s}-{c}" + ("-rise" if "rise_time" in o else "") for s, c, o in CASES]


def _table(path: Path) -> Path:
    t = np.arange(0, 10.0 + 1e-9, 0.01)
    rows = [f"{float(a)!r},{float(1e-4 * np.sin(2 * np.pi * 3 * a))!r},"
            f"{float(5e-5 * np.sin(2 * np.pi * 7 * a + 0.3))!r}" for a in t]
    path.write_text("time,z_b,x_b\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def case(request, fmu_dir, tmp_path_factory):
    """The scenario's system, its SSP (written where the table file is not) and our
    master's run of it."""
    name, controller, opts = request.param
    tmp = tmp_path_factory.mktemp("ssp")
    if name == "table":
        opts = {**opts, "file": str(_table(tmp / "motion.csv"))}
    spec = scenario(name, fmu_dir, controller, **opts)
    ssp = export_ssp(spec, tmp / "avis.ssp")
    ours = simulate(spec)
    if name == "table":
        (tmp / "motion.csv").unlink()        # the SSP must carry it
    return spec, ssp, ours


#: Agreement with our master, relative to the run's largest pose peak (an axis the
#: scenario does not excite moves by round-off alone, which no tolerance of its own can
#: bound). The FMUs compute the same doubles from the same inputs; what differs is the
#: clock: ecos and fmpy accumulate t += h, libcosim counts integer nanoseconds, so the
#: times they pass differ from t0 + k h by up to about k ulp (1e-11 s at 7 s). A
#: time-continuous source turns that into ground motion (a 20 ms rise: 0.8 m/s, so
#: 1e-11 m), which the table attenuates: the worst seen is 1.4e-10 of the peak. 1e-8
#: leaves a 70x margin.
REL = 1e-8


def _tol(gs, n=None):
    return REL * max(np.abs(gs[f"plant.{v}"][:n]).max() for v in POSE)


def test_ssd_validates_against_the_ssp_schema(case):
    from fmpy.ssp.ssd import find_components, read_ssd
    spec, ssp, _ = case
    ssd = read_ssd(str(ssp), validate=True)         # raises on a schema violation
    names = {c.name for c in find_components(ssd.system)}
    assert names == {i.name for i in spec.instances} | (
        {REFERENCE_SOURCE} if spec.events else set())


def test_ssd_carries_the_step_and_no_unconnected_input(case):
    """fmpy wires every input connector it finds; one with no connection would take the
    previous connector's source (with a 20 ms rise, the ground rate), so none is declared."""
    import xml.etree.ElementTree as ET
    spec, ssp, _ = case
    root = ET.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    fs = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                   "osp:FixedStepAlgorithm", NS)
    assert float(fs.get("baseStepSize")) == spec.step
    ends = {(c.get("endElement"), c.get("endConnector"))
            for c in root.iter(f"{{{NS['ssd']}}}Connection")}
    inputs = {(comp.get("name"), c.get("name"))
              for comp in root.iter(f"{{{NS['ssd']}}}Component")
              for c in comp.iter(f"{{{NS['ssd']}}}Connector") if c.get("kind") == "input"}
    assert inputs and inputs <= ends


def test_libcosim_runs_the_ssp_as_our_master(case):
    """libcosim's fixed-step algorithm (Jacobi, inputs from the outputs after
    initialisation) takes the step from the SSD's annotation: our trajectory over the
    whole run (tolerance: :data:`REL`)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    spec, ssp, gs = case
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))          # no step given: from the SSD
    idx = {(i.name.decode() if isinstance(i.name, bytes) else i.name): i.index
           for i in ex.slave_infos()}
    refs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
            for v in ex.slave_variables(idx["plant"])}
    obs = CosimObserver.create_time_series(buffer_size=spec.n_steps + 10)
    ex.add_observer(obs)
    for var in POSE:
        obs.start_time_series(idx["plant"], refs[var], CosimVariableType.REAL)
    assert ex.simulate_until(int(round(spec.stop * 1e9)))
    for var in POSE:
        times, _, values = obs.time_series_real_samples(idx["plant"], refs[var], 0,
                                                        spec.n_steps)
        values = np.array(values)
        assert values.size >= spec.n_steps - 1      # the points it stepped from
        np.testing.assert_array_equal(np.array(times),
                                      np.arange(values.size) * int(round(spec.step * 1e9)))
        ref = gs[f"plant.{var}"][:values.size]
        np.testing.assert_allclose(values, ref, rtol=0, atol=_tol(gs), err_msg=var)


def _ecos():
    # ecospy's library needs Intel TBB, which the tbb wheel puts into the environment's lib
    tbb = Path(sys.prefix) / "lib" / "libtbb.so.12"
    if tbb.exists():
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
    from ecospy import EcosSimulation
    return EcosSimulation


def test_ecos_runs_the_ssp_as_our_master(case):
    """ecos, a C++ master, steps the SSP with the step given: our trajectory over the
    whole run (tolerance: :data:`REL`)."""
    spec, ssp, gs = case
    values = {v: np.empty(spec.n_steps + 1) for v in POSE}
    with _ecos()(ssp_path=str(ssp), step_size=spec.step) as sim:
        sim.init()
        for k in range(spec.n_steps + 1):
            if k:
                sim.step()
            for v in POSE:
                values[v][k] = sim.get_real(f"plant::{v}")
        sim.terminate()
    for v in POSE:
        ref = gs[f"plant.{v}"]
        np.testing.assert_allclose(values[v], ref, rtol=0, atol=_tol(gs), err_msg=v)


#: fmpy's simulate_ssp steps in Python (about 2.5 s per simulated second here): the
#: printed ITS gains and the reference steps run their whole 7 s; the other cases their
#: first 3 s, which hold a source of each kind and its transient (libcosim and ecos run
#: every case in full).
FMPY_FULL = {"paper-steps-paper-its", "positioning-noninteracting"}
FMPY_STOP = 3.0


def test_fmpy_simulate_ssp_runs_the_ssp_as_our_master(case, request):
    """fmpy's master sets inputs, steps, then reads outputs (Jacobi); its row k holds the
    outputs at t_{k+1} under the label t_k. It starts every connection at 0 instead of the
    outputs after initialisation, so where a source's output at t = 0 is not 0 (a sine's
    or a table's rate) its first step differs: there the comparison starts once the
    closed loop has forgotten that step (after 1.5 s, 20 time constants of its slowest
    pole). Elsewhere: our trajectory from the first step (tolerance: :data:`REL`)."""
    from fmpy.ssp.simulation import simulate_ssp
    spec, ssp, gs = case
    stop = spec.stop if request.node.callspec.id in FMPY_FULL else min(spec.stop, FMPY_STOP)
    r = simulate_ssp(str(ssp), stop_time=stop, step_size=spec.step)   # no parameter set
    n = int(round(stop / spec.step))
    at_zero = [gs[f"ground.{v}"][0] for v in ("v_xb", "v_yb", "v_zb", "x_b", "z_b")]
    first = 0
    if any(at_zero):
        assert any(i.name == "controller" for i in spec.instances), "a case to settle"
        first = int(round(1.5 / spec.step))
    for var in POSE:
        ref = gs[f"plant.{var}"][1:n + 1]
        np.testing.assert_allclose(r[f"plant.{var}"][first:n], ref[first:], rtol=0,
                                   atol=_tol(gs, n + 1), err_msg=var)


def test_paper_its_force_is_the_printed_gains(case):
    """The SSP of paper-its runs the printed ITS gains, not the FMU's baked LMI gains:
    the copy inside it reports them with no set call (the export checked the same)."""
    spec, ssp, gs = case
    if spec.instances[-1].name != "controller" or "F[1,1]" not in spec.instances[-1].start_values:
        pytest.skip("the case loads no gains through start values")
    from fmpy import read_model_description

    from cosim.run.ssp import _values_after_init
    src = [n for n in zipfile.ZipFile(ssp).namelist() if n.startswith("resources/controller_")]
    assert len(src) == 1
    tmp = ssp.parent / "controller_copy.fmu"
    tmp.write_bytes(zipfile.ZipFile(ssp).read(src[0]))
    want = spec.instances[-1].start_values
    got = _values_after_init(tmp, read_model_description(str(tmp)), list(want))
    assert got == {k: (bool(v) if isinstance(v, bool) else v) for k, v in want.items()}


# --- what an SSP cannot carry is refused --------------------------------------------------
def test_export_refuses_a_delay(fmu_dir, tmp_path):
    spec = scenario("paper-steps", fmu_dir, "noninteracting")
    spec.delays = {"controller": 2}
    with pytest.raises(SspExportError, match="delays inputs.*no communication delay"):
        export_ssp(spec, tmp_path / "a.ssp")
    assert not (tmp_path / "a.ssp").exists()


def test_export_refuses_a_scaled_connection(fmu_dir, tmp_path):
    spec = scenario("paper-steps", fmu_dir, "noninteracting")
    spec.connections = {"controller.d_x1": {"plant.d_x1": 1000.0}}
    with pytest.raises(SspExportError, match=r"controller\.d_x1 has gain 1000.*ignores"):
        export_ssp(spec, tmp_path / "a.ssp")


def test_export_refuses_events_a_source_cannot_play(fmu_dir, tmp_path):
    from cosim.run.system import InputEvent
    spec = scenario("positioning", fmu_dir, "noninteracting")
    spec.events = list(spec.events) + [InputEvent(6.5, "controller.r_x", 0.0)]
    with pytest.raises(SspExportError, match="at most one step per input"):
        export_ssp(spec, tmp_path / "a.ssp")


def test_export_refuses_start_values_a_foreign_fmu_does_not_take(fmu_dir, tmp_path):
    """A pythonfmu controller starts at its Python defaults whatever its model description
    says: the export's own check finds it out and refuses (it cannot pass vacuously)."""
    folder = tmp_path / "pd"
    folder.mkdir()
    src = Path(__file__).parent / "foreign" / "colocated_pd.py"
    (folder / src.name).write_text(src.read_text())
    r = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(folder / src.name), "-d", str(folder)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    [pd] = list(folder.glob("*.fmu"))
    spec = SystemSpec([InstanceSpec("ground", str(fmu_dir / "GroundVibration.fmu")),
                       InstanceSpec("plant", str(fmu_dir / "AvisPlant.fmu")),
                       InstanceSpec("controller", str(pd), {"kp": 12345.0})],
                      step=2.5e-4, stop=1.0)
    with pytest.raises(SspExportError, match=r"'controller'.*kp should start at 12345\.0"
                                             r".*ignores SSP parameter bindings"):
        export_ssp(spec, tmp_path / "a.ssp")
    spec.instances[-1].start_values = {}      # nothing to carry: exported as it is
    assert export_ssp(spec, tmp_path / "b.ssp").exists()


def test_fmpy_default_step_is_refused(fmu_dir, tmp_path):
    """fmpy's default step (0.02 s here) is far above the certified max_step: the
    controller refuses the step with fmi2Error, instead of a diverging result.

    In a process of its own: fmpy's simulate_ssp does not free the instances of a run
    that failed.
    """
    ssp = export_ssp(scenario("paper-steps", fmu_dir, "noninteracting"), tmp_path / "a.ssp")
    script = f"""
from fmpy.fmi1 import FMICallException
from fmpy.ssp.simulation import simulate_ssp
try:
    simulate_ssp({str(ssp)!r}, stop_time=2.0)
except FMICallException as exc:
    print("refused:", exc)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, env={**os.environ})
    assert "refused: fmi2DoStep failed with status 3" in proc.stdout, proc.stderr[-2000:]
    assert "communicationStepSize = 0.02 s at t = 0 s exceeds max_step" in proc.stdout
