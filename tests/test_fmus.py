"""The FMUs: model description, baked gains, numerics against references, errors, state."""

import json
import re
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from cosim import AvisModel, AvisParameters, PlantStepper
from cosim.core.control_law import SampledController
from cosim.core.ground import GROUND_NAMES, VCFloor
from cosim.core.parameters import ACTUATORS, AXES, CONTROLLER_STEP, SENSORS_D, SENSORS_S
from cosim.run.fmi import FmuInstance, fmi2Error

from .reference import ode_step, quad_step, rewrite_fmu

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
    """README "The FMUs": identical names connect the FMUs."""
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


def _error_case(fmu_dir, name, action, **start):
    inst = FmuInstance(fmu_dir / f"{name}.fmu", "bad", start)
    try:
        with pytest.raises(FMICallException) as exc:
            action(inst)
        return exc.value, " | ".join(inst.messages(min_status=fmi2Error))
    finally:
        inst.close()


def _init(inst):
    inst.initialize()


@pytest.mark.parametrize("name, action, start, function, match", [
    ("AvisPlant", lambda i: (_init(i), i.set("f_x1", float("nan"))), {}, "fmi2SetReal",
     r"setReal: f_x1 = nan is not finite; expected a finite number"),
    ("AvisPlant", lambda i: (_init(i), i.set("x_b", float("inf"))), {}, "fmi2SetReal",
     r"setReal: x_b = inf is not finite"),
    ("AvisPlant", _init, {"m": -288.0}, "fmi2SetReal",
     r"setReal: m = -288.0 is out of range; expected > 0"),
    ("AvisPlant", _init, {"Jyy": 0.0}, "fmi2SetReal",
     r"setReal: Jyy = 0.0 is out of range; expected > 0"),
    ("AvisPlant", _init, {"l_xy": 0.0, "l_yx": 0.0}, "fmi2ExitInitializationMode",
     r"parameters rejected: Ba has rank 5, expected 6"),
    ("AvisPlant", lambda i: (_init(i), i.fmu.doStep(0.0, 0.0)), {}, "fmi2DoStep",
     r"doStep: communicationStepSize = 0.0 at t = 0 s; expected a positive step"),
    ("AvisPlant", lambda i: (_init(i), i.fmu.doStep(0.0, -1e-3)), {}, "fmi2DoStep",
     r"communicationStepSize = -0.001"),
    ("NoninteractingController", lambda i: (_init(i), i.set("F[1,1]", float("inf"))), {},
     "fmi2SetReal", r"setReal: F\[1,1\] = inf is not finite"),
    ("NoninteractingController", lambda i: (_init(i), i.set("s_z3", float("nan"))), {},
     "fmi2SetReal", r"setReal: s_z3 = nan is not finite"),
    ("GroundVibration", _init, {"mode": "earthquake"}, "fmi2SetString",
     r"mode = 'earthquake' is unknown; expected one of \['steps', 'sine', 'chirp', 'vc', "
     r"'table'\]"),
    ("GroundVibration", _init, {"mode": "table", "table_file": "/nonexistent/floor.csv"},
     "fmi2ExitInitializationMode",
     r"table_file '/nonexistent/floor.csv' cannot be read"),
    ("GroundVibration", _init, {"vc_class": "VC-Z"}, "fmi2SetString",
     r"vc_class = 'VC-Z' is unknown"),
])
def test_bad_input_gives_fmi2error_with_message(fmu_dir, name, action, start, function, match):
    err, messages = _error_case(fmu_dir, name, action, **start)
    assert err.function == function
    assert err.status == fmi2Error                       # fmi2Error, not fatal
    assert re.search(match, messages), messages


def test_error_state_refuses_later_steps(fmu_dir):
    inst = FmuInstance(fmu_dir / "AvisPlant.fmu", "bad").initialize()
    try:
        with pytest.raises(FMICallException):
            inst.set("f_x1", float("nan"))
        with pytest.raises(FMICallException) as exc:
            inst.fmu.doStep(0.0, 1e-3)
        assert exc.value.status == fmi2Error
        assert "doStep refused at t = 0 s: setReal: f_x1 = nan" in inst.messages(3)[-1]
    finally:
        inst.close()


def _loop_step(src, plant, ctrl, t, h, vrs):
    g = src.fmu.getReal(vrs["src_out"])
    y = plant.fmu.getReal(vrs["plant_sens"])
    ctrl.fmu.setReal(vrs["ctrl_in"], y + g)
    f = ctrl.fmu.getReal(vrs["ctrl_f"])
    plant.fmu.setReal(vrs["plant_in"], f + g)
    for inst in (src, plant, ctrl):
        inst.fmu.doStep(t, h)
    return np.array(plant.fmu.getReal(vrs["plant_pose"]))


def test_rollback_with_fmu_state(fmu_dir):
    """Save all three at t1, run to t2, restore, rerun: identical outputs (bit for bit)."""
    h = CONTROLLER_STEP
    with _open(fmu_dir, "GroundVibration", "src", rise_time=0.02) as src, \
            _open(fmu_dir, "AvisPlant", "plant", sensor_noise_d=1e-7, noise_seed=4) as plant, \
            _open(fmu_dir, "NoninteractingController", "ctrl") as ctrl:
        sens = list(SENSORS_D + SENSORS_S)
        vrs = {"src_out": src.vr(list(GROUND_NAMES)), "plant_sens": plant.vr(sens),
               "ctrl_in": ctrl.vr(sens + list(GROUND_NAMES)), "ctrl_f": ctrl.vr(list(ACTUATORS)),
               "plant_in": plant.vr(list(ACTUATORS) + list(GROUND_NAMES)),
               "plant_pose": plant.vr(POSE)}
        k = 0
        while k < round(0.995 / h):
            _loop_step(src, plant, ctrl, k * h, h, vrs)
            k += 1
        states = [i.fmu.getFMUstate() for i in (src, plant, ctrl)]
        first = [_loop_step(src, plant, ctrl, (k + j) * h, h, vrs) for j in range(30)]
        for inst, s in zip((src, plant, ctrl), states, strict=True):
            inst.fmu.setFMUstate(s)
        second = [_loop_step(src, plant, ctrl, (k + j) * h, h, vrs) for j in range(30)]
        np.testing.assert_array_equal(np.array(first), np.array(second))
        assert np.abs(np.array(first)).max() > 0
        # serialised state round-trips too
        ser = plant.fmu.serializeFMUstate(plant.fmu.getFMUstate())
        plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(ser))
        for inst, s in zip((src, plant, ctrl), states, strict=True):
            inst.fmu.freeFMUstate(s)


def test_instances_independent(fmu_dir):
    with _open(fmu_dir, "AvisPlant", "a") as a, _open(fmu_dir, "AvisPlant", "b", m=400.0) as b:
        a.set("f_z1", 100.0)
        for k in range(100):
            a.fmu.doStep(k * 1e-3, 1e-3)
            b.fmu.doStep(k * 1e-3, 1e-3)
        assert a.get(["z"])[0] > 0 and b.get(["z"])[0] == 0.0
        c = _open(fmu_dir, "AvisPlant", "c")
        try:
            assert c.get(["z"])[0] == 0.0
        finally:
            c.close()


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
    """The README example: load paper-noninteracting into the controller FMU."""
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


@pytest.mark.parametrize("name", ["GroundVibration", "NoninteractingController"])
def test_other_fmus_instances_independent(fmu_dir, name):
    h = CONTROLLER_STEP
    with _open(fmu_dir, name, "a", mode="sine", **{"amplitude[1]": 1e-3}) if name == \
            "GroundVibration" else _open(fmu_dir, name, "a") as a, \
            _open(fmu_dir, name, "b") as b:
        if name == "NoninteractingController":
            a.set("r_z", 1e-3)                 # integrates only in a
        for k in range(20):
            a.fmu.doStep(k * h, h)
        b.fmu.doStep(0.0, h)
        out = list(GROUND_NAMES) if name == "GroundVibration" else list(ACTUATORS)
        assert np.abs(a.get(out)).max() > 0
        if name == "GroundVibration":
            assert b.get(["x_b"])[0] == 0.0     # b: steps mode, before its first step
        else:
            assert np.abs(b.get(out)).max() == 0.0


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


def test_process_exits_cleanly_after_errors(fmu_dir):
    """Errors, then every instance freed: the host process must exit with status 0.

    The gateway unloads pythonfmu's library with the last instance, as a host that
    loaded it directly would; left loaded until exit, its teardown raced the
    interpreter's (an abort in about one run in ten). Five runs, each must be clean.
    """
    import subprocess
    import sys
    script = f"""
import math
from cosim.run.fmi import FmuInstance, fmi2Error
for name in ("AvisPlant", "NoninteractingController"):
    inst = FmuInstance(r"{fmu_dir}/" + name + ".fmu", "x").initialize()
    try:
        inst.set("d_x1" if name != "AvisPlant" else "f_x1", math.nan)
    except Exception:
        pass
    try:
        inst.fmu.doStep(0.0, 2.5e-4)
    except Exception:
        pass
    inst.close()
print("ok")
"""
    for _ in range(5):
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-500:]


def test_the_slave_hands_its_arrays_to_the_binary(fmu_dir):
    """The binary takes the slave's arrays through the buffer protocol (no variable of the
    model description carries addresses); reads and writes through them agree with the
    Python path, and programs run natively."""
    with _open(fmu_dir, "AvisPlant") as p:
        assert [v.name for v in p.md.modelVariables if v.name.startswith("_")] == []
        assert p.md.modelVariables[0].name == "f_x1" and p.md.modelVariables[0].valueReference == 0
        y0 = p.get(["x", "d_x1"])
        p.fmu.setReal(p.vr(["f_x1", "x_b"]), [12.5, 0.001])      # served by the binary
        # no output depends on an input: the outputs stay fresh, the binary serves them
        assert p.get(["f_x1", "x_b"]) == [12.5, 0.001]
        assert p.get(["x", "d_x1"]) == y0
        p.fmu.doStep(0.0, 2.5e-4)                                 # Python: a new output
        p.fmu.doStep(2.5e-4, 2.5e-4)                              # native
        assert p.value("native_steps") == 1 and p.get(["x"])[0] > 0.0


def test_a_slave_of_another_contract_turns_the_fast_path_off(fmu_dir, tmp_path):
    """The binary hands the slave its contract's digest (cosim.fmu.abi.ABI): a slave of
    another contract refuses its arrays with a warning, and every call goes to Python,
    with the same values."""
    member = "resources/avis_plant_core/fmu/abi.py"
    dst = rewrite_fmu(fmu_dir / "AvisPlant.fmu", tmp_path / "AvisPlant.fmu", member,
                      lambda b: b.replace(b"CODE_VERSION = 2", b"CODE_VERSION = 3"))
    # a process of its own: in this one, the FMU's modules are loaded already
    code = f"""
from cosim.run.fmi import FmuInstance, fmi2Error
inst = FmuInstance({str(dst)!r}, "v2", {{}})
assert any("the FMU's binary was built for the contract 'avis-abi-" in m and
           "the fast path and native steps are off" in m for m in inst.messages(1)), \
    inst.messages(0)
inst.initialize()
inst.fmu.setReal(inst.vr(["f_x1"]), [12.5])
assert inst.get(["f_x1"]) == [12.5]
for k in range(3):
    inst.fmu.doStep(k * 2.5e-4, 2.5e-4)
assert inst.value("native_steps") == 0          # no native steps either
inst.close()
print("ok")
"""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_percent_in_a_message_is_text(fmu_dir):
    """A refused value quoted in the message is not a printf format (a crash before)."""
    err, messages = _error_case(fmu_dir, "GroundVibration", _init, mode="100%s%s%s%n%s")
    assert err.status == fmi2Error
    assert "mode = '100%s%s%s%n%s' is unknown" in messages


def test_error_status_without_host_logging(fmu_dir):
    """fmi2Error does not depend on the host's loggingOn."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = str(fmu_dir / "GroundVibration.fmu")
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="quiet")
    fmu.instantiate(loggingOn=False)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        vr = next(v.valueReference for v in md.modelVariables if v.name == "mode")
        with pytest.raises(FMICallException) as exc:
            fmu.setString([vr], ["abc"])
        assert exc.value.status == fmi2Error
    finally:
        try:
            fmu.terminate()
        except FMICallException:
            pass
        fmu.freeInstance()


@pytest.mark.parametrize("call", ["get_boolean_vr", "set_out_of_range", "get_non_real"])
def test_bad_value_references_are_errors_not_fatal(fmu_dir, call):
    inst = FmuInstance(fmu_dir / "AvisPlant.fmu", "vr").initialize()
    try:
        with pytest.raises(FMICallException) as exc:
            if call == "get_non_real":
                inst.fmu.getReal([inst.vars["noise_seed"].valueReference])
            elif call == "set_out_of_range":
                inst.fmu.setReal([99999], [1.0])
            else:
                inst.fmu.getReal([inst.vars["native_step"].valueReference])
        assert exc.value.status == fmi2Error
        assert "value reference" in " ".join(inst.messages(3))
        inst.fmu.doStep(0.0, 2.5e-4)               # refused, not failed: it goes on
    finally:
        inst.close()


def test_fmu_state_before_initialisation(fmu_dir):
    inst = FmuInstance(fmu_dir / "AvisPlant.fmu", "early")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        s = inst.fmu.getFMUstate()                 # parameters not applied yet: no crash
        inst.fmu.setFMUstate(s)
        inst.fmu.freeFMUstate(s)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        inst.fmu.doStep(0.0, 1e-3)
    finally:
        inst.close()


def test_controller_refuses_a_step_above_max_step(fmu_dir, designed):
    """max_step is baked from the certificate; a larger doStep is fmi2Error with a message.

    fmpy's default step (0.02 s) would otherwise give a diverging loop without an error.
    """
    hmax = designed["noninteracting"].certificate["max_step"]
    inst = FmuInstance(fmu_dir / "NoninteractingController.fmu", "fast").initialize()
    try:
        assert inst.get(["max_step"])[0] == hmax
        inst.fmu.doStep(0.0, 0.999 * hmax)                 # inside: fine
        with pytest.raises(FMICallException) as exc:
            inst.fmu.doStep(0.999 * hmax, 0.02)
        assert exc.value.status == fmi2Error
        assert re.search(r"communicationStepSize = 0\.02 s at t = [0-9.e-]+ s exceeds "
                         r"max_step = 0\.000\d+ s, the largest step at which the loop",
                         " ".join(inst.messages(3)))
    finally:
        inst.close()
    with _open(fmu_dir, "NoninteractingController", "unlimited", max_step=0.0) as c:
        c.fmu.doStep(0.0, 0.02)                            # 0: no limit, at the user's risk


def _state_bytes(fmu_dir, name, steps=3):
    with _open(fmu_dir, name, "src") as src:
        for k in range(steps):
            src.fmu.doStep(k * CONTROLLER_STEP, CONTROLLER_STEP)
        return bytes(src.fmu.serializeFMUstate(src.fmu.getFMUstate()))


def _crafted_pickle(marker):
    import pickle

    class Evil:
        def __reduce__(self):
            import os
            return (os.system, (f"touch {marker}",))
    return pickle.dumps({"real": Evil()})


@pytest.mark.parametrize("case", ["foreign", "truncated", "random", "pickle", "tampered",
                                  "version"])
def test_bad_state_bytes_are_refused_cleanly(fmu_dir, tmp_path, case):
    """Another FMU's state (the ITS controller's into the noninteracting one), truncated,
    random, a pickle that would run a command, an array reference beyond the bytes, an
    unknown format version: setFMUstate returns fmi2Error with a message, no code runs,
    and the instance keeps its state and goes on."""
    from cosim.fmu.state import MAGIC
    marker = tmp_path / "pwned"
    good = _state_bytes(fmu_dir, "NoninteractingController")
    data = {"foreign": lambda: _state_bytes(fmu_dir, "ItsController"),
            "truncated": lambda: good[:len(good) // 2],
            "random": lambda: np.random.default_rng(3).bytes(len(good)),
            "pickle": lambda: _crafted_pickle(marker),
            "tampered": lambda: good.replace(b'"__array__":["<f8",[', b'"__array__":["<f8",[9', 1),
            "version": lambda: MAGIC + (7).to_bytes(4, "little") + good[len(MAGIC) + 4:]}[case]()
    with _open(fmu_dir, "NoninteractingController", "dst") as c:
        c.set("r_z", 1e-3)
        c.fmu.doStep(0.0, CONTROLLER_STEP)
        before = c.get(list(ACTUATORS))
        state = c.fmu.deSerializeFMUstate(data)
        with pytest.raises(FMICallException) as exc:
            c.fmu.setFMUstate(state)
        assert exc.value.status == fmi2Error                      # fmi2Error, not fatal
        msg = " ".join(c.messages(3))
        assert "setFMUstate: state refused:" in msg and "keeps its own state" in msg
        c.fmu.freeFMUstate(state)
        assert c.get(list(ACTUATORS)) == before
        c.fmu.doStep(CONTROLLER_STEP, CONTROLLER_STEP)   # and it goes on
    assert not marker.exists()
    if case == "foreign":
        assert "a state of 'ItsController'" in msg and "not of 'NoninteractingController'" in msg


def test_state_format_header(fmu_dir):
    from cosim.fmu.state import MAGIC, VERSION, decode_state
    data = _state_bytes(fmu_dir, "AvisPlant")
    assert data.startswith(MAGIC) and int.from_bytes(data[8:12], "little") == VERSION
    model, guid, tree = decode_state(data)
    md = _md(fmu_dir / "AvisPlant.fmu")
    assert model == "AvisPlant" and guid == md.get("guid")
    assert tree["internal"]["z"].shape == (12,) and tree["internal"]["qb_end"].shape == (6,)


def test_each_instance_gets_its_own_log_messages(fmu_dir):
    """fmpy formats log calls in one global proxy; the messages still reach the instance
    that logged them, not the latest one created."""
    a = FmuInstance(fmu_dir / "AvisPlant.fmu", "first").initialize()
    b = FmuInstance(fmu_dir / "AvisPlant.fmu", "second").initialize()
    try:
        with pytest.raises(FMICallException):
            a.set("f_x1", float("inf"))
        assert any("f_x1 = inf is not finite" in m for m in a.messages(3))
        assert not b.messages(3)
    finally:
        b.close()
        a.close()
    # an FMU instantiated with fmpy's own callbacks after ours were freed still logs safely
    from fmpy import simulate_fmu
    simulate_fmu(str(fmu_dir / "GroundVibration.fmu"), stop_time=1e-3, step_size=2.5e-4)


def test_two_first_builds_at_once(fmu_dir, tmp_path):
    """Two processes building into the same empty folder at once (two first runs): the
    lock serialises them, each FMU has one linux64 binary, the project's, and the FMUs
    run. Installing the binary twice changes nothing."""
    import subprocess
    import sys

    from cosim.fmu.gateway import install_gateway
    out = tmp_path / "fmus"
    code = ("import sys; from cosim.fmu.build import build_all; "
            f"build_all({str(out)!r}, {str(fmu_dir / 'gains.json')!r}, only_missing=True)")
    procs = [subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    for p in procs:
        assert p.wait(timeout=600) == 0, p.stderr.read()[-2000:]
    for name in ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController"):
        entries = zipfile.ZipFile(out / f"{name}.fmu").namelist()
        assert entries.count(f"binaries/linux64/{name}.so") == 1
        assert not [e for e in entries if e.endswith("_pythonfmu.so")]
        with zipfile.ZipFile(out / f"{name}.fmu") as z:
            assert b"PySlaveInstance" not in z.read(f"binaries/linux64/{name}.so")
        before = (out / f"{name}.fmu").read_bytes()
        assert install_gateway(out / f"{name}.fmu", name)
        assert (out / f"{name}.fmu").read_bytes() == before
    assert not list(out.glob(".build-*"))
    with _open(out, "AvisPlant") as p:
        p.fmu.doStep(0.0, CONTROLLER_STEP)


def _raw(fmu_dir, name="AvisPlant"):
    """An instantiated FMU with no call made yet (fmpy's FMU2Slave, our logger)."""
    return FmuInstance(fmu_dir / f"{name}.fmu", "raw")


@pytest.mark.parametrize("calls, bad, match", [
    ([], lambda f: f.doStep(0.0, 1e-4),
     r"fmi2DoStep: illegal call sequence: the instance is instantiated"),
    (["setup", "enter"], lambda f: f.doStep(0.0, 1e-4),
     r"fmi2DoStep: illegal call sequence: the instance is in initialization mode"),
    ([], lambda f: f.exitInitializationMode(),
     r"fmi2ExitInitializationMode: illegal call sequence: the instance is instantiated"),
    (["setup", "enter"], lambda f: f.enterInitializationMode(),
     r"fmi2EnterInitializationMode: illegal call sequence: the instance is in "
     r"initialization mode"),
    (["setup", "enter", "exit"], lambda f: f.setupExperiment(startTime=0.0),
     r"fmi2SetupExperiment: illegal call sequence: the instance is stepping"),
    (["setup", "enter", "exit", "terminate"], lambda f: f.doStep(0.0, 1e-4),
     r"fmi2DoStep: illegal call sequence: the instance is terminated"),
    (["setup", "enter", "exit", "terminate"], lambda f: f.setReal([1], [1.0]),
     r"setReal: illegal call sequence: the instance is terminated"),
])
def test_fmi_call_sequence_is_enforced(fmu_dir, calls, bad, match):
    """The FMI 2.0 co-simulation state machine: a call in the wrong state is fmi2Error
    with "illegal call sequence" and the state (each returned OK before)."""
    inst = _raw(fmu_dir)
    f = inst.fmu
    try:
        for c in calls:
            {"setup": lambda: f.setupExperiment(startTime=0.0),
             "enter": f.enterInitializationMode, "exit": f.exitInitializationMode,
             "terminate": f.terminate}[c]()
        with pytest.raises(FMICallException) as exc:
            bad(f)
        assert exc.value.status == fmi2Error
        assert re.search(match, " ".join(inst.messages(3))), inst.messages(3)
    finally:
        inst.close()                 # a second fmi2Terminate is refused, and ignored there


@pytest.mark.parametrize("t, match", [
    (float("nan"), r"currentCommunicationPoint = nan; expected a finite time"),
    (float("inf"), r"currentCommunicationPoint = inf; expected a finite time"),
    (5e-4, r"currentCommunicationPoint = 0.0005 s, but this instance is at t = 0.00025 s"),
    (0.0, r"currentCommunicationPoint = 0 s, but this instance is at t = 0.00025 s"),
])
def test_communication_point_must_be_the_instance_time(fmu_dir, t, match):
    """A point that jumps forward or back, or is not finite, is refused; the instance
    goes on from its own time. Accumulated times in floating point are accepted."""
    h = CONTROLLER_STEP
    with _open(fmu_dir, "AvisPlant") as p:
        p.fmu.doStep(0.0, h)
        with pytest.raises(FMICallException) as exc:
            p.fmu.doStep(t, h)
        assert exc.value.status == fmi2Error
        assert re.search(match, " ".join(p.messages(3))), p.messages(3)
        t_acc = h
        for _ in range(1000):          # t += h drifts in the last digits: still accepted
            p.fmu.doStep(t_acc, h)
            t_acc += h


def _tampered_state(fmu_dir, name, edit):
    """A state of ``name`` decoded, changed by ``edit(tree)`` and encoded again."""
    from cosim.fmu.state import decode_state, encode_state
    model, guid, tree = decode_state(_state_bytes(fmu_dir, name))
    edit(tree)
    return encode_state(model, guid, tree)


@pytest.mark.parametrize("name, edit, match", [
    ("GroundVibration", lambda t: t["others"].update(mode="\ud800"), r"not valid Unicode"),
    ("AvisPlant", lambda t: t["internal"].update(z=t["internal"]["z"].astype(np.int64)),
     r"expected a float64 array of shape \(12,\), got int64"),
    ("AvisPlant", lambda t: t["others"].update(noise_seed=-1), r"noise_seed = -1 is out of range"),
    ("AvisPlant", lambda t: t["internal"]["rng"].update(bit_generator="MT19937"),
     r"does not fit this instance"),
    ("AvisPlant", lambda t: t["others"].update(sensor_fault_1=99),
     r"sensor_fault\[1\] = 99 is unknown"),
    ("AvisPlant", lambda t: t["real"].__setitem__(slice(None), np.nan),
     r"a Real value is not finite"),
    ("AvisPlant", lambda t: t["flags"].__setitem__(0, {"x": 1}), r"malformed flags"),
])
def test_states_that_decode_but_do_not_fit_are_refused(fmu_dir, name, edit, match):
    """Well-formed bytes whose values this instance cannot take: fmi2Error, never Fatal,
    and the instance keeps its own state (its outputs and its next step unchanged)."""
    data = _tampered_state(fmu_dir, name, edit)
    with _open(fmu_dir, name, "dst") as c:
        c.fmu.doStep(0.0, CONTROLLER_STEP)
        out = [v.name for v in c.md.modelVariables if v.causality == "output"][:4]
        before = c.get(out)
        state = c.fmu.deSerializeFMUstate(data)
        with pytest.raises(FMICallException) as exc:
            c.fmu.setFMUstate(state)
        assert exc.value.status == fmi2Error
        assert re.search(match, " ".join(c.messages(3))), c.messages(3)
        c.fmu.freeFMUstate(state)
        assert c.get(out) == before
        c.fmu.doStep(CONTROLLER_STEP, CONTROLLER_STEP)


def test_a_refused_state_serialises_without_fatal(fmu_dir):
    with _open(fmu_dir, "AvisPlant") as c:
        state = c.fmu.deSerializeFMUstate(b"not a state")
        assert bytes(c.fmu.serializeFMUstate(state)) == b"not a state"
        c.fmu.freeFMUstate(state)
        c.fmu.doStep(0.0, CONTROLLER_STEP)


def test_decode_state_raises_only_state_format_errors():
    from cosim.fmu.state import MAGIC, StateFormatError, decode_state, encode_state

    def framed(header: bytes, payload=b""):
        return MAGIC + (1).to_bytes(4, "little") + len(header).to_bytes(4, "little") \
            + header + payload
    cases = [framed(b'{"model":"A","guid":"g","state":{"__array__":["<f8",[0,' +
                    str(2 ** 70).encode() + b'],0,0]}}'),
             framed(b"[" * 100000),
             framed(b'{"model":"A","guid":"g","state":' + b"1" * 5000 + b"}"),
             framed(b'{"model":"A","guid":"g","state":{"__array__":["<f8",[-1],0,8]}}', b"x" * 8),
             framed(b'{"model":"A","guid":"g","state":{"__array__":["|b1",[1],0,1]}}', b"\x07"),
             encode_state("A", "g", {"s": "ok"})[:-3]]
    for data in cases:
        with pytest.raises(StateFormatError):
            decode_state(data)


@pytest.mark.parametrize("name, start, match", [
    ("AvisPlant", {"noise_seed": -1},
     r"noise_seed = -1 is out of range; expected a non-negative integer"),
    ("GroundVibration", {"seed": -3}, r"seed = -3 is out of range"),
    ("GroundVibration", {"mode": "table", "table_file": "LATIN1"},
     r"is not a UTF-8 CSV text file \(undecodable at byte \d+\); save it as CSV UTF-8"),
    ("GroundVibration", {"mode": "table", "table_file": "ZIP"},
     r"is not a UTF-8 CSV text file"),
])
def test_bad_values_are_errors_not_fatal(fmu_dir, tmp_path, name, start, match):
    """fmi2Error with a short message; these were fmi2Fatal (the instance died) before."""
    if start.get("table_file") == "LATIN1":
        f = tmp_path / "latin1.csv"
        f.write_bytes("time,x_b\n0,0\n1,0.001 µ\n".encode("latin-1"))
        start = {**start, "table_file": str(f)}
    elif start.get("table_file") == "ZIP":
        start = {**start, "table_file": str(fmu_dir / "AvisPlant.fmu")}
    err, messages = _error_case(fmu_dir, name, _init, **start)
    assert err.status == fmi2Error, messages
    assert re.search(match, messages), messages
    assert len(messages) < 400                      # no kilobytes of the file in it


def test_a_table_with_a_byte_order_mark_is_read(fmu_dir, tmp_path):
    """Excel's "CSV UTF-8" starts with a byte-order mark."""
    f = tmp_path / "bom.csv"
    f.write_bytes("\ufefftime,z_b\n0,0\n1,0.002\n".encode("utf-8"))
    with _open(fmu_dir, "GroundVibration", mode="table", table_file=str(f)) as g:
        for k in range(4):
            g.fmu.doStep(k * 0.25, 0.25)
        assert g.get(["z_b"])[0] == pytest.approx(0.002)


def test_state_restore_does_not_parse_the_table_again(fmu_dir, tmp_path):
    """The parsed table stays with the instance: restoring a state works after the file
    is gone (it was parsed again on every restore, 11-24 s for 1e6 rows)."""
    f = tmp_path / "motion.csv"
    f.write_text("time,x_b\n0,0\n1,0.001\n2,0.003\n")
    with _open(fmu_dir, "GroundVibration", mode="table", table_file=str(f)) as g:
        g.fmu.doStep(0.0, 0.5)
        s = g.fmu.getFMUstate()
        g.fmu.doStep(0.5, 0.5)
        first = g.get(["x_b", "v_xb"])
        f.unlink()
        g.fmu.setFMUstate(s)
        g.fmu.doStep(0.5, 0.5)
        assert g.get(["x_b", "v_xb"]) == first
        g.fmu.freeFMUstate(s)


def test_memory_is_flat_over_a_thousand_instances(fmu_dir):
    """Instantiate, step and free: after 1000 warm-up cycles, 2000 more grow resident
    memory by less than 512 kB (0.25 kB per instance; pythonfmu's binary leaked about
    1.2 kB, and 48 kB before the slave fixes) and sys.path not at all."""
    import subprocess
    import sys
    code = f"""
import gc, sys
from cosim.run.fmi import FmuInstance, fmi2Error
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1])
def cycle():
    inst = FmuInstance({str(fmu_dir / "AvisPlant.fmu")!r}, "x").initialize()
    inst.fmu.doStep(0.0, 2.5e-4)
    inst.close()
for _ in range(1000):
    cycle()
gc.collect()
r0, n0 = rss(), len(sys.path)
for _ in range(2000):
    cycle()
gc.collect()
print(rss() - r0, len(sys.path) - n0)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    grown_kb, path_entries = map(int, r.stdout.split())
    assert path_entries == 0
    assert grown_kb < 512, grown_kb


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
