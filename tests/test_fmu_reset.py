"""fmi2Reset in place: the same state as a fresh instance, byte for byte, and the same runs."""

import numpy as np
import pytest

from cosim.fmu.state import encode_state

from .test_fmu_programs import shell
from .test_native import H, _plant_io

#: Start values that turn on what keeps state across steps: noise streams, faults with a
#: held value, saturation, a ground signal evaluated in blocks.
STARTS = {
    "AvisPlant": {"sensor_noise_d": 1e-7, "sensor_noise_s": 1e-6, "noise_seed": 3,
                  "sensor_fault[2]": 4, "sensor_fault_value[2]": 1e-6,
                  "sensor_fault[5]": 1, "sensor_fault_time": 0.05, "force_limit": 50.0,
                  "payload_mass": 10.0, "payload_time": 0.1},
    "GroundVibration": {"mode": "vc", "seed": 2},
    "NoninteractingController": {},
    "ItsController": {},
}
STEPS = 1500           # past a block of the streams (256 rows of noise, 1024 of a signal)


def _instance(fmu_dir, name):
    from cosim.run.fmi import FmuInstance
    return FmuInstance(fmu_dir / f"{name}.fmu", "i")


def _state_bytes(inst) -> bytes:
    s = inst.fmu.getFMUstate()
    try:
        return bytes(inst.fmu.serializeFMUstate(s))
    finally:
        inst.fmu.freeFMUstate(s)


def _run(inst, name, u):
    """Start values, initialisation, the steps with inputs ``u``: outputs per step and the
    native step count."""
    for k, v in STARTS[name].items():
        inst.start_values[k] = v
    inst.initialize()
    ins, outs = _plant_io(inst)
    rows = []
    for k, row in enumerate(u):
        if ins:
            inst.fmu.setReal(ins, list(row[:len(ins)]))
        inst.fmu.doStep(k * H, H)
        rows.append(inst.fmu.getReal(outs))
    return np.array(rows), inst.value("native_steps")


@pytest.mark.integration
@pytest.mark.parametrize("name", list(STARTS))
def test_a_reset_instance_is_a_fresh_one_byte_for_byte(fmu_dir, name):
    """After a run (a state taken and restored in it, a parameter changed, terminated),
    fmi2Reset gives the FMU state of a fresh instance, byte for byte, and then the fresh
    instance's run, bit for bit (natively as much)."""
    rng = np.random.default_rng(11)
    scale = 1e-3 if "Controller" in name else 1.0
    u = rng.standard_normal((STEPS, 40)) * scale
    with _instance(fmu_dir, name) as fresh, _instance(fmu_dir, name) as used, \
            _instance(fmu_dir, name) as twin:
        expect = _state_bytes(fresh)
        y1, n1 = _run(used, name, u)
        s = used.fmu.getFMUstate()
        used.fmu.doStep(STEPS * H, H)
        used.fmu.setFMUstate(s)
        used.fmu.freeFMUstate(s)
        used.fmu.terminate()
        used.fmu.reset()
        assert used.value("native_steps") == 0
        assert _state_bytes(used) == expect
        used.fmu.reset()                  # the state call applied the parameters: again
        used.start_values.clear()
        y2, n2 = _run(used, name, u)
        y3, n3 = _run(twin, name, u)
        assert y1.tobytes() == y2.tobytes() == y3.tobytes()
        assert n1 == n2 == n3 and n1 >= 0.99 * STEPS
        assert np.abs(y1).max() > 0.0


@pytest.mark.parametrize("module, cls", [("avis_plant", "AvisPlant"),
                                         ("ground_vibration", "GroundVibration"),
                                         ("avis_controller", "AvisController")])
def test_reset_in_place_keeps_the_arrays_the_binary_holds(module, cls):
    """In this process: the same array objects (the binary's views stay valid), with the
    contents and attributes of a fresh slave, and what a run added dropped."""
    s, fresh = shell(module, cls), shell(module, cls)
    held = [np.zeros_like(a) if c is None else c for a, c in zip(
        (s.real, s._fast_in, s._flags, s.native.block, s.native.code), s._fresh[2],
        strict=True)]
    arrays = (s.real, s._fast_in, s._flags, s.native.block, s.native.code)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    for k in range(5):
        assert s.do_step(k * H, H)
    s.terminate()
    assert s._reset_in_place()
    for a, b, c in zip(arrays, (s.real, s._fast_in, s._flags, s.native.block, s.native.code),
                       held, strict=True):
        assert a is b
        assert a.tobytes() == c.tobytes() or a is s._flags
    assert s._flags.tobytes() == fresh._flags.tobytes()        # FLAG_READER kept: 1
    assert s.native.block.tobytes() == fresh.native.block.tobytes()
    assert s._fmi_state == "instantiated" and s._params_changed
    extra = {"_fmu_guid", "vr_of"}          # a cache; the test's own (set after the handshake)
    assert set(s.__dict__) - extra == set(fresh.__dict__) - extra
    tree_s, tree_f = s._get_fmu_state(), fresh._get_fmu_state()
    assert encode_state(tree_s["model"], tree_s["guid"], tree_s["tree"]) == \
        encode_state(tree_f["model"], tree_f["guid"], tree_f["tree"])


def test_a_slave_that_kept_nothing_is_created_again():
    s = shell("avis_plant", "AvisPlant")
    del s._fresh
    assert s._reset_in_place() is False
