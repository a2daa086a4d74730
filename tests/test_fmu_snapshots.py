"""FMU states and instances: rollback, independence, crafted and ill-fitting states refused."""

import re

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from cosim.core.ground import GROUND_NAMES
from cosim.core.parameters import ACTUATORS, CONTROLLER_STEP, SENSORS_D, SENSORS_S
from cosim.run.fmi import FmuInstance, fmi2Error

from .test_fmus import POSE, _md, _open

pytestmark = [pytest.mark.integration, pytest.mark.slow]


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
