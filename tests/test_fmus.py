"""The FMUs: model description, baked gains, numerics against references, errors, state."""

import json
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim import AvisModel, AvisParameters, PlantStepper
from cosim.core.control_law import SampledController
from cosim.core.ground import GROUND_NAMES, VCFloor
from cosim.core.parameters import ACTUATORS, AXES, CONTROLLER_STEP, SENSORS_D, SENSORS_S
from cosim.run.fmi import FmuInstance

from .reference import ode_step, quad_step

pytestmark = [pytest.mark.integration, pytest.mark.slow]


FMUS = ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController")
POSE = list(AXES)
RATE = ["v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z"]
GROUND = list(GROUND_NAMES[:6])
GROUND_RATE = list(GROUND_NAMES[6:])
REFS = ["r_x", "r_y", "r_z", "r_phi_x", "r_phi_y", "r_phi_z"]


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _open(fmu_dir, name, instance="i", **start):
    return FmuInstance(fmu_dir / f"{name}.fmu", instance, start).initialize()


@pytest.mark.parametrize("name", FMUS)
def test_validates_clean(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", FMUS)
def test_every_variable_has_unit_and_description(fmu_dir, name):
    root = _md(fmu_dir / f"{name}.fmu")
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in root.find("ModelVariables"):
        assert sv.get("description"), sv.get("name")
        if sv[0].tag == "Real":
            assert sv[0].get("unit") in units, sv.get("name")
    outputs = root.find("ModelStructure/Outputs")
    assert all(u.get("dependencies") is not None for u in outputs)


def test_interface_contract_names(fmu_dir):
    """docs/fmus.md: identical names connect the FMUs."""
    def names(name, causality):
        return {sv.get("name") for sv in _md(fmu_dir / f"{name}.fmu").find("ModelVariables")
                if sv.get("causality") == causality}
    plant_out = names("AvisPlant", "output")
    assert plant_out == set(POSE + RATE + list(SENSORS_D + SENSORS_S))
    assert names("AvisPlant", "input") == set(ACTUATORS) | set(GROUND_NAMES)
    assert names("GroundVibration", "output") == set(GROUND_NAMES)
    for ctrl in ("NoninteractingController", "ItsController"):
        assert names(ctrl, "output") == set(ACTUATORS)
        assert names(ctrl, "input") == set(SENSORS_D + SENSORS_S) | set(GROUND_NAMES) | set(REFS)


@pytest.mark.parametrize("name, gain_set, ff", [("NoninteractingController", "noninteracting",
                                                 "true"),
                                                ("ItsController", "its", "false")])
def test_baked_start_values_equal_gains_json(fmu_dir, name, gain_set, ff):
    gains = json.loads((fmu_dir / "gains.json").read_text())[gain_set]
    start = {sv.get("name"): sv[0].get("start")
             for sv in _md(fmu_dir / f"{name}.fmu").find("ModelVariables")}
    for key, shape in (("F", (6, 12)), ("G", (6, 6)), ("Kff", (6, 12))):
        want = np.array(gains[key])
        got = np.array([[float(start[f"{key}[{i + 1},{j + 1}]"]) for j in range(shape[1])]
                        for i in range(shape[0])])
        np.testing.assert_array_equal(got, want)
    assert start["ground_feedforward"] == ff
    # and __init__ reads the same values from the FMU's resources at run time
    with _open(fmu_dir, name) as c:
        F = np.array(c.get([f"F[{i + 1},{j + 1}]" for i in range(6) for j in range(12)]))
        np.testing.assert_array_equal(F.reshape(6, 12), np.array(gains["F"]))


def test_plant_matches_reference_for_any_step_sequence(fmu_dir, model):
    """Forces, ground ramps, ground jumps and changing step sizes.

    Against PlantStepper (the same algebra): round-off, rtol 1e-13. Against
    the independent (q, dq) ODE integration: 1e-10 of the signal (DOP853).
    """
    rng = np.random.default_rng(11)
    ref = PlantStepper(model)
    q, dq = np.zeros(6), np.zeros(6)
    qb_end = np.zeros(6)
    Lw = np.linalg.solve(model.M, model.D)
    t = 0.0
    with _open(fmu_dir, "AvisPlant") as p:
        vr_in = p.vr(list(ACTUATORS) + GROUND + GROUND_RATE)
        vr_out = p.vr(POSE + RATE + list(SENSORS_D + SENSORS_S))
        for k, h in enumerate([1e-3, 1e-3, 5e-4, 2e-3, 1e-3 * (1 + 3e-16), 3e-4, 1e-3, 1e-3]):
            qb = qb_end + (rng.normal(size=6) * 1e-3 if k in (1, 4) else 0.0)
            vb = rng.normal(size=6) * 1e-2
            f = rng.normal(size=8) * 50.0
            p.fmu.setReal(vr_in, np.concatenate([f, qb, vb]).tolist())
            out = np.array(p.fmu.getReal(vr_out))
            qr, dqr = ref.outputs()
            np.testing.assert_allclose(out[:6], qr, rtol=1e-13, atol=1e-18)
            np.testing.assert_allclose(out[6:12], dqr, rtol=1e-13, atol=1e-18)
            np.testing.assert_allclose(out[12:20], model.R @ qr, rtol=1e-13, atol=1e-18)
            np.testing.assert_allclose(out[20:], model.R @ dqr, rtol=1e-13, atol=1e-18)
            # no feedthrough: the rate is the one before this point's ground jump
            scale = max(np.abs(dq).max(), 1e-9)
            np.testing.assert_allclose(out[6:12], dq, rtol=0, atol=1e-10 * scale)
            dq = dq + Lw @ (qb - qb_end)
            p.fmu.doStep(t, h)
            ref.step(h, f, qb, vb)
            q, dq = ode_step(model, q, dq, qb, vb, f, h)
            t += h
            qb_end = qb + vb * h
        out = np.array(p.fmu.getReal(vr_out[:6]))
        np.testing.assert_allclose(out, q, rtol=0, atol=1e-10 * np.abs(q).max())


def test_ground_step_acts_through_the_state(fmu_dir, model):
    """No feedthrough: a ground step changes no output until the step that follows it;
    then the damper impulse M^-1 D Δq_b is in the rate (plus what one step adds)."""
    h = CONTROLLER_STEP
    with _open(fmu_dir, "AvisPlant") as p:
        before = np.array(p.get(RATE + list(SENSORS_S)))
        p.set("x_b", 0.01)
        np.testing.assert_array_equal(np.array(p.get(RATE + list(SENSORS_S))), before)
        p.fmu.doStep(0.0, h)
        got = np.array(p.get(RATE))
    ref = PlantStepper(model)
    ref.step(h, np.zeros(8), [0.01, 0, 0, 0, 0, 0], np.zeros(6))
    np.testing.assert_allclose(got, ref.outputs()[1], rtol=1e-13, atol=1e-18)
    impulse = np.linalg.solve(model.M, model.D)[:, 0] * 0.01
    np.testing.assert_allclose(got, impulse, rtol=0, atol=0.05 * np.abs(impulse).max())


@pytest.mark.parametrize("name", ["AvisPlant", "NoninteractingController", "ItsController",
                                  "GroundVibration"])
def test_no_output_depends_on_an_input(fmu_dir, name):
    root = ET.fromstring(zipfile.ZipFile(fmu_dir / f"{name}.fmu").read("modelDescription.xml"))
    unknowns = root.find("ModelStructure/Outputs").findall("Unknown")
    assert unknowns and all(u.get("dependencies") == "" for u in unknowns)


def test_controller_law(fmu_dir, model, designed):
    g = designed["noninteracting"]
    rng = np.random.default_rng(5)
    law = SampledController(model, g.F, g.G, g.Kff, ground_feedforward=True)
    with _open(fmu_dir, "NoninteractingController") as c:
        vr_in = c.vr(list(SENSORS_D + SENSORS_S) + list(GROUND_NAMES) + REFS)
        vr_f = c.vr(list(ACTUATORS))
        h = CONTROLLER_STEP
        expected = np.zeros(8)                  # nothing computed before the first step
        for k in range(5):
            d, s = rng.normal(size=8) * 1e-4, rng.normal(size=8) * 1e-3
            qb, vb = rng.normal(size=6) * 1e-4, rng.normal(size=6) * 1e-3
            r = rng.normal(size=6) * 1e-3
            c.fmu.setReal(vr_in, np.concatenate([d, s, qb, vb, r]).tolist())
            # one step of delay: the output is the command from the previous inputs
            f = np.array(c.fmu.getReal(vr_f))
            np.testing.assert_allclose(f, expected, rtol=1e-12,
                                       atol=1e-12 * max(np.abs(f).max(), 1e-300))
            # the law written out: f = Ba+ (-F [R+ d; R+ s] + G v + Kff [q_b; v_b])
            Y, V = model.R_pinv @ d, model.R_pinv @ s
            U = -g.F @ np.concatenate([Y, V]) + g.G @ law.v + g.Kff @ np.concatenate([qb, vb])
            expected = model.Ba_pinv @ U
            c.fmu.doStep(k * h, h)
            law.v = law.v + h * (r - Y)
        assert np.abs(expected).max() > 0
        np.testing.assert_allclose(np.array(c.fmu.getReal(vr_f)), expected, rtol=1e-12,
                                   atol=1e-12 * np.abs(expected).max())


def test_controller_saturation_and_anti_windup(fmu_dir):
    with _open(fmu_dir, "ItsController", force_limit=5.0) as c:
        c.set("r_x", 1.0)                       # a huge reference error
        h = CONTROLLER_STEP
        for k in range(3):
            f = np.array(c.get(list(ACTUATORS)))
            assert np.abs(f).max() <= 5.0
            c.fmu.doStep(k * h, h)
        # the integrator moved once (at t=0, unsaturated), then held
        f_held = np.array(c.get(list(ACTUATORS)))
        assert np.abs(f_held).max() == 5.0
        c.fmu.doStep(3 * h, h)
        np.testing.assert_array_equal(np.array(c.get(list(ACTUATORS))), f_held)


def test_ground_source_modes(fmu_dir, tmp_path):
    h, n = 1e-3, 50
    with _open(fmu_dir, "GroundVibration", rise_time=0.02) as src:
        seen = []
        for k in range(1200):
            if k in (990, 1000, 1010, 1020, 1100):
                seen.append((k * h, src.get(list(GROUND_NAMES))))
            src.fmu.doStep(k * h, h)
        t, vals = seen[2]
        assert vals[0] == pytest.approx(0.01 * 0.5 * (1 - np.cos(np.pi * 0.5)), rel=1e-9)
        assert vals[6] == pytest.approx(0.01 * 0.5 * np.pi / 0.02, rel=1e-9)   # peak rate
        assert seen[0][1][0] == 0.0 and seen[4][1][0] == pytest.approx(0.01)
    with _open(fmu_dir, "GroundVibration", mode="sine", **{"amplitude[3]": 1e-3,
                                                             "frequency[3]": 7.0}) as src:
        for k in range(n):
            src.fmu.doStep(k * h, h)
        z, vz = src.get(["z_b", "v_zb"])
        w = 2 * np.pi * 7.0
        assert z == pytest.approx(1e-3 * np.sin(w * n * h), rel=1e-12)
        assert vz == pytest.approx(1e-3 * w * np.cos(w * n * h), rel=1e-12)
    with _open(fmu_dir, "GroundVibration", mode="vc", vc_class="VC-C", seed=3) as src:
        for k in range(n):
            src.fmu.doStep(k * h, h)
        q, dq = VCFloor("VC-C", 0.3, 3)(n * h)
        np.testing.assert_allclose(src.get(list(GROUND_NAMES)), np.concatenate([q, dq]),
                                   rtol=1e-12, atol=1e-20)
    csv = tmp_path / "floor.csv"
    csv.write_text("time,z_b,v_xb\n0,0,0\n1,0.002,0.01\n2,0.0,0.0\n")
    with _open(fmu_dir, "GroundVibration", mode="table", table_file=str(csv)) as src:
        for k in range(500):
            src.fmu.doStep(k * h, h)
        z, vz, x, vx = src.get(["z_b", "v_zb", "x_b", "v_xb"])
        assert z == pytest.approx(0.001, rel=1e-12) and vz == pytest.approx(0.002, rel=1e-12)
        # rate-only column: pose is the exact integral of the interpolated rate
        assert vx == pytest.approx(0.005, rel=1e-12) and x == pytest.approx(0.00125, rel=1e-12)


def test_two_controllers_each_with_own_gains(fmu_dir, designed):
    """pythonfmu issue 228: same shell, two FMUs, one process; each keeps its gains."""
    with _open(fmu_dir, "NoninteractingController", "ni") as ni, \
            _open(fmu_dir, "ItsController", "its") as its:
        for inst, name in ((ni, "noninteracting"), (its, "its")):
            F = np.array(inst.get([f"F[{i + 1},{j + 1}]" for i in range(6) for j in range(12)]))
            np.testing.assert_array_equal(F.reshape(6, 12), designed[name].F)
        ni.set("d_x1", 1e-3)
        its.set("d_x1", 1e-3)
        for inst in (ni, its):
            inst.fmu.doStep(0.0, CONTROLLER_STEP)
        assert ni.get(["f_x1"]) != its.get(["f_x1"])


def test_paper_gains_through_start_values(fmu_dir):
    """The docs/fmus.md example: load paper-noninteracting into the controller FMU."""
    from cosim.core.presets import paper_noninteracting
    g = paper_noninteracting()
    start = {f"{k}[{i + 1},{j + 1}]": float(M[i, j]) for k, M in (("F", g.F), ("G", g.G),
                                                                  ("Kff", g.Kff))
             for i in range(M.shape[0]) for j in range(M.shape[1])}
    start["ground_feedforward"] = False
    with _open(fmu_dir, "NoninteractingController", "paper", **start) as c:
        assert c.get(["F[1,1]"])[0] == 44984006.525
        assert c.get(["G[4,4]"])[0] == 81818216.496


def test_plant_matches_variation_of_constants_to_round_off(fmu_dir, model):
    """Arbitrary forces and ground steps against an independent exact solution.

    The reference works in (q, dq): a ground jump adds the damper impulse
    M^-1 D Δq_b to dq, each step is the variation-of-constants integral by
    adaptive quadrature. Tolerance 1e-12 relative: quadrature at 1e-15 plus
    the round-off of a few hundred flops.
    """
    rng = np.random.default_rng(21)
    x = np.zeros(12)
    qb_end = np.zeros(6)
    Lw = np.linalg.solve(model.M, model.D)
    with _open(fmu_dir, "AvisPlant") as p:
        vr_in = p.vr(list(ACTUATORS) + GROUND + GROUND_RATE)
        vr_out = p.vr(POSE + RATE)
        t = 0.0
        for k in range(12):
            h = [1e-3, 2e-3, 5e-4][k % 3]
            qb = qb_end + (rng.normal(size=6) * 1e-3 if k % 4 == 1 else 0.0)
            vb = rng.normal(size=6) * 1e-3 if k % 2 else np.zeros(6)
            f = rng.normal(size=8) * 20.0
            p.fmu.setReal(vr_in, np.concatenate([f, qb, vb]).tolist())
            # outputs from the state: before this point's ground jump
            np.testing.assert_allclose(p.fmu.getReal(vr_out), x, rtol=1e-12,
                                       atol=1e-12 * max(np.abs(x).max(), 1e-300))
            x[6:] += Lw @ (qb - qb_end)
            p.fmu.doStep(t, h)
            t += h
            x = quad_step(model, x, qb, vb, f, h)
            qb_end = qb + vb * h


def test_step_size_jitter_is_harmless(fmu_dir):
    """Steps computed as differences of times jitter in the last digits."""
    h = 1e-3
    with _open(fmu_dir, "AvisPlant", "a") as a, _open(fmu_dir, "AvisPlant", "b") as b:
        for inst in (a, b):
            inst.set("f_z1", 50.0)
            inst.set("f_x1", 20.0)
        for k in range(200):
            a.fmu.doStep(k * h, h)
            b.fmu.doStep(k * h, (k + 1) * h - k * h)      # jittered by up to an ulp
        np.testing.assert_allclose(a.get(POSE), b.get(POSE), rtol=1e-12)


def test_runs_in_libcosim(fmu_dir, model):
    """A C++ master (libcosim through libcosimpy) runs the plant FMU; same numbers."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=1_000_000)          # 1 ms in ns
    idx = ex.add_local_slave(CosimLocalSlave(str(fmu_dir / "AvisPlant.fmu"), "plant"))
    refs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
            for v in ex.slave_variables(idx)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ex.real_initial_value(idx, refs["f_z1"], 100.0)
    ex.real_initial_value(idx, refs["f_x2"], -30.0)
    assert ex.simulate_until(100_000_000)                            # 0.1 s
    got = obs.last_real_values(idx, [refs[n] for n in POSE])
    ref = PlantStepper(model)
    f = np.zeros(8)
    f[4], f[1] = 100.0, -30.0
    for _ in range(100):
        ref.step(1e-3, f, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(got, ref.outputs()[0], rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("start", [{"c": 0.3}, {"l_xz": 0.05, "l_zy": 0.4},
                                   {"c": 0.3, "dL_xz": 0.02}])
def test_plant_sensors_follow_their_actuators(fmu_dir, model, start):
    """Setting c or an actuator offset moves the sensors that sit at the actuators;
    dL_* places a sensor relative to its actuator."""
    geo = {k: v for k, v in start.items() if not k.startswith("dL_")}
    shifts = {k: v for k, v in start.items() if k.startswith("dL_")}
    params = model.params.replace(**geo)
    params = params.replace(**AvisParameters.sensor_fields(shifts, **{
        n: getattr(params, n) for n in ("c", "l_xy", "l_xz", "l_yx", "l_yz", "l_zx",
                                        "l_zy")}))
    with _open(fmu_dir, "AvisPlant", **start) as p:
        for name, value in (("x_b", 0.01), ("phi_yb", 0.002), ("phi_xb", 0.001)):
            p.set(name, value)
        for k in range(40):
            p.fmu.doStep(k * CONTROLLER_STEP, CONTROLLER_STEP)
        q = np.array(p.get(POSE))
        d = np.array(p.get(list(SENSORS_D)))
    R = AvisModel(params).R
    np.testing.assert_allclose(d, R @ q, rtol=1e-13, atol=1e-18)
    assert abs(q[4]) > 1e-5             # the rotation makes the lever arms matter
    assert not np.allclose(d, AvisModel(model.params).R @ q, rtol=1e-6, atol=0)
