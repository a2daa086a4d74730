"""Fault injection: sensors stuck, biased, dropped out or noisy; actuators failed or
saturated; a communication delay; a payload change during the run."""

import numpy as np
import pytest

from cosim import AvisModel, AvisParameters, PlantStepper
from cosim.core.parameters import CONTROLLER_STEP, SENSORS_D
from cosim.run.fmi import FmuInstance
from cosim.run.master import simulate
from cosim.run.scenarios import scenario
from cosim.run.system import InstanceSpec, SystemSpec

pytestmark = [pytest.mark.integration, pytest.mark.slow]
H = 1e-3
POSE = ["x", "y", "z", "phi_x", "phi_y", "phi_z"]


def _plant_run(fmu_dir, n, start, forces):
    """Plant alone, constant forces; returns pose and d sensors per point."""
    with FmuInstance(fmu_dir / "AvisPlant.fmu", "p", start).initialize() as p:
        for name, v in forces.items():
            p.set(name, v)
        P, D = [], []
        for k in range(n):
            P.append(p.get(POSE))
            D.append(p.get(list(SENSORS_D)))
            p.fmu.doStep(k * H, H)
        return np.array(P), np.array(D)


def test_sensor_stuck_bias_dropout(fmu_dir, model):
    start = {"sensor_fault[5]": 1, "sensor_fault[1]": 2, "sensor_fault_value[1]": 1e-4,
             "sensor_fault[2]": 3, "sensor_fault_time": 0.1}
    P, D = _plant_run(fmu_dir, 300, start, {"f_z1": 200.0, "f_x1": 50.0})
    true = P @ np.array(model.R).T
    k0 = 100                                          # t = 0.1 s
    np.testing.assert_allclose(D[:k0], true[:k0], rtol=0, atol=1e-15)   # healthy before
    assert np.all(D[k0:, 4] == D[k0, 4]) and np.ptp(true[k0:, 4]) > 1e-5         # stuck
    assert D[k0, 4] == pytest.approx(true[k0, 4], rel=1e-13)
    np.testing.assert_allclose(D[k0:, 0] - true[k0:, 0], 1e-4, rtol=1e-9)        # bias
    assert np.all(D[k0:, 1] == 0.0)                                              # dropout
    np.testing.assert_allclose(D[:, 2:4], true[:, 2:4], rtol=0, atol=1e-15)      # others


def test_sensor_noise_level(fmu_dir, model):
    P, D = _plant_run(fmu_dir, 2000, {"sensor_fault[3]": 4, "sensor_fault_value[3]": 2e-6},
                      {})
    err = D[:, 2] - (P @ np.array(model.R).T)[:, 2]
    assert np.std(err) == pytest.approx(2e-6, rel=0.1)     # 2000 samples: ~3 % spread
    assert np.all(D[:, 3] == 0.0)


def test_actuator_failed_and_scaled(fmu_dir):
    P0, _ = _plant_run(fmu_dir, 200, {"actuator_gain[1]": 0.0}, {"f_x1": 100.0})
    assert np.abs(P0).max() == 0.0                                   # failed: no effect
    Ph, _ = _plant_run(fmu_dir, 200, {"actuator_gain[1]": 0.5}, {"f_x1": 100.0})
    Pr, _ = _plant_run(fmu_dir, 200, {}, {"f_x1": 50.0})
    np.testing.assert_allclose(Ph, Pr, rtol=1e-14, atol=1e-20)       # half effective


def test_actuator_saturated(fmu_dir):
    Ps, _ = _plant_run(fmu_dir, 200, {"force_limit": 10.0}, {"f_z2": 100.0, "f_x1": -40.0})
    Pr, _ = _plant_run(fmu_dir, 200, {}, {"f_z2": 10.0, "f_x1": -10.0})
    np.testing.assert_allclose(Ps, Pr, rtol=1e-14, atol=1e-20)


def test_communication_delay(fmu_dir):
    """Ground -> controller (feedforward only): forces delayed by N steps are the
    undelayed forces shifted by N, with zeros before."""
    def run(delay):
        spec = SystemSpec([InstanceSpec("ground", str(fmu_dir / "GroundVibration.fmu"),
                                        {"rise_time": 0.02}),
                           InstanceSpec("controller",
                                        str(fmu_dir / "NoninteractingController.fmu"))],
                          step=CONTROLLER_STEP, stop=1.2,
                          record=["controller.f_x1", "controller.f_z1"],
                          delays={"controller": delay} if delay else {})
        r = simulate(spec)
        return np.column_stack([r["controller.f_x1"], r["controller.f_z1"]])
    f0, f3 = run(0), run(3)
    np.testing.assert_array_equal(f3[3:], f0[:-3])
    assert np.all(f3[:3] == f0[0])                           # zeros in, same output as t0
    assert np.abs(f0).max() > 1.0                            # the feedforward acts


def test_payload_change_during_run(fmu_dir):
    """At t = 0.3 s 60 kg are added: pose and rate continuous, then the heavier plant."""
    dm, k_on = 60.0, 300
    start = {"payload_mass": dm, "payload_time": 0.3}
    with FmuInstance(fmu_dir / "AvisPlant.fmu", "p", start).initialize() as p:
        p.set("f_z1", 300.0)
        out = []
        for k in range(600):
            out.append(p.get(POSE + ["v_z"]))
            p.fmu.doStep(k * H, H)
    out = np.array(out)
    f = np.zeros(8)
    f[4] = 300.0
    zero = np.zeros(6)
    before = PlantStepper(AvisModel())
    for _ in range(k_on):
        before.step(H, f, zero, zero)
    q, dq = before.outputs()
    np.testing.assert_allclose(out[k_on, :6], q, rtol=1e-13, atol=1e-20)
    after = PlantStepper(AvisModel(AvisParameters(m=288.0 + dm)))
    after.reset(q0=q, dq0=dq)
    ref = []
    for _ in range(k_on, 600):
        ref.append(after.outputs()[0])
        after.step(H, f, zero, zero)
    ref = np.array(ref)
    np.testing.assert_allclose(out[k_on:, :6], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # and it is not the plant without the payload (both at point 599)
    for _ in range(k_on, 599):
        before.step(H, f, zero, zero)
    assert abs(before.outputs()[0][2] - out[-1, 2]) > 1e-4


def test_bad_fault_mode_refused(fmu_dir):
    from fmpy.fmi1 import FMICallException
    inst = FmuInstance(fmu_dir / "AvisPlant.fmu", "bad", {"sensor_fault[3]": 7})
    try:
        with pytest.raises(FMICallException):
            inst.initialize()
        assert "sensor_fault[3] = 7 is unknown; expected one of [0, 1, 2, 3, 4]" in \
            " ".join(inst.messages(3))
    finally:
        inst.close()


def test_closed_loop_copes_with_a_stuck_sensor(fmu_dir):
    """A stuck z1 sensor biases the reconstructed pose: the loop stays bounded but the
    table settles away from zero (what the bench's fault table reports)."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=2.0, rise_time=0.02,
                    plant_start={"sensor_fault[5]": 1, "sensor_fault_time": 0.5})
    r = simulate(spec)
    assert np.isfinite(r["plant.z"]).all() and np.abs(r["plant.z"]).max() < 0.05
