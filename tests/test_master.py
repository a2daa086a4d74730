"""The co-simulation master against monolithic references."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim import closed_loop
from cosim.core.ground import Steps
from cosim.core.monolithic import sampled_loop
from cosim.core.parameters import CONTROLLER_STEP
from cosim.run.master import simulate
from cosim.run.scenarios import scenario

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
