"""SSP export, run by two third-party masters: fmpy.ssp and libcosim (libcosimpy)."""

import numpy as np
import pytest

from cosim.master import simulate
from cosim.scenarios import scenario
from cosim.ssp import export_ssp, fmpy_parameter_set

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def system(fmu_dir, tmp_path_factory):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=1e-3, stop=2.0,
                    rise_time=0.02)
    ssp = export_ssp(spec, tmp_path_factory.mktemp("ssp") / "avis.ssp")
    spec.algorithm = "jacobi"
    jac = simulate(spec)
    spec.algorithm = "gauss-seidel"
    gs = simulate(spec)
    return spec, ssp, jac, gs


def test_ssd_validates_against_the_ssp_schema(system):
    from fmpy.ssp.ssd import find_components, read_ssd
    ssd = read_ssd(str(system[1]), validate=True)         # raises on a schema violation
    assert {c.name for c in find_components(ssd.system)} == {"ground", "plant", "controller"}


def test_fmpy_simulate_ssp_equals_our_jacobi(system):
    """fmpy's master sets inputs, steps, then reads outputs: our Jacobi algorithm. Its row
    k holds the outputs at t_{k+1} (read after the step) under the label t_k: identical
    to round-off after that shift. Gauss-Seidel differs by the one-step delay."""
    from fmpy.ssp.simulation import simulate_ssp
    spec, ssp, jac, gs = system
    r = simulate_ssp(str(ssp), stop_time=spec.stop, step_size=spec.step,
                     parameter_set=fmpy_parameter_set(ssp))
    n = spec.n_steps
    for var in ("plant.x", "plant.phi_y", "controller.f_x1"):
        ref = jac[var][1:n + 1]
        np.testing.assert_allclose(r[var][:n], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    d = np.abs(r["plant.x"][:n] - gs["plant.x"][1:n + 1]).max()
    assert d > 1e-3 * np.abs(gs["plant.x"]).max()


def test_libcosim_runs_the_ssp_as_our_jacobi(system):
    """libcosim's fixed-step algorithm is Jacobi too: identical to round-off, no shift."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    spec, ssp, jac, _ = system
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(spec.step * 1e9)))
    idx = {(i.name.decode() if isinstance(i.name, bytes) else i.name): i.index
           for i in ex.slave_infos()}
    refs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
            for v in ex.slave_variables(idx["plant"])}
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    obs.start_time_series(idx["plant"], refs["x"], CosimVariableType.REAL)
    assert ex.simulate_until(int(round(spec.stop * 1e9)))
    times, _, values = obs.time_series_real_samples(idx["plant"], refs["x"], 0, spec.n_steps)
    values = np.array(values)
    np.testing.assert_array_equal(np.array(times), np.arange(values.size) * 1_000_000)
    ref = jac["plant.x"][:values.size]
    np.testing.assert_allclose(values, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
