"""Step programs: the core's against its own steps, placing them, the checker, the interpreter."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from cosim.core.control_law import SampledController
from cosim.core.ground import STEP_TIME_TOL, GroundSignal, Sine, Steps
from cosim.core.model import AvisModel
from cosim.core.plant import Plant
from cosim.core.presets import paper_noninteracting
from cosim.core.program import StepProgram, region, slot, value
from cosim.fmu import abi
from cosim.fmu.abi import CODE_HEADER, FLAG_NATIVE, FLAG_READER, OP_WIDTH, STEP, TIME, H
from cosim.fmu.native import NativeBlock, ProgramError, accepts, check_program, run_program

HSTEP = 2.5e-4


def _placed(core_cls, program, values):
    """A block of the core's regions with ``program`` placed and committed."""
    nb = NativeBlock(core_cls.PROGRAM_REGIONS)
    placed = nb.place(program, values)
    nb.commit(placed, program.step, program.rtol, program.h_max)
    return nb


def _run(nb, V, t_new, h):
    run_program(nb.code, nb.block, V, h, t_new)   # H and TIME written first, as in C


# --- each core's program is its own step, bit for bit -----------------------------------


def test_the_plants_program_is_its_step_and_outputs_bit_for_bit():
    """Random inputs reach every entry of [Phi Gu] and C; a jittered step within the
    discretiser's tolerance runs the same map, and so does the program."""
    rng = np.random.default_rng(3)
    model = AvisModel()
    nb = NativeBlock(Plant.PROGRAM_REGIONS)
    plant = Plant(model.params, state=nb.region("state"), ordered=True)
    V = np.zeros(Plant.PROGRAM_VALUES["u"] + Plant.PROGRAM_VALUES["y"])
    values = {"u": slice(0, 20), "y": slice(20, 48)}
    twin = Plant(model.params, ordered=True)
    t = 0.0
    for k in range(50):
        h = HSTEP * (1 + (0.5e-9 if k % 3 else 0.0))
        u = rng.standard_normal(20)
        placed = nb.place(plant.program(h), values)
        prog = plant.program(h)
        nb.commit(placed, prog.step, prog.rtol, prog.h_max)
        assert accepts(nb.block, t, h)
        V[:20] = u
        _run(nb, V, t + h, h)
        twin.step(t, h, u)
        t += h
        assert nb.region("state").tobytes() == twin.stepper.state.tobytes(), k
        assert V[20:].tobytes() == twin.outputs(t).tobytes(), k
    assert np.abs(V[20:]).max() > 0.0
    # noise, faults, saturation, gains, payload: tests/test_native_scenarios.py; BLAS's
    # order has no program
    assert Plant(model.params).program(HSTEP) is None


def _gains(rng):
    """The paper's printed gains (no design run), with a feedforward gain to reach."""
    g = paper_noninteracting()
    g.Kff = rng.standard_normal((6, 12)) * 1e3
    return g


def test_the_controllers_program_is_its_step_bit_for_bit():
    rng = np.random.default_rng(4)
    model, g = AvisModel(), _gains(rng)
    nb = NativeBlock(SampledController.PROGRAM_REGIONS)
    law = SampledController(model, g.F, g.G, g.Kff, state=nb.region("state"), ordered=True)
    twin = SampledController(model, g.F, g.G, g.Kff, ordered=True)
    V = np.zeros(28 + 6 + 8)
    values = {"x": slice(0, 28), "r": slice(28, 34), "f": slice(34, 42)}
    for k in range(40):
        h = HSTEP * rng.uniform(0.2, 1.0)          # any step up to h_max
        prog = law.program(HSTEP, h_max=HSTEP)
        nb.commit(nb.place(prog, values), prog.step, prog.rtol, prog.h_max)
        assert accepts(nb.block, 0.0, h) and not accepts(nb.block, 0.0, 1.01 * HSTEP)
        V[:34] = rng.standard_normal(34) * 1e-3
        _run(nb, V, k * h, h)
        twin.step(h, V[:28].copy(), V[28:34].copy())
        assert nb.region("state").tobytes() == twin.state.tobytes(), k
        assert V[34:].tobytes() == twin.f.tobytes(), k
        if k == 20:                                   # feedforward off: the other gain
            law.ground_feedforward = twin.ground_feedforward = False
    assert np.abs(V[34:]).max() > 0.0
    law.force_limit = 100.0
    assert law.program(HSTEP) is None
    assert SampledController(model, g.F, g.G, g.Kff).program(HSTEP) is None


def test_the_sources_program_is_its_signal_bit_for_bit():
    sig = Steps(time=(1.0, 2.0, 2.0, 0.5, 3.0, 1.0), amplitude=(0.01, -0.02, 0.03, 1e-3, 0.5,
                                                                -0.25))
    nb = _placed(GroundSignal, sig.program(0.25), {"y": slice(0, 12)})
    V = np.zeros(12)
    thr = np.unique(sig.time - STEP_TIME_TOL)
    for t in np.concatenate([thr, np.nextafter(thr, -np.inf), np.nextafter(thr, np.inf),
                             [0.0, 0.75, 2.5, 100.0]]):
        _run(nb, V, t, 0.25)
        assert V.tobytes() == np.concatenate(sig(t)).tobytes(), t   # signs of zero too
    assert Sine(np.ones(6), np.ones(6)).program(0.25) is None
    assert Steps(rise_time=0.1).program(0.25) is None


def test_ideal_steps_tabulate_bit_for_bit():
    sig = Steps(time=(1.0, 2.0, 2.0, 0.5, 3.0, 1.0), amplitude=(0.01, -0.02, 0.03, 1e-3, 0.5,
                                                                -0.25))
    thr, rows = sig.tabulated()
    np.testing.assert_array_equal(thr, np.unique(sig.time - STEP_TIME_TOL))
    assert rows.shape == (thr.size + 1, 12)
    for t in np.concatenate([thr, np.nextafter(thr, -np.inf), [-1.0, 0.0, 2.5, 100.0]]):
        k = int(np.count_nonzero(t >= thr))
        assert rows[k].tobytes() == np.concatenate(sig(t)).tobytes(), t
    assert Steps(rise_time=0.1).tabulated() is None


def test_plant_and_law_update_their_state_buffers_in_place():
    model = AvisModel()
    buf = np.zeros(18)
    plant = Plant(model.params, state=buf, ordered=True)
    u = np.linspace(-1.0, 1.0, 20)
    plant.step(0.0, 2.5e-4, u)
    assert plant.stepper.z.base is buf and np.any(buf[:12] != 0.0)
    np.testing.assert_array_equal(buf[12:], u[8:14] + 2.5e-4 * u[14:])
    g = _gains(np.random.default_rng(0))
    sbuf = np.zeros(14)
    law = SampledController(model, g.F, g.G, g.Kff, state=sbuf, ordered=True)
    f = law.step(2.5e-4, np.linspace(0.0, 1e-3, 28), np.full(6, 1e-3))
    np.testing.assert_array_equal(sbuf[6:], f)
    law.v = np.ones(6)
    assert np.all(sbuf[:6] == 1.0)
    with pytest.raises(ValueError, match=r"state must be a contiguous float64 array of shape "
                                         r"\(14,\), got \(3,\)"):
        SampledController(model, g.F, g.G, g.Kff, state=np.zeros(3))


# --- the interpreter ---------------------------------------------------------------------

REGIONS = {"a": 3, "b": 3, "m": 6, "y": 2, "t": 3, "tab": 8}


def test_run_program_semantics_of_every_operation():
    """Each operation against its closed form (integers: exact in any order)."""
    nb = NativeBlock(REGIONS)
    V = np.arange(10.0) + 0.5
    nb.region("a")[:] = [1.0, 2.0, 3.0]
    ops = (("LOAD", region("b"), value("in"), 3),                     # b = V[4:7]
           ("GEMV", region("y"), region("m"), region("a"), 2, 3),     # y = M a
           ("ADD", region("t"), region("a"), region("b"), 3),
           ("SUB", region("a"), region("a"), region("b"), 3),         # in place
           ("SCALE", region("b"), region("b"), 3, slot("H")),         # b *= h
           ("COPY", region("t", 1), region("y"), 2),
           ("TABLE", region("y"), region("tab"), 2, region("tab", 2), 2),   # t = 2: row 1
           ("STORE", value("out"), region("t"), 3))
    consts = {"m": [[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]],
              "tab": [1.0, 3.0, 10.0, 11.0, 20.0, 21.0, 30.0, 31.0]}   # thresholds 1, 3
    nb.commit(nb.place(StepProgram(ops, consts, 0.25), {"in": slice(4, 7), "out": slice(0, 3)}),
              0.25, 0.0, np.inf)
    assert nb.block[STEP] == 0.25 and nb.code[1] == 8
    _run(nb, V, 2.0, 0.25)
    W = nb.block
    np.testing.assert_array_equal(nb.region("a"), [1.0 - 4.5, 2.0 - 5.5, 3.0 - 6.5])
    np.testing.assert_array_equal(nb.region("b"), [4.5 * 0.25, 5.5 * 0.25, 6.5 * 0.25])
    np.testing.assert_array_equal(nb.region("y"), [20.0, 21.0])
    np.testing.assert_array_equal(V[:3], [1.0 + 4.5, 14.0, 12.0])      # t = [a0 + b0; M a]
    np.testing.assert_array_equal(V[3:], np.arange(3.0, 10.0) + 0.5)
    assert W[TIME] == 2.0 and W[H] == 0.25


def test_table_lookup_counts_thresholds_at_or_below_the_time():
    nb = NativeBlock({"thr": 2, "rows": 3, "y": 1})
    prog = StepProgram((("TABLE", region("y"), region("thr"), 2, region("rows"), 1),
                        ("STORE", value("y"), region("y"), 1)),
                       {"thr": [1.0, 2.0], "rows": [0.0, 1.0, 2.0]}, 1.0, np.inf)
    nb.commit(nb.place(prog, {"y": slice(0, 1)}), 1.0, np.inf, np.inf)
    for t, k in ((0.5, 0), (np.nextafter(1.0, 0.0), 0), (1.0, 1), (1.5, 1), (2.0, 2), (9.0, 2)):
        V = np.zeros(1)
        _run(nb, V, t, 1.0)
        assert V[0] == k, t


def test_placing_refuses_what_does_not_fit_its_regions():
    nb = NativeBlock({"a": 3, "b": 2})
    vals = {"v": slice(0, 4)}
    for ops, consts, match in [
        ((("COPY", region("a"), region("b"), 3),), {}, r"operation 0 \(COPY\): src = b\[0:3\] "
                                                       r"leaves its block range of 2"),
        ((("LOAD", region("a"), value("v", 2), 3),), {}, r"v = v\[2:5\] leaves its value range"),
        ((("COPY", region("zz"), region("b"), 1),), {}, r"no block 'zz' in this slave"),
        ((("MOVE", region("a"), region("b"), 1),), {}, r"'MOVE' with 3 fields is not an "
                                                       r"operation of \['ADD'"),
        ((("COPY", region("a"), region("b")),), {}, r"'COPY' with 2 fields"),
        ((("COPY", region("a"), region("b"), 1),), {"b": np.ones(3)},
         r"constant 'b' of 3 doubles does not fit"),
        ((("COPY", region("a"), region("a", 1), 2),), {}, None),        # memmove: fine
        ((("ADD", region("a", 1), region("a"), region("b"), 2),), {},
         r"operation 0 \(ADD\): a overlaps the destination dst"),
    ]:
        prog = StepProgram(ops, consts, 1.0)
        if match is None:
            nb.place(prog, vals)
            continue
        with pytest.raises(ProgramError, match=match):
            nb.place(prog, vals)
        assert nb.code[1] == 0 and nb.block[STEP] == 0.0      # nothing published


def test_the_header_accepts_the_steps_the_python_step_would_take():
    nb = NativeBlock({"a": 1, "b": 1})
    prog = StepProgram((("COPY", region("a"), region("b"), 1),), {}, 0.5)
    placed = nb.place(prog, {})
    nb.commit(placed, 0.5, 0.0, np.inf)
    assert accepts(nb.block, 0.0, 0.5) and not accepts(nb.block, 0.0, np.nextafter(0.5, 1.0))
    nb.commit(placed, 0.5, 1e-9, np.inf)          # the plant: its discretiser's tolerance
    assert accepts(nb.block, 0.0, 0.5 * (1 + 0.9e-9))
    assert not accepts(nb.block, 0.0, 0.5 * (1 + 3e-9))
    nb.commit(placed, 0.5, np.inf, 0.75)          # the controller: any step up to max_step
    assert accepts(nb.block, 0.0, 1e-6) and accepts(nb.block, 0.0, 0.75)
    assert not accepts(nb.block, 0.0, 0.76)
    for h in (0.0, -0.5, np.inf, np.nan):
        assert not accepts(nb.block, 0.0, h)
    # a switch ahead: steps that start before one time and end before another
    nb.commit(placed, 0.5, 0.0, np.inf, start_before=2.0, end_before=3.0)
    assert accepts(nb.block, 1.5, 0.5) and not accepts(nb.block, 2.0, 0.5)
    assert accepts(nb.block, np.nextafter(2.5, 0.0) - 0.5, 0.5)
    nb.commit(placed, 0.5, 0.0, np.inf, end_before=3.0)
    assert accepts(nb.block, 2.0, 0.5) and not accepts(nb.block, 2.5, 0.5)
    nb.clear()
    assert not accepts(nb.block, 0.0, 0.5) and nb.code[1] == 0
    # the discretiser tries the last map first with the same test
    from cosim.core.discretize import PlantDiscretizer
    disc = PlantDiscretizer(AvisModel())
    a, b = disc(1e-3), disc(1e-3 * (1 + 1.5e-9))
    assert b is not a                    # outside the tolerance: a map of its own
    assert disc(1e-3 * (1 + 0.7e-9)) is b    # within both: the last one used, as in C


# --- malformed programs: the Python checker (the C binary's: tests/test_abi.py, test_native.py)

#: The source's native block [doubles]: its header and regions.
_GROUND_BLOCK = NativeBlock(GroundSignal.PROGRAM_REGIONS).block.size

# (slave, statements on ``rows``, the placed program's (n, OP_WIDTH) int64 rows, the message)
MALFORMED = {
    "store past the value array": (
        "AvisPlant", "rows = np.vstack([rows, [[3, 10**6, 5, 1, 0, 0]]])",
        r"operation 8 \(STORE\): v = 1000000 with 1 elements is outside the value array of 124"),
    "product over its own input": (
        "AvisPlant", "i = int(np.flatnonzero(rows[:, 0] == 4)[0]); rows[i, 1] = rows[i, 3] + 1",
        r"operation 2 \(GEMV\): src overlaps the destination dst"),
    "product size overflows": (
        "AvisPlant", "i = int(np.flatnonzero(rows[:, 0] == 4)[0]); rows[i, 4:6] = 2**40",
        r"operation 2 \(GEMV\): dst spans more elements than the block of 9355 holds"),
    "product with a huge column count": (
        "AvisPlant", "i = int(np.flatnonzero(rows[:, 0] == 4)[0]); rows[i, 4] = 1; "
                     "rows[i, 5] = 2**62",
        r"operation 2 \(GEMV\): mat spans more elements than the block of 9355 holds"),
    "negative offset": (
        "AvisPlant", "rows[0, 2] = -1",
        r"operation 0 \(COPY\): src = -1 with 12 elements is outside the block of 9355"),
    "negative count": (
        "AvisPlant", "rows[0, 3] = -5",
        r"operation 0 \(COPY\): n = -5 is negative"),
    "write into the header": (
        "AvisPlant", "rows[3, 1] = 1",
        r"operation 3 \(COPY\): dst = 1 writes into the block's header of 9"),
    "unknown opcode": (
        "AvisPlant", "rows[3, 0] = 42",
        r"operation 3: unknown opcode 42"),
    "a field past the operation's": (
        "AvisPlant", "rows[0, 5] = 7",
        r"operation 0 \(COPY\): field 5 = 7 is not one of COPY's; expected 0"),
    "scalar inside the destination": (
        "AvisPlant", "i = int(np.flatnonzero(rows[:, 0] == 7)[0]); rows[i, 4] = rows[i, 1]",
        r"operation 4 \(SCALE\): s overlaps the destination dst"),
    "table rows past the block": (
        "GroundVibration", "rows[0, 3] += 1; rows[0, 5] = 10**6",
        r"operation 0 \(TABLE\): dst spans more elements than the block of "
        rf"{_GROUND_BLOCK} holds"),
    # the operations of the scenarios beyond ideal steps, one case each
    "gain product past the block": (
        "AvisPlant+", "i = _op(rows, 'MUL'); rows[i, 4] = 2**40",
        r"operation 2 \(MUL\): dst spans more elements than the block of 9355 holds"),
    "clip bound inside its destination": (
        "AvisPlant+", "i = _op(rows, 'CLIP'); rows[i, 4] = rows[i, 1]",
        r"operation 3 \(CLIP\): lo overlaps the destination dst"),
    "select mask over its destination": (
        "AvisPlant+", "i = _op(rows, 'SELECT'); rows[i, 2] = rows[i, 1]",
        r"operation 11 \(SELECT\): mask overlaps the destination dst"),
    "stream of 2**40 rows": (
        "AvisPlant+", "i = _op(rows, 'STREAM'); rows[i, 4] = 2**40",
        r"operation 9 \(STREAM\): rows spans more elements than the block of 9355 holds"),
    "stream keys past the block": (
        "GroundVibration+", "i = _op(rows, 'STREAM_AT'); rows[i, 2] = 10**6",
        r"operation 0 \(STREAM_AT\): keys = 1000000 with 1024 elements is outside the block "
        rf"of {_GROUND_BLOCK}"),
}

#: Start values of the slaves of :data:`MALFORMED` ("+": every feature's operation on).
SLAVE_STARTS = {
    "AvisPlant": ("avis_plant", "AvisPlant", {}),
    "GroundVibration": ("ground_vibration", "GroundVibration", {}),
    "AvisPlant+": ("avis_plant", "AvisPlant", {
        "actuator_gain[2]": 0.5, "force_limit": 100.0, "sensor_noise_d": 1e-7,
        "sensor_fault[1]": 1, "sensor_fault[2]": 2, "sensor_fault[3]": 3,
        "sensor_fault[4]": 4, "sensor_fault_value[4]": 1e-6, "sensor_fault_time": 0.0}),
    "GroundVibration+": ("ground_vibration", "GroundVibration", {"mode": "sine"}),
}


def _op(rows, name):
    """The row of the first operation ``name``."""
    return int(np.flatnonzero(rows[:, 0] == abi.OP_BY_NAME[name].code)[0])


def shell(module, cls, designed=None):
    """A slave of ``fmu_src/<module>.py`` in this process, with a reader of its arrays
    (what the C binary's handshake does), initialised."""
    path = Path(__file__).resolve().parents[1] / "fmu_src" / f"{module}.py"
    spec = importlib.util.spec_from_file_location(f"programs_test_{module}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = getattr(mod, cls)(instance_name="s")
    assert s._gateway_buffers(abi.ABI) is not None
    s._flags[FLAG_READER] = 1
    s.vr_of = {v.name: vr for vr, v in s.vars.items()}
    return s


def malformed_code(name):
    """``(code, n_block, n_values)`` of case ``name``: the slave's own program, after
    one Python step, changed as the case says."""
    slave, statements, _ = MALFORMED[name]
    module, cls, start = SLAVE_STARTS[slave]
    s = shell(module, cls)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for var, x in start.items():
        setter = {str: s.set_string, int: s.set_integer, float: s.set_real}[type(x)]
        setter([s.vr_of[var]], [x])
    s.exit_initialization_mode()
    h = HSTEP if cls == "AvisPlant" else 0.25
    assert s.do_step(0.0, h) and s._flags[FLAG_NATIVE] == 1
    n = int(s.native.code[1])
    scope = {"np": np, "_op": _op, "rows": s.native.code[CODE_HEADER:CODE_HEADER + n * OP_WIDTH]
             .reshape(n, OP_WIDTH).copy()}
    exec(statements, scope)                      # noqa: S102 - the test's own text
    rows = np.asarray(scope["rows"], dtype=np.int64)
    code = np.zeros_like(s.native.code)             # the slave's: room for MAX_OPS
    code[0], code[1] = abi.CODE_VERSION, len(rows)
    code[CODE_HEADER:CODE_HEADER + rows.size] = rows.reshape(-1)
    return code, s.native.block.size, s.real.size


@pytest.mark.parametrize("name", list(MALFORMED))
def test_the_python_checker_refuses_each_malformed_program(name):
    code, nw, nv = malformed_code(name)
    msg = check_program(code, nw, nv)
    assert msg is not None and __import__("re").fullmatch(MALFORMED[name][2], msg), msg
    with pytest.raises(ProgramError, match=MALFORMED[name][2]):
        run_program(code, np.zeros(nw), np.zeros(nv), HSTEP, HSTEP)


def test_the_checker_refuses_a_bad_version_or_count():
    code = np.zeros(CODE_HEADER + 2 * OP_WIDTH, dtype=np.int64)
    hd = abi.HEADER
    code[0], code[1], code[2:5] = abi.CODE_VERSION, 1, [1, hd, hd + 1]     # COPY 0 doubles
    nw = hd + 5
    assert check_program(code, nw, 0) is None
    code[5] = 5                                  # n = 5: src leaves the block
    assert check_program(code, nw, 0) == (f"operation 0 (COPY): src = {hd + 1} with 5 "
                                          f"elements is outside the block of {nw}")
    code[5] = 1
    assert check_program(code, nw, 0) is None
    for count in (0, 3, -1):
        code[1] = count
        assert check_program(code, nw, 0) == f"{count} operations; expected 1 to 2"
    code[0], code[1] = 7, 1
    assert check_program(code, nw, 0) == f"code version 7; expected {abi.CODE_VERSION}"
    assert check_program(code[:1], nw, 0) == "a code array of 1 entries; expected at least 2"
