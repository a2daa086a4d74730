"""SSP export, run by two third-party masters, fmpy.ssp and libcosim (libcosimpy), over
the whole 7 s of Fig. 4: a slow instability would hide in a short run."""

import numpy as np
import pytest

from cosim.run.master import simulate
from cosim.run.scenarios import scenario
from cosim.run.ssp import NS, export_ssp, fmpy_parameter_set

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def system(fmu_dir, tmp_path_factory):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=7.0,
                    record=["plant.x", "plant.phi_y", "plant.z", "controller.f_x1"])
    ssp = export_ssp(spec, tmp_path_factory.mktemp("ssp") / "avis.ssp")
    gs = simulate(spec)
    return spec, ssp, gs


def test_ssd_validates_against_the_ssp_schema(system):
    from fmpy.ssp.ssd import find_components, read_ssd
    ssd = read_ssd(str(system[1]), validate=True)         # raises on a schema violation
    assert {c.name for c in find_components(ssd.system)} == {"ground", "plant", "controller"}


def test_ssd_carries_the_step(system):
    import xml.etree.ElementTree as ET
    import zipfile
    spec, ssp, _ = system
    root = ET.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    fs = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                   "osp:FixedStepAlgorithm", NS)
    assert float(fs.get("baseStepSize")) == spec.step


def test_fmpy_simulate_ssp_equals_our_master(system):
    """fmpy's master sets inputs, steps, then reads outputs (Jacobi). No output depends
    on an input, so it computes our trajectory; its row k holds the outputs at t_{k+1}
    (read after the step) under the label t_k: identical to round-off after that shift."""
    from fmpy.ssp.simulation import simulate_ssp
    spec, ssp, gs = system
    r = simulate_ssp(str(ssp), stop_time=spec.stop, step_size=spec.step,
                     parameter_set=fmpy_parameter_set(ssp))
    n = spec.n_steps
    for var in ("plant.x", "plant.phi_y", "plant.z", "controller.f_x1"):
        ref = gs[var][1:n + 1]
        np.testing.assert_allclose(r[var][:n], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.abs(gs["plant.z"][-1]) < 1e-5               # settled at 7 s


def test_libcosim_runs_the_ssp_as_our_master(system):
    """libcosim's fixed-step algorithm (Jacobi) takes the step from the SSD's annotation:
    identical to our master to round-off over the 7 s, no shift."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    spec, ssp, gs = system
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))          # no step given: from the SSD
    idx = {(i.name.decode() if isinstance(i.name, bytes) else i.name): i.index
           for i in ex.slave_infos()}
    refs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
            for v in ex.slave_variables(idx["plant"])}
    obs = CosimObserver.create_time_series(buffer_size=spec.n_steps + 10)
    ex.add_observer(obs)
    obs.start_time_series(idx["plant"], refs["x"], CosimVariableType.REAL)
    assert ex.simulate_until(int(round(spec.stop * 1e9)))
    times, _, values = obs.time_series_real_samples(idx["plant"], refs["x"], 0, spec.n_steps)
    values = np.array(values)
    assert values.size >= spec.n_steps - 1          # libcosim keeps the points it stepped from
    step_ns = int(round(spec.step * 1e9))
    np.testing.assert_array_equal(np.array(times), np.arange(values.size) * step_ns)
    ref = gs["plant.x"][:values.size]
    np.testing.assert_allclose(values, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_fmpy_default_step_is_refused(system):
    """fmpy's default step (0.02 s here) is far above the certified max_step: the
    controller refuses the step with fmi2Error, instead of a diverging result.

    In a process of its own: fmpy's simulate_ssp does not free the instances of a run
    that failed, and in a process that has run libcosim too that can crash the
    interpreter (pythonfmu's teardown).
    """
    import subprocess
    import sys
    _, ssp, _ = system
    script = f"""
from fmpy.fmi1 import FMICallException
from fmpy.ssp.simulation import simulate_ssp
from cosim.run.ssp import fmpy_parameter_set
try:
    simulate_ssp({str(ssp)!r}, stop_time=2.0, parameter_set=fmpy_parameter_set({str(ssp)!r}))
except FMICallException as exc:
    print("refused:", exc)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert "refused: fmi2DoStep failed with status 3" in proc.stdout, proc.stderr[-2000:]
    assert "communicationStepSize = 0.02 s at t = 0 s exceeds max_step" in proc.stdout
