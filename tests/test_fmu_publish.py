"""A slave publishing its core's program, in this process: its Python step, bit for bit."""

import numpy as np
import pytest

from cosim.fmu.abi import FLAG_NATIVE, FLAG_READER, ROW, TIME
from cosim.fmu.native import ready, run_program

from .test_fmu_programs import shell

H = 2.5e-4


def _start(slave, **values):
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for name, value in values.items():
        if isinstance(value, str):
            slave.set_string([slave.vr_of[name]], [value])
        elif isinstance(value, int):
            slave.set_integer([slave.vr_of[name]], [value])
        else:
            slave.set_real([slave.vr_of[name]], [value])
    slave.exit_initialization_mode()


_FAULTS = {**{f"sensor_fault[{i + 1}]": m for i, m in enumerate([1, 2, 3, 4, 0, 4, 2, 1])},
           **{f"sensor_fault_value[{i + 1}]": v for i, v in
              enumerate([0.0, 1e-4, 0.0, 1e-6, 0.0, 2e-6, -3e-5, 0.0])},
           "sensor_fault_time": 7 * H}
#: (module, class, step, start values, steps Python takes at most): every feature a
#: scenario of the bench turns on, alone and together; the switches at 7 H (faults) and
#: 12 H (payload) fall inside the run, the plant's noise blocks of 256 rows run out four
#: times and the source's of 1024 once.
CASES = {
    "plant": ("avis_plant", "AvisPlant", H, {}, 1),
    "plant noise": ("avis_plant", "AvisPlant", H, {"sensor_noise_d": 1e-7,
                                                  "sensor_noise_s": 1e-6, "noise_seed": 3}, 6),
    "plant faults": ("avis_plant", "AvisPlant", H, _FAULTS, 7),
    "plant everything": ("avis_plant", "AvisPlant", H, {
        **_FAULTS, "sensor_noise_d": 1e-7, "noise_seed": 5, "force_limit": 0.5,
        "actuator_gain[8]": 0.25, "actuator_gain[2]": 0.0, "payload_mass": 3.0,
        "payload_time": 12 * H}, 9),
    "controller": ("avis_controller", "AvisController", H, {}, 1),
    "ideal steps": ("ground_vibration", "GroundVibration", 0.25, {}, 1),
    "raised-cosine steps": ("ground_vibration", "GroundVibration", H,
                            {"rise_time": 0.02, "step_time[1]": 10 * H}, 2),
    "sine": ("ground_vibration", "GroundVibration", H,
             {"mode": "sine", "amplitude[3]": 1e-6, "frequency[3]": 5.0}, 2),
    "chirp": ("ground_vibration", "GroundVibration", H,
              {"mode": "chirp", "amplitude[1]": 1e-6, "chirp_duration": 0.1}, 2),
    "vc": ("ground_vibration", "GroundVibration", H, {"mode": "vc", "seed": 4}, 2),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_slaves_program_is_its_python_step(case):
    """The program a slave publishes, run by the numpy interpreter on copies of its memory,
    gives the slave's next Python step bit for bit: state, outputs and time; and it is
    ready for every step but the few that need Python (a block of a stream used up, a
    fault or payload switch). (In this process there is no C binary: every step of the
    slave itself runs in Python.)"""
    from cosim.core.presets import paper_noninteracting
    module, cls, h, start, python_steps = CASES[case]
    s = shell(module, cls)
    start = dict(start)
    if cls == "AvisController":
        g = paper_noninteracting()
        g.Kff = np.random.default_rng(2).standard_normal((6, 12)) * 1e3
        start = {f"{k}[{i + 1},{j + 1}]": float(M[i, j]) for k, M in
                 (("F", g.F), ("G", g.G), ("Kff", g.Kff))
                 for i in range(M.shape[0]) for j in range(M.shape[1])}
    _start(s, **start)
    ins = [vr for vr, v in s.vars.items() if v.causality.name == "input"]
    out_vr = next(vr for vr, v in s.vars.items() if v.causality.name == "output")
    outs = s.variables.outputs
    rng = np.random.default_rng(5)
    n, not_ready = 1100, 0
    for k in range(n):
        t = k * h                                # the masters' grid
        u = rng.standard_normal(len(ins)) * (1e-3 if cls == "AvisController" else 1.0)
        if ins:
            s.set_real(ins, u.tolist())
        go = k and s._flags[FLAG_NATIVE] == 1 and ready(s.native.code, s.native.block, t, h)
        not_ready += not go
        if go:      # the program published after the last step, on copies
            vals, blk = s.real.copy(), s.native.block.copy()
            run_program(s.native.code.copy(), blk, vals, h, t + h)
        assert s.do_step(t, h)
        s.get_real([out_vr])                     # a read: the outputs are fresh now
        if go:
            assert vals[outs].tobytes() == s.real[outs].tobytes(), k
            assert blk[TIME] == s.native.block[TIME] == t + h, k
            state = (s.plant.stepper.state if cls == "AvisPlant" else
                     s.law.state if cls == "AvisController" else None)
            if state is not None:    # the core's state, which lives in the block
                assert state.base is s.native.block
                off = s.native.offsets["state"]
                assert blk[off:off + state.size].tobytes() == state.tobytes(), k
            # what the binary reads of its streams: the cursor moves as the Python's
            assert blk[ROW] == s.native.block[ROW] or s.native.block[ROW] == 0.0, k
    assert np.abs(s.real[outs]).max() > 0.0
    assert 1 <= not_ready <= python_steps, not_ready


def test_a_program_that_leaves_an_output_unstored_is_refused_once():
    """The binary takes every output as fresh after a program: a partial one is refused,
    with one warning, and every later step of the instance stays in Python, as the binary
    does with a program it refuses."""
    from cosim.core.program import StepProgram
    s = shell("avis_plant", "AvisPlant")
    full = s.native_program

    def partial(h):
        p = full(h)
        short = ("STORE",) + p.ops[-1][1:3] + (s.v.y.stop - s.v.y.start - 1,)   # one short
        return StepProgram(p.ops[:-1] + (short,), p.constants, p.step, p.rtol, p.h_max)
    s.native_program = partial
    _start(s)
    for k in range(3):
        assert s.do_step(k * H, H)
        assert s._flags[FLAG_NATIVE] == 0 and s.native.code[1] == 0
    warns = [m.msg for m in s._get_log_queue() if "does not store every output" in m.msg]
    assert warns == ["native step program refused: it does not store every output; this "
                     "instance runs every step in Python"]


def test_no_program_is_built_without_the_binary_to_run_it():
    """Under pythonfmu's binary (or in a process of its own) nobody holds the arrays: the
    Python steps do not pay for building programs."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "fmu_src" / "avis_plant.py"
    spec = importlib.util.spec_from_file_location("native_test_unread", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = mod.AvisPlant(instance_name="s")
    calls = []
    s.native_program = lambda h: calls.append(h)
    _start(s)
    assert s.do_step(0.0, H)
    assert s._flags[FLAG_NATIVE] == 0 and s.native.code[1] == 0 and calls == []
    s._flags[FLAG_READER] = 1                  # what the binary's handshake sets
    del s.native_program
    assert s.do_step(H, H)
    assert s._flags[FLAG_NATIVE] == 1 and s.native.code[1] > 0
