"""The co-simulation master against monolithic references."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim import closed_loop
from cosim.core.ground import Steps
from cosim.core.monolithic import sampled_loop
from cosim.core.parameters import CONTROLLER_STEP
from cosim.run.master import Master, MasterError, simulate
from cosim.run.scenarios import scenario
from cosim.run.system import InputEvent, SystemSpec

from .reference import rewrite_fmu

pytestmark = [pytest.mark.integration, pytest.mark.slow]
POSE = ["x", "y", "z", "phi_x", "phi_y", "phi_z"]


def _pose(res, inst="plant"):
    return np.column_stack([res[f"{inst}.{n}"] for n in POSE])


H = CONTROLLER_STEP
N7 = round(7.0 / H)          # the 7 s of Fig. 4


@pytest.mark.parametrize("controller", ["noninteracting", "its", "paper-its", "none"])
def test_paper_steps_equal_monolithic(fmu_dir, designed, model, controller):
    """Same matrices, same timing: equal to round-off (1e-12 of the peak), grid exact."""
    spec = scenario("paper-steps", fmu_dir, controller, stop=7.0)
    assert spec.step == H
    res = simulate(spec)
    np.testing.assert_array_equal(res.time, 0.0 + np.arange(N7 + 1) * H)
    g = None if controller == "none" else designed[controller]
    _, pose, _, _ = sampled_loop(model, g, Steps(), H, N7)
    P = _pose(res)
    np.testing.assert_allclose(P, pose, rtol=0, atol=1e-12 * np.abs(pose).max())


FAULT_CASES = {
    "actuator x1 failed": {"actuator_gain[1]": 0.0},
    "saturation 200 N": {"force_limit": 200.0},
    "sensor x1 biased, z1 stuck, y1 dropped": {"sensor_fault[1]": 2,
                                               "sensor_fault_value[1]": 1e-5,
                                               "sensor_fault[5]": 1, "sensor_fault[3]": 3,
                                               "sensor_fault_time": 0.5},
    "sensor noise, seeded": {"sensor_noise_d": 1e-7, "sensor_noise_s": 1e-6,
                             "noise_seed": 3, "sensor_fault[14]": 4,
                             "sensor_fault_value[14]": 1e-6},
    "payload +30 % at 1.5 s": {"payload_mass": 86.4, "payload_time": 1.5},
}


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_faults_equal_the_plant_core_in_the_reference_loop(fmu_dir, designed, model, case):
    """The plant FMU is a shell over cosim.core.plant.Plant: with faults, noise,
    saturation or a payload change, the co-simulation equals the numpy reference loop
    running the same Plant, to round-off (1e-12 of the peak) over 2.5 s."""
    from cosim.core.plant import Plant
    start = FAULT_CASES[case]
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=2.5, rise_time=0.02,
                    plant_start=start)
    res = simulate(spec)
    n = round(2.5 / H)
    modes = [0] * 16
    values = [0.0] * 16
    for i in range(16):
        modes[i] = start.get(f"sensor_fault[{i + 1}]", 0)
        values[i] = start.get(f"sensor_fault_value[{i + 1}]", 0.0)
    gain = [start.get(f"actuator_gain[{i + 1}]", 1.0) for i in range(8)]
    plant = Plant(model.params, force_limit=start.get("force_limit", 0.0), actuator_gain=gain,
                  sensor_noise=(start.get("sensor_noise_d", 0.0),
                                start.get("sensor_noise_s", 0.0)),
                  noise_seed=start.get("noise_seed", 0), sensor_faults=modes,
                  fault_values=values, fault_time=start.get("sensor_fault_time", 0.0),
                  payload_mass=start.get("payload_mass", 0.0),
                  payload_time=start.get("payload_time", 1.0))
    _, pose, _, _ = sampled_loop(model, designed["noninteracting"], Steps(rise_time=0.02), H, n,
                                 plant=plant)
    P = _pose(res)
    np.testing.assert_allclose(P, pose, rtol=0, atol=1e-12 * np.abs(pose).max())
    clean = sampled_loop(model, designed["noninteracting"], Steps(rise_time=0.02), H, n)[1]
    assert np.abs(pose - clean).max() > 1e-3 * np.abs(clean).max()      # the fault acts


@pytest.fixture(scope="module")
def fig4_gauss_seidel(fmu_dir):
    return simulate(scenario("paper-steps", fmu_dir, "noninteracting", stop=7.0))


def test_jacobi_equals_gauss_seidel_and_settles(fmu_dir, fig4_gauss_seidel):
    """No output depends on an input, so the call order cannot matter: the whole 7 s of
    Fig. 4 is bit-identical in Jacobi, and the loop has settled at the end."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=7.0)
    spec.algorithm = "jacobi"
    jac = simulate(spec)
    np.testing.assert_array_equal(jac.data, fig4_gauss_seidel.data)
    P = _pose(jac)
    # settled: the last 0.5 s move less than 1 % of the largest excursion
    tail = P[jac.time >= 6.5]
    assert np.abs(tail - tail[-1]).max() < 0.01 * np.abs(P).max()
    assert np.abs(P[-1]).max() < 1e-3 * 0.01


def test_jacobi_with_a_step_of_delay_is_stable_and_equals_the_reference(
        fmu_dir, designed, model):
    """One more step of communication delay, as on hardware: stable, and the numpy loop
    with the same delay agrees to round-off over the 7 s."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=7.0)
    spec.algorithm = "jacobi"
    spec.delays = {"controller": 1}
    P = _pose(simulate(spec))
    _, pose, _, _ = sampled_loop(model, designed["noninteracting"], Steps(), H, N7, delay=1)
    np.testing.assert_allclose(P, pose, rtol=0, atol=1e-12 * np.abs(pose).max())
    assert np.abs(P[-1]).max() < 1e-3 * 0.01


def _continuous(model, g, rise, stop, t_eval):
    """Continuous closed loop driven by the raised-cosine (q_b, dq_b), DOP853 at 1e-12.

    ``max_step`` below the rise time so the integrator cannot step over a rise.
    """
    cl = closed_loop(model, g)
    sig = Steps(rise_time=rise)

    def rhs(t, x):
        qb, dqb = sig(t)
        return cl.A @ x + cl.Bq @ qb + cl.Bv @ dqb

    sol = solve_ivp(rhs, (0.0, stop), np.zeros(cl.A.shape[0]), method="DOP853", rtol=1e-12,
                    atol=1e-16, t_eval=t_eval, max_step=rise / 10)
    return sol.y.T @ cl.Cy.T


def test_converges_first_order_to_continuous_loop(fmu_dir, designed, model):
    """Raised-cosine ground steps (20 ms): error vs the continuous loop halves with h.

    ZOH forces and a forward-Euler integrator make the sampled loop first order;
    the ratio of successive errors tends to 2 and is within 15 % of it here.
    """
    g = designed["noninteracting"]
    stop = 1.5
    t_cmp = np.arange(0, 1.5 + 1e-12, 0.01)
    Yc = _continuous(model, g, 0.02, stop, t_cmp)
    errs = []
    for h in (5e-4, 2.5e-4, 1.25e-4):
        res = simulate(scenario("paper-steps", fmu_dir, "noninteracting", step=h, stop=stop,
                                rise_time=0.02, output_interval=0.01))
        np.testing.assert_allclose(res.time, t_cmp, rtol=0, atol=1e-12)
        errs.append(np.abs(_pose(res) - Yc).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), (errs, ratios)


@pytest.mark.parametrize("freq", [2.0, 10.0, 50.0])
def test_sine_amplitude_matches_transmissibility(fmu_dir, designed, model, freq):
    """Steady-state amplitude of z within 1 % of the continuous |T_zz(j 2 pi f)|.

    The sampled loop lags the continuous one by about 1.5 steps (hold and the
    controller's delay), an error of order 2 pi f h: h = 1e-4 s below 20 Hz, and
    f h = 1.25e-3 above.
    """
    from cosim.design.analysis import transmissibility
    amp = 1e-4
    h = min(1e-4, 1.25e-3 / freq)
    period = 1.0 / freq
    n_per = max(1, int(round(0.2 / period)))
    stop = 1.0 + n_per * period
    stop = round(stop / h) * h
    res = simulate(scenario("sine", fmu_dir, "noninteracting", step=h, stop=stop,
                            freq=freq, amplitude=amp, axis="z", record=["plant.z"]))
    t, z = res.time, res["plant.z"]
    sel = t >= stop - n_per * period - 1e-12
    w = 2 * np.pi * freq
    X = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel])])
    coef, *_ = np.linalg.lstsq(X, z[sel], rcond=None)
    measured = np.hypot(*coef) / amp
    T = abs(transmissibility(closed_loop(model, designed["noninteracting"]), [freq])[0, 2, 2])
    assert measured == pytest.approx(T, rel=0.01)


def _cross_ratio(fmu_dir, controller, h, rise):
    res = simulate(scenario("paper-steps", fmu_dir, controller, step=h, stop=1.6,
                            rise_time=rise, record=["plant.x", "plant.phi_y"]))
    return np.abs(res["plant.phi_y"]).max() / np.abs(res["plant.x"]).max()


def _cross_peak(fmu_dir, controller, h, rise):
    res = simulate(scenario("paper-steps", fmu_dir, controller, step=h, stop=1.6,
                            rise_time=rise, record=["plant.phi_y"]))
    return np.abs(res["plant.phi_y"]).max()


def test_cross_axis_noninteracting_below_its(fmu_dir):
    """The tilt an x ground step causes is smaller under the noninteracting set. With ideal
    steps the damper impulse moves it under any sampled controller, and the noninteracting
    set isolates x itself better, so there the comparison is of the tilt itself."""
    for rise in (0.0, 0.02):
        assert _cross_peak(fmu_dir, "noninteracting", H, rise) < \
            _cross_peak(fmu_dir, "its", H, rise)
    assert _cross_ratio(fmu_dir, "noninteracting", H, 0.02) < \
        _cross_ratio(fmu_dir, "its", H, 0.02)


def test_cross_axis_residue_shrinks_with_step(fmu_dir):
    """With a 20 ms rise the feedforward's residue is a sampling effect: proportional to h."""
    r = [_cross_ratio(fmu_dir, "noninteracting", h, 0.02) for h in (5e-4, 2.5e-4, 1.25e-4)]
    q = np.array(r[:-1]) / np.array(r[1:])
    assert np.all((q > 1.6) & (q < 2.5)), r
    # with ideal steps the damper impulse moves the tilt under any sampled controller
    assert _cross_peak(fmu_dir, "noninteracting", 5e-4, 0.0) > \
        10 * _cross_peak(fmu_dir, "noninteracting", 5e-4, 0.02)


def test_failure_names_where_and_keeps_results(fmu_dir):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=1e-3 / 2, stop=1.0)
    spec.events.append(InputEvent(0.5, "controller.r_x", float("nan")))
    with pytest.raises(MasterError) as exc:
        simulate(spec)
    e = exc.value
    assert e.instance == "controller" and e.function == "fmi2SetReal" and e.status == 3
    assert e.step == 1000 and e.time == 0.5
    assert "r_x = nan is not finite" in str(e)
    assert len(e.result.data) == 1000 and e.result.time[-1] == 999 * 5e-4


def _with_feedthrough(*inputs):
    """Edit for a modelDescription: every output declared to depend on ``inputs``, as a
    foreign FMU with direct feedthrough would declare it."""
    def edit(xml: bytes) -> bytes:
        import xml.etree.ElementTree as ET
        root = ET.fromstring(xml)
        index = {sv.get("name"): i + 1 for i, sv in enumerate(root.find("ModelVariables"))}
        for u in root.find("ModelStructure/Outputs"):
            u.set("dependencies", " ".join(str(index[f]) for f in inputs))
        return ET.tostring(root)
    return edit


def _fmus_with_feedthrough(fmu_dir, out, **edits):
    for name in ("GroundVibration", "AvisPlant", "NoninteractingController"):
        if name in edits:
            rewrite_fmu(fmu_dir / f"{name}.fmu", out / f"{name}.fmu", "modelDescription.xml",
                        _with_feedthrough(*edits[name]))
        else:
            (out / f"{name}.fmu").write_bytes((fmu_dir / f"{name}.fmu").read_bytes())
    return out


def test_algebraic_loop_refused(fmu_dir, tmp_path):
    """Our FMUs have no feedthrough; a plant and a controller that both declared some
    would close an algebraic loop."""
    d = _fmus_with_feedthrough(fmu_dir, tmp_path, AvisPlant=("f_x1",),
                               NoninteractingController=("d_x1",))
    with pytest.raises(MasterError, match=r"algebraic loop through instances \['plant', "
                                          r"'controller'\]"):
        Master(scenario("paper-steps", d, "noninteracting"))


def test_order_from_dependencies(fmu_dir, tmp_path):
    """Gauss-Seidel reads a feedthrough FMU's outputs after its sources, whatever the
    listing; with no feedthrough (our FMUs) any order computes the same."""
    d = _fmus_with_feedthrough(fmu_dir, tmp_path, AvisPlant=("x_b",))
    spec = scenario("paper-steps", d, "noninteracting")
    spec.instances.reverse()
    order = Master(spec).order
    assert order.index("ground") < order.index("plant")
    spec = scenario("paper-steps", fmu_dir, "noninteracting")
    spec.instances.reverse()
    assert Master(spec).order == ["controller", "plant", "ground"]


def test_ambiguous_and_bad_connections(fmu_dir):
    two = SystemSpec([{"name": "g1", "fmu": str(fmu_dir / "GroundVibration.fmu")},
                      {"name": "g2", "fmu": str(fmu_dir / "GroundVibration.fmu")},
                      {"name": "plant", "fmu": str(fmu_dir / "AvisPlant.fmu")}], stop=0.01,
                     step=1e-3)
    with pytest.raises(MasterError, match=r"input 'plant.x_b' matches outputs of \['g1', 'g2'\]"):
        Master(two)
    two.connections = {f"plant.{n}": f"g1.{n}" for n in
                       ["x_b", "y_b", "z_b", "phi_xb", "phi_yb", "phi_zb", "v_xb", "v_yb",
                        "v_zb", "omega_xb", "omega_yb", "omega_zb"]}
    assert len(simulate(two).data) == 11
    two.connections["plant.nope"] = "g1.x_b"
    with pytest.raises(MasterError, match=r"no Real input 'nope' in instance 'plant'"):
        Master(two)


def test_record_subset_interval_and_csv(fmu_dir, tmp_path):
    spec = scenario("paper-steps", fmu_dir, "its", step=5e-4, stop=1.5,
                    record=["plant.x", "controller.f_x1"], output_interval=0.01)
    res = simulate(spec)
    assert res.columns == ["time", "plant.x", "controller.f_x1"]
    # recorded every 20th point of the integer grid t_k = 0 + k*h
    np.testing.assert_array_equal(res.time, 0.0 + np.arange(0, 3001, 20) * 5e-4)
    path = res.to_csv(tmp_path / "r.csv")
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 1], res["plant.x"])     # %.17g round-trips
    assert path.read_text().splitlines()[0] == "time,plant.x,controller.f_x1"


def test_session_reuses_instances_with_identical_results(fmu_dir):
    """Reset and reuse (batch runs) gives the same numbers as fresh instances."""
    from cosim.run.master import Session
    a = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.2, plant_start={"m": 320.0})
    b = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.2)
    fresh = [_pose(simulate(s)) for s in (a, b, a)]
    with Session() as sess:
        reused = [_pose(simulate(s, session=sess)) for s in (a, b, a)]
        assert len(sess.instances) == 3
    for f, r in zip(fresh, reused, strict=True):
        np.testing.assert_array_equal(f, r)
    assert not np.array_equal(fresh[0], fresh[1])


def test_a_run_leaves_nothing_in_the_temporary_folder(fmu_dir, tmp_path):
    """The FMUs are extracted into the per-user cache (one entry per content, kept for
    the next run), not into the temporary folder."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    code = f"""
from cosim.run.fmi import EXTRACTED
from cosim.run.master import simulate
from cosim.run.scenarios import scenario
simulate(scenario("paper-steps", {str(fmu_dir)!r}, "noninteracting", stop=0.01))
print("\\n".join(EXTRACTED))
"""
    (tmp_path / "tmp").mkdir()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "TMPDIR": str(tmp_path / "tmp")})
    assert r.returncode == 0, r.stderr[-2000:]
    dirs = r.stdout.split()
    assert len(dirs) == 3 and all(Path(d).is_dir() for d in dirs)
    assert not list((tmp_path / "tmp").iterdir())


def _ground_steps(fmu_dir, amplitude, connections=None, delays=None):
    spec = scenario("paper-steps", fmu_dir, "none", stop=1.3, rise_time=0.02,
                    record=["plant.x", "plant.phi_y", "plant.v_x"])
    spec.instances[0].start_values["step_amplitude[1]"] = amplitude
    spec.connections = dict(connections or {})
    spec.delays = dict(delays or {})
    return simulate(spec)


def test_linear_connections(fmu_dir, tmp_path):
    """A connection may be a linear combination of outputs (a unit or sign change, a
    coordinate transformation). Doubling the ground's x step through the connection
    equals doubling it in the source, bit for bit (scaling by 2 is exact), delays
    included; an identity combination equals a plain connection."""
    double = {"plant.x_b": {"ground.x_b": 2.0}, "plant.v_xb": {"ground.v_xb": 2.0}}
    a = _ground_steps(fmu_dir, 0.02)
    b = _ground_steps(fmu_dir, 0.01, double)
    assert np.abs(a["plant.x"]).max() > 1e-3
    for c in ("plant.x", "plant.phi_y", "plant.v_x"):
        np.testing.assert_array_equal(a[c], b[c])
    a = _ground_steps(fmu_dir, 0.02, delays={"plant": 3})
    b = _ground_steps(fmu_dir, 0.01, double, delays={"plant": 3})
    np.testing.assert_array_equal(a["plant.x"], b["plant.x"])
    c = _ground_steps(fmu_dir, 0.01, {"plant.x_b": {"ground.x_b": 1.0}})
    d = _ground_steps(fmu_dir, 0.01)
    np.testing.assert_array_equal(c["plant.x"], d["plant.x"])


def test_linear_connection_combines_sources():
    from cosim.run.exchange import Combined
    lin = Combined([[(0, 1.0), (2, 0.5)], [(1, -1.0)], [(2, 1.0), (2, 1.0)]])
    out = np.zeros(3)
    lin.bind(out, 0)
    vals = np.array([1.0, 2.0, 4.0])
    lin.push(vals, 0)
    np.testing.assert_array_equal(out, [3.0, -2.0, 8.0])
    late = np.zeros(3)
    lin2 = Combined([[(0, 1.0)], [(1, 1.0)], [(2, 1.0)]]).bind(late, 2)
    seen = []
    for k in range(4):
        lin2.push(vals * (k + 1), k)
        seen.append(late.copy())
    np.testing.assert_array_equal(seen[0], 0.0)          # nothing arrived yet
    np.testing.assert_array_equal(seen[2], vals)         # step 0's values, two steps late
    np.testing.assert_array_equal(seen[3], 2 * vals)


def test_linear_connection_errors_and_ssp(fmu_dir, tmp_path):
    from cosim.core.errors import ParameterError
    from cosim.run.ssp import export_ssp
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.01)
    spec.connections = {"controller.d_x1": {"plant.nope": 1.0}}
    with pytest.raises(MasterError, match=r"connection 'controller.d_x1' <- 'plant.nope': "
                                          r"no Real output 'nope'"):
        Master(spec)
    spec.connections = {"controller.d_x1": {"plant.d_x1": float("inf")}}
    with pytest.raises(MasterError, match=r"gain inf is not finite"):
        Master(spec)
    spec.connections = {"controller.d_x1": {"plant.d_x1": 0.5, "plant.d_x2": 0.5}}
    with pytest.raises(ParameterError, match=r"combines 2 outputs; SSP 1.0 connections have "
                                             r"one source each"):
        export_ssp(spec, tmp_path / "s.ssp")
    # fmpy's simulate_ssp ignores SSP's linear transformations: a scale is refused
    spec.connections = {"controller.d_x1": {"plant.d_x1": -1.0}}
    with pytest.raises(ParameterError, match=r"has gain -1 .*ignores SSP's linear"):
        export_ssp(spec, tmp_path / "s.ssp")
    assert not (tmp_path / "s.ssp").exists()
