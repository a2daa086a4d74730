"""Native linear steps: the step programs, their interpreter, and the C binary against Python."""

import numpy as np
import pytest

from cosim.core.control_law import SampledController
from cosim.core.ground import STEP_TIME_TOL, Steps
from cosim.core.linalg import matvec, ordered_matvec
from cosim.core.model import AvisModel
from cosim.core.plant import Plant
from cosim.fmu.native import (
    CODE_HEADER,
    MAX_OPS,
    OP_WIDTH,
    OPS,
    STEP,
    TIME,
    NativeBlock,
    accepts,
    run_program,
)
from cosim.fmu.native import H as SLOT_H

# --- the fixed summation order --------------------------------------------------------


def test_ordered_matvec_sums_left_to_right_bit_for_bit():
    rng = np.random.default_rng(1)
    M = rng.standard_normal((7, 13)) * 10.0 ** rng.integers(-8, 8, (7, 13))
    x = rng.standard_normal(13) * 10.0 ** rng.integers(-8, 8, 13)
    expected = np.empty(7)
    for i in range(7):          # the C loop: acc = m0 x0; acc += mk xk, each product rounded
        acc = M[i, 0] * x[0]
        for k in range(1, 13):
            acc = acc + M[i, k] * x[k]
        expected[i] = acc
    np.testing.assert_array_equal(ordered_matvec(M, x), expected)
    # the same product as BLAS's, to rounding: 13 terms of mixed magnitude
    scale = np.abs(M) @ np.abs(x)
    assert np.all(np.abs(ordered_matvec(M, x) - M @ x) <= 13 * np.finfo(float).eps * scale)


def test_ordered_matvec_is_exact_on_integers():
    M = np.arange(12.0).reshape(3, 4)
    x = np.array([1.0, -2.0, 3.0, -4.0])
    np.testing.assert_array_equal(ordered_matvec(M, x), M @ x)
    assert matvec(False)(M, x).tolist() == (M @ x).tolist()
    assert matvec(True) is ordered_matvec


# --- programs and their interpreter ---------------------------------------------------


def test_run_program_semantics_of_every_operation():
    nb = NativeBlock(40)
    W = nb.block
    V = np.arange(10.0) + 0.5
    a, b, m, y, t, tab = (nb.alloc(n) for n in (3, 3, 6, 2, 3, 2 + 3 * 2))
    W[a:a + 3] = [1.0, 2.0, 3.0]
    W[TIME], W[SLOT_H] = 2.0, 0.25          # as the C binary sets them before running
    nb.begin(0.25)
    nb.put(m, [[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]])
    nb.put(tab, [1.0, 3.0, 10.0, 11.0, 20.0, 21.0, 30.0, 31.0])  # thresholds 1, 3; rows
    nb.op("LOAD", b, 4, 3)                       # b = V[4:7]
    nb.op("GEMV", y, m, a, 2, 3)                 # y = M a
    nb.op("ADD", t, a, b, 3)
    nb.op("SUB", a, a, b, 3)                     # in place
    nb.op("SCALE", b, b, 3, SLOT_H)              # b *= h
    nb.op("COPY", t + 1, y, 2)
    nb.op("TABLE", y, tab, 2, tab + 2, 2)        # t = 2: one threshold passed, row 1
    nb.op("STORE", 0, t, 3)
    nb.commit()
    assert W[STEP] == 0.25 and nb.code[1] == 8
    run_program(nb.code, W, V)
    np.testing.assert_array_equal(W[a:a + 3], [1.0 - 4.5, 2.0 - 5.5, 3.0 - 6.5])
    np.testing.assert_array_equal(W[b:b + 3], [4.5 * 0.25, 5.5 * 0.25, 6.5 * 0.25])
    np.testing.assert_array_equal(W[y:y + 2], [20.0, 21.0])
    np.testing.assert_array_equal(V[:3], [1.0 + 4.5, 14.0, 12.0])    # t = [a0 + b0; M a]
    np.testing.assert_array_equal(V[3:], np.arange(3.0, 10.0) + 0.5)


def test_table_lookup_counts_thresholds_at_or_below_the_time():
    nb = NativeBlock(20)
    thr, rows, y = nb.alloc(2), nb.alloc(3), nb.alloc(1)
    nb.begin(1.0)
    nb.put(thr, [1.0, 2.0])
    nb.put(rows, [0.0, 1.0, 2.0])
    nb.op("TABLE", y, thr, 2, rows, 1)
    nb.commit()
    for t, k in ((0.5, 0), (np.nextafter(1.0, 0.0), 0), (1.0, 1), (1.5, 1), (2.0, 2), (9.0, 2)):
        nb.block[TIME] = t
        run_program(nb.code, nb.block, np.zeros(1))
        assert nb.block[y] == k, t


def test_native_block_refuses_what_does_not_fit():
    nb = NativeBlock(4)
    nb.alloc(3)
    with pytest.raises(ValueError, match=r"native block of 9 doubles is full: 8 used, 2 more"):
        nb.alloc(2)
    nb.begin(1.0)
    with pytest.raises(ValueError, match="COPY: 6 fields, at most 5"):
        nb.op("COPY", 1, 2, 3, 4, 5, 6)
    for _ in range(MAX_OPS + 1):
        nb.op("COPY", 2, 3, 1)
    with pytest.raises(ValueError, match=f"a program of {MAX_OPS + 1} operations; at most"):
        nb.commit()
    bad = nb.code.copy()
    bad[1], bad[CODE_HEADER] = 1, 99
    with pytest.raises(ValueError, match="unknown opcode 99 in operation 0"):
        run_program(bad, nb.block, np.zeros(1))
    bad[0] = 7
    with pytest.raises(ValueError, match="code version 7, expected 1"):
        run_program(bad, nb.block, np.zeros(1))
    assert set(OPS.values()) == set(range(1, 9)) and OP_WIDTH == 6


def test_the_header_accepts_the_steps_the_python_step_would_take():
    nb = NativeBlock(8)
    nb.begin(0.5)
    nb.commit()
    assert accepts(nb.block, 0.5) and not accepts(nb.block, np.nextafter(0.5, 1.0))
    nb.begin(0.5)
    nb.accept(0.5, 1e-9)                 # the plant: its discretiser's tolerance
    nb.commit()
    assert accepts(nb.block, 0.5 * (1 + 0.9e-9)) and not accepts(nb.block, 0.5 * (1 + 3e-9))
    nb.begin(0.5)
    nb.accept(0.5, np.inf, 0.75)         # the controller: any step up to max_step
    nb.commit()
    assert accepts(nb.block, 1e-6) and accepts(nb.block, 0.75)
    assert not accepts(nb.block, 0.76)
    for h in (0.0, -0.5, np.inf, np.nan):
        assert not accepts(nb.block, h)
    nb.clear()
    nb.begin(0.5)                        # half-built: no step is accepted
    assert not accepts(nb.block, 0.5)
    # the discretiser tries the last map first with the same test
    from cosim.core.discretize import PlantDiscretizer
    disc = PlantDiscretizer(AvisModel())
    a, b = disc(1e-3), disc(1e-3 * (1 + 1.5e-9))
    assert b is not a                    # outside the tolerance: a map of its own
    assert disc(1e-3 * (1 + 0.7e-9)) is b    # within both: the last one used, as in C


def test_a_withdrawn_program_is_empty_and_a_new_one_is_invisible_until_committed():
    nb = NativeBlock(8)
    nb.begin(0.5)
    nb.op("COPY", 2, 3, 1)
    nb.commit()
    assert nb.code[1] == 1 and nb.block[STEP] == 0.5
    nb.begin(0.25)
    assert nb.code[1] == 0 and nb.block[STEP] == 0.0       # half-built: nothing runs
    nb.commit()
    nb.clear()
    assert nb.code[1] == 0


# --- the tables of the ground source ----------------------------------------------------


def test_ideal_steps_tabulate_bit_for_bit():
    sig = Steps(time=(1.0, 2.0, 2.0, 0.5, 3.0, 1.0), amplitude=(0.01, -0.02, 0.03, 1e-3, 0.5,
                                                                -0.25))
    thr, rows = sig.tabulated()
    np.testing.assert_array_equal(thr, np.unique(sig.time - STEP_TIME_TOL))
    assert rows.shape == (thr.size + 1, 12)
    ts = np.concatenate([thr, np.nextafter(thr, -np.inf), np.nextafter(thr, np.inf),
                         [-1.0, 0.0, 0.75, 2.5, 100.0]])
    for t in ts:
        k = int(np.count_nonzero(t >= thr))
        q, dq = sig(t)
        # bit for bit, signs of zero included
        assert rows[k].tobytes() == np.concatenate([q, dq]).tobytes(), t
    assert Steps(rise_time=0.1).tabulated() is None


# --- the cores keep their state in place ------------------------------------------------


def test_plant_and_law_update_their_state_buffers_in_place(designed):
    model = AvisModel()
    buf = np.zeros(18)
    plant = Plant(model.params, state=buf, ordered=True)
    u = np.linspace(-1.0, 1.0, 20)
    plant.step(0.0, 2.5e-4, u)
    assert plant.stepper.z.base is buf and np.any(buf[:12] != 0.0)
    np.testing.assert_array_equal(buf[12:], u[8:14] + 2.5e-4 * u[14:])
    g = designed["noninteracting"]
    sbuf = np.zeros(14)
    law = SampledController(model, g.F, g.G, g.Kff, state=sbuf, ordered=True)
    f = law.step(2.5e-4, np.linspace(0.0, 1e-3, 28), np.full(6, 1e-3))
    np.testing.assert_array_equal(sbuf[6:], f)
    law.v = np.ones(6)
    assert np.all(sbuf[:6] == 1.0)
    with pytest.raises(ValueError, match=r"state must be a contiguous float64 array of shape "
                                         r"\(14,\), got \(3,\)"):
        SampledController(model, g.F, g.G, g.Kff, state=np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(18,\), got \(18, 1\)"):
        Plant(model.params, state=np.zeros((18, 1)))


def test_ordered_and_blas_cores_agree_to_rounding(designed):
    """The order changes only rounding: the Fig. 4 loop agrees to 1e-12 of its peak."""
    from cosim.core.monolithic import sampled_loop
    model = AvisModel()
    g = designed["noninteracting"]
    n = 8000                                    # 2 s at 0.25 ms: the x and y steps
    _, qa, _, fa = sampled_loop(model, g, Steps(), 2.5e-4, n)
    _, qb, _, fb = sampled_loop(model, g, Steps(), 2.5e-4, n,
                                plant=Plant(model.params, ordered=True))
    assert np.abs(qa - qb).max() <= 1e-12 * np.abs(qa).max()


# --- the C binary against the Python path, through the FMUs ------------------------------

H = 2.5e-4


def _spec(fmu_dir, native, name="paper-steps", controller="noninteracting", start=None, **kw):
    from cosim.run.scenarios import scenario
    spec = scenario(name, fmu_dir, controller, **kw)
    for inst in spec.instances:
        inst.start_values["native_step"] = native
        inst.start_values.update((start or {}).get(inst.name, {}))
    return spec


def _run(fmu_dir, native, **kw):
    """A run and each instance's count of native steps."""
    from cosim.run.master import Session, simulate
    with Session() as session:
        res = simulate(_spec(fmu_dir, native, **kw), session=session)
        counts = {i.name: i.value("native_steps") for i in session.instances.values()}
    return res, counts


def _assert_same_run(a, b):
    """Bit for bit (signs of zero included): 1e-15 of each output's peak, nothing to spare."""
    np.testing.assert_array_equal(a.time, b.time)
    names = a.data.dtype.names
    assert names == b.data.dtype.names and len(names) > 1
    for n in names[1:]:
        np.testing.assert_array_equal(a[n], b[n], err_msg=n)     # says where, if not
        assert a[n].tobytes() == b[n].tobytes(), n


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("controller", ["noninteracting", "its"])
def test_fig4_run_is_the_same_natively_and_in_python(fmu_dir, controller):
    """The full 7 s of Fig. 4 at the controller step: every recorded output, every step."""
    a, na = _run(fmu_dir, True, controller=controller)
    b, nb = _run(fmu_dir, False, controller=controller)
    _assert_same_run(a, b)
    n = a.time.size - 1
    # the first step runs in Python, which then publishes the program
    assert na == {"ground": n - 1, "plant": n - 1, "controller": n - 1}
    assert nb == {"ground": 0, "plant": 0, "controller": 0}
    assert np.abs(a["plant.x"]).max() > 1e-6        # the run has something to compare


# (scenario options, start values per instance, instances that must run natively)
CASES = {
    "half-step": (dict(step=5e-4, stop=3.0), {}, {"ground", "plant", "controller"}),
    "heavier-plate, no feedforward": (
        dict(stop=3.0), {"plant": {"m": 320.0}, "controller": {"ground_feedforward": False}},
        {"ground", "plant", "controller"}),
    "positioning": (dict(name="positioning", stop=3.0), {}, {"ground", "plant",
                                                               "controller"}),
    "sine ground (in Python)": (dict(name="sine", stop=1.0), {}, {"plant", "controller"}),
    "raised-cosine steps (in Python)": (dict(stop=2.5, rise_time=0.01), {},
                                        {"plant", "controller"}),
    "noise (plant in Python)": (dict(stop=1.0), {"plant": {"sensor_noise_d": 1e-7}},
                                {"ground", "controller"}),
    "saturation (in Python)": (dict(stop=2.0), {"plant": {"force_limit": 500.0},
                                                "controller": {"force_limit": 500.0}},
                               {"ground"}),
    "failed actuator (plant in Python)": (dict(stop=1.0), {"plant": {"actuator_gain[3]": 0.0}},
                                          {"ground", "controller"}),
    "sensor fault (plant in Python)": (dict(stop=1.5), {"plant": {"sensor_fault[2]": 2,
                                                                  "sensor_fault_value[2]": 1e-4}},
                                       {"ground", "controller"}),
}


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_sample_of_runs_is_the_same_natively_and_in_python(fmu_dir, case):
    kw, start, native = CASES[case]
    a, na = _run(fmu_dir, True, start=start, **kw)
    b, _ = _run(fmu_dir, False, start=start, **kw)
    _assert_same_run(a, b)
    n = a.time.size - 1
    assert {k for k, c in na.items() if c == n - 1} == native
    assert all(c == 0 for k, c in na.items() if k not in native)


@pytest.mark.integration
@pytest.mark.slow
def test_payload_change_goes_native_after_the_switch(fmu_dir):
    start = {"plant": {"payload_mass": 40.0, "payload_time": 0.5}}
    a, na = _run(fmu_dir, True, start=start, stop=1.0)
    b, _ = _run(fmu_dir, False, start=start, stop=1.0)
    _assert_same_run(a, b)
    # Python up to and including the switch at 0.5 s, natively after it
    assert na["plant"] == round(0.5 / H) - 1


@pytest.mark.integration
@pytest.mark.slow
def test_sweep_sample_is_the_same_natively_and_in_python(fmu_dir, tmp_path):
    from cosim.apps.sweep import SweepSpec, run_sweep
    off = {f"{i}.native_step": False for i in ("ground", "plant", "controller")}
    rows = {}
    for label, start in (("native", {}), ("python", off)):
        sweep = SweepSpec("paper-steps", ["noninteracting", "its"],
                          sample={"plant.m": ("uniform", 250.0, 330.0)}, runs=2, seed=3,
                          scenario_kwargs={"stop": 2.0}, start=start)
        got, failed = run_sweep(sweep, fmu_dir, tmp_path / label, scheduler="serial",
                                progress=False)
        assert failed == 0 and len(got) == 4
        rows[label] = got
    metrics = [k for k in rows["native"][0] if k.startswith(("peak", "rms", "settle", "iae",
                                                              "cross"))]
    assert metrics
    for a, b in zip(rows["native"], rows["python"], strict=True):
        assert a["plant.m"] == b["plant.m"]
        assert [a[k] for k in metrics] == [b[k] for k in metrics]


def _open(fmu_dir, name, native=True, **start):
    from cosim.run.fmi import FmuInstance
    return FmuInstance(fmu_dir / f"{name}.fmu", "i", {"native_step": native, **start}
                       ).initialize()


def _plant_io(inst):
    ins = [v.valueReference for v in inst.md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in inst.md.modelVariables if v.causality == "output"]
    return ins, outs


def _drive(inst, inputs, k0=0, h=H):
    """Set each row of ``inputs``, step, read the outputs: one row per step."""
    ins, outs = _plant_io(inst)
    rows = []
    for k, u in enumerate(inputs, start=k0):
        inst.fmu.setReal(ins, list(u))
        inst.fmu.doStep(k * h, h)
        rows.append(inst.fmu.getReal(outs))
    return np.array(rows)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("name", ["AvisPlant", "NoninteractingController"])
def test_random_inputs_and_state_restore_agree_bit_for_bit(fmu_dir, name):
    """Random inputs reach every entry of the step maps; a state taken mid-run, natively,
    restores (directly and through its bytes) to the same continuation."""
    rng = np.random.default_rng(7)
    with _open(fmu_dir, name) as a, _open(fmu_dir, name, native=False) as b:
        ins, _ = _plant_io(a)
        scale = 1e-3 if name != "AvisPlant" else 1.0
        u = rng.standard_normal((300, len(ins))) * scale
        ya1, yb1 = _drive(a, u[:100]), _drive(b, u[:100])
        state = a.fmu.getFMUstate()
        blob = a.fmu.serializeFMUstate(state)
        ya2, yb2 = _drive(a, u[100:], 100), _drive(b, u[100:], 100)
        np.testing.assert_array_equal(np.vstack([ya1, ya2]), np.vstack([yb1, yb2]))
        assert np.vstack([ya1, ya2]).tobytes() == np.vstack([yb1, yb2]).tobytes()
        assert a.value("native_steps") == 299 and b.value("native_steps") == 0
        for restore in (state, a.fmu.deSerializeFMUstate(blob)):
            a.fmu.setFMUstate(restore)
            np.testing.assert_array_equal(_drive(a, u[100:], 100), ya2)
        a.fmu.freeFMUstate(state)


@pytest.mark.integration
@pytest.mark.slow
def test_every_check_still_holds_while_a_program_is_published(fmu_dir):
    from fmpy.fmi1 import FMICallException
    with _open(fmu_dir, "NoninteractingController", max_step=3e-4) as c:
        for k in range(3):
            c.fmu.doStep(k * H, H)
        assert c.value("native_steps") == 2
        with pytest.raises(FMICallException):                  # not the instance's time
            c.fmu.doStep(5 * H, H)
        assert "instance is at t = 0.00075 s" in c.messages()[-1]
        with pytest.raises(FMICallException):                  # above max_step
            c.fmu.doStep(3 * H, 2 * H)
        assert "exceeds max_step" in c.messages()[-1]
        # the refusal put the instance in the error state: nothing runs natively any more
        with pytest.raises(FMICallException):
            c.fmu.doStep(3 * H, H)
        assert c.value("native_steps") == 2
        c.fmu.reset()
        assert c.value("native_steps") == 0
        c.initialize()
        for k in range(4):
            c.fmu.doStep(k * H, H)
        assert c.value("native_steps") == 3
        # the law's program takes any step up to max_step: h only scales the integration
        for k in range(3):
            c.fmu.doStep(4 * H + k * 1e-4, 1e-4)
        assert c.value("native_steps") == 6
        # a tuned gain withdraws the program: the next step is Python's
        c.set("G[1,1]", 1.0)
        c.fmu.doStep(4 * H + 3e-4, 1e-4)
        assert c.value("native_steps") == 6
        with pytest.raises(FMICallException):
            c.set("native_steps", 3)
        assert "native_steps is a diagnostic" in c.messages()[-1]
        c.fmu.terminate()
        with pytest.raises(FMICallException):
            c.fmu.doStep(4 * H + 4e-4, 1e-4)
        assert "terminated" in c.messages()[-1]
    with _open(fmu_dir, "AvisPlant") as p:
        for k in range(3):
            p.fmu.doStep(k * H, H)
        # the plant's map is for one step size: another goes to Python, which publishes
        # the program for it
        for k in range(3):
            p.fmu.doStep(3 * H + k * 1e-4, 1e-4)
        assert p.value("native_steps") == 2 + 2


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning", "ignore:invalid:RuntimeWarning")
def test_a_diverging_loop_fails_at_the_same_step_natively(fmu_dir):
    """Outputs that overflow go to Python, which fails the instance as it always has."""
    from cosim.core.gains import load_gains
    from cosim.run.master import MasterError, simulate
    g = load_gains(fmu_dir / "gains.json")["noninteracting"]
    bad = {f"F[{i + 1},{j + 1}]": -2.0 * g.F[i, j] for i in range(6) for j in range(12)}
    errors = []
    for native in (True, False):
        with pytest.raises(MasterError, match="outputs are not finite") as info:
            simulate(_spec(fmu_dir, native, start={"controller": bad}, stop=3.0))
        errors.append(info.value)
    a, b = errors
    assert (a.step, a.function, a.instance, str(a)) == (b.step, b.function, b.instance, str(b))
    _assert_same_run(a.result, b.result)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("name, old, new", [
    # a store past the end of the value array (after the stores of the outputs)
    ("AvisPlant", b'nb.op("STORE", self.sl_o.start, self.w_y, self.NY)',
     b'nb.op("STORE", self.sl_o.start, self.w_y, self.NY); nb.op("STORE", 10**6, 0, 1)'),
    # a product that writes over its own input
    ("AvisPlant", b'nb.op("GEMV", self.w_zn, self.w_phigu, zu, NZ, NZ + NU)',
     b'nb.op("GEMV", zu + 1, self.w_phigu, zu, NZ, NZ + NU)'),
    # a product whose size overflows
    ("AvisPlant", b'nb.op("GEMV", self.w_zn, self.w_phigu, zu, NZ, NZ + NU)',
     b'nb.op("GEMV", self.w_zn, self.w_phigu, zu, 2**40, 2**40)'),
    # a negative offset
    ("AvisPlant", b'nb.op("COPY", zu, st, NZ)', b'nb.op("COPY", zu, -1, NZ)'),
    # a write into the header (the step size the binary accepts)
    ("AvisPlant", b'nb.op("COPY", st, self.w_zn, NZ)', b'nb.op("COPY", 1, self.w_zn, NZ)'),
    # an unknown operation
    ("AvisPlant", b'nb.op("COPY", st, self.w_zn, NZ)',
     b'nb._ops.append([42, st, self.w_zn, NZ])'),
    # a table whose rows run past the block
    ("GroundVibration", b'nb.op("TABLE", self.w_y, self.w_thr, thr.size, self.w_rows, self.NY)',
     b'nb.op("TABLE", self.w_y, self.w_thr, thr.size + 1, self.w_rows, 10**6)'),
])
def test_the_binary_refuses_a_malformed_program_and_runs_in_python(fmu_dir, tmp_path, name,
                                                                   old, new):
    """Every field is checked before anything runs: the instance warns once and goes on
    in Python, with the numbers of an FMU whose native steps are off."""
    import subprocess
    import sys

    from cosim.fmu.build import FMU_NAMES

    from .reference import rewrite_fmu

    def edit(text):
        assert text.count(old) == 1
        return text.replace(old, new)
    good = fmu_dir / f"{name}.fmu"
    bad = rewrite_fmu(good, tmp_path / f"{name}.fmu",
                      f"resources/{FMU_NAMES[name][1]}_core/shell.py", edit)
    # a process of its own: in this one, the FMU's modules are loaded already
    code = f"""
import numpy as np
from cosim.run.fmi import FmuInstance
ys = []
for path, native in (({str(bad)!r}, True), ({str(good)!r}, False)):
    inst = FmuInstance(path, "p", {{"native_step": native}}).initialize()
    ins = [v.valueReference for v in inst.md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in inst.md.modelVariables if v.causality == "output"]
    rows = []
    for k in range(20):
        inst.fmu.setReal(ins, [float(k % 3)] * len(ins))
        inst.fmu.doStep(k * 2.5e-4, 2.5e-4)
        rows.append(inst.fmu.getReal(outs))
    assert inst.value("native_steps") == 0
    warn = [m for m in inst.messages(1) if "native step program is malformed" in m]
    assert len(warn) == (1 if native else 0), inst.messages(0)
    ys.append(np.array(rows))
    inst.close()
assert np.array_equal(ys[0], ys[1])
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


@pytest.mark.integration
@pytest.mark.slow
def test_jittered_steps_run_natively_with_the_same_numbers(fmu_dir):
    """Hosts that accumulate time and step by differences of times (fmusim) pass step
    sizes that differ in the last bits: still native, still bit for bit."""
    times = [0.0]
    for _ in range(400):
        times.append(times[-1] + H)            # accumulated, as such hosts do
    steps = np.diff(times)
    assert len(set(steps.tolist())) > 1         # the jitter is there
    ys, counts = [], []
    for native in (True, False):
        rng = np.random.default_rng(11)
        with _open(fmu_dir, "AvisPlant", native) as p, \
                _open(fmu_dir, "NoninteractingController", native) as c:
            ins, outs = _plant_io(p)
            cin, cout = _plant_io(c)
            rows = []
            for t, h in zip(times[:-1], steps, strict=True):
                p.fmu.setReal(ins, rng.standard_normal(len(ins)).tolist())
                c.fmu.setReal(cin, (1e-3 * rng.standard_normal(len(cin))).tolist())
                p.fmu.doStep(t, float(h))
                c.fmu.doStep(t, float(h))
                rows.append(p.fmu.getReal(outs) + c.fmu.getReal(cout))
            counts.append((p.value("native_steps"), c.value("native_steps")))
            ys.append(np.array(rows))
    np.testing.assert_array_equal(ys[0], ys[1])
    assert ys[0].tobytes() == ys[1].tobytes()
    assert counts == [(399, 399), (0, 0)]


# --- the slaves' own programs against their Python steps, in this process -----------------


def _shell(module, cls):
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "fmu_src" / f"{module}.py"
    spec = importlib.util.spec_from_file_location(f"native_test_{module}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    slave = getattr(mod, cls)(instance_name="s")
    slave.get_string([0])      # as the C binary does: the layout read, programs have a reader
    slave.vr_of = {v.name: vr for vr, v in slave.vars.items()}
    return slave


def _start(slave, **values):
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for name, value in values.items():
        slave.set_real([slave.vr_of[name]], [value])
    slave.exit_initialization_mode()


@pytest.mark.parametrize("module, cls, h", [("avis_plant", "AvisPlant", H),
                                            ("avis_controller", "AvisController", H),
                                            ("ground_vibration", "GroundVibration", 0.25)])
def test_each_slaves_program_is_its_python_step(module, cls, h, designed):
    """The program a slave publishes, run by the numpy interpreter on copies of its memory,
    gives the slave's next Python step bit for bit: state, outputs and time. (In this
    process there is no C binary: every step of the slave itself runs in Python.)"""
    from cosim.fmu.slave import FLAG_NATIVE
    s = _shell(module, cls)
    start = {}
    if cls == "AvisController":
        g = designed["noninteracting"]
        start = {f"{k}[{i + 1},{j + 1}]": float(M[i, j]) for k, M in
                 (("F", g.F), ("G", g.G), ("Kff", g.Kff))
                 for i in range(M.shape[0]) for j in range(M.shape[1])}
    _start(s, **start)
    ins = [vr for vr, v in s.vars.items() if v.causality.name == "input"]
    out_vr = next(vr for vr, v in s.vars.items() if v.causality.name == "output")
    outs = slice(s._out_slice.start, s._out_slice.stop)
    rng = np.random.default_rng(5)
    t = 0.0
    for k in range(40):
        u = rng.standard_normal(len(ins)) * (1e-3 if cls == "AvisController" else 1.0)
        if ins:
            s.set_real(ins, u.tolist())
        if k:      # the program published after the last step, on copies
            assert s._flags[FLAG_NATIVE] == 1 and accepts(s.native.block, h)
            vals, blk = s.real.copy(), s.native.block.copy()
            blk[SLOT_H], blk[TIME] = h, t + h
            run_program(s.native.code.copy(), blk, vals)
        assert s.do_step(t, h)
        t = t + h
        s.get_real([out_vr])                     # a read: the outputs are fresh now
        if k:
            assert vals[outs].tobytes() == s.real[outs].tobytes(), k
            assert blk[TIME] == s.native.block[TIME] == t, k
            state = (s.plant.stepper.state if cls == "AvisPlant" else
                     s.law.state if cls == "AvisController" else None)
            if state is not None:    # the core's state, which lives in the block
                assert state.base is s.native.block
                assert blk[s.w_state:s.w_state + state.size].tobytes() == state.tobytes(), k
    assert np.abs(s.real[outs]).max() > 0.0


def test_a_program_that_leaves_an_output_unstored_is_not_published():
    """The binary takes every output as fresh after a program: a partial one is refused,
    with a warning, and the steps stay in Python."""
    from cosim.fmu.slave import FLAG_NATIVE
    s = _shell("avis_plant", "AvisPlant")
    full = s.native_program

    def partial(h):
        ok = full(h)
        s.native._ops = [o for o in s.native._ops if o[0] != OPS["STORE"]]
        s.native.op("STORE", s.sl_o.start, s.w_y, s.NY - 1)     # one output short
        return ok
    s.native_program = partial
    _start(s)
    assert s.do_step(0.0, H)
    assert s._flags[FLAG_NATIVE] == 0 and s.native.code[1] == 0
    assert any("does not store every output" in m.msg for m in s._get_log_queue())
    s.native_program = full
    assert s.do_step(H, H)
    assert s._flags[FLAG_NATIVE] == 1


def test_no_program_is_built_without_the_binary_to_run_it():
    """Under pythonfmu's binary (or in a process of its own) nobody reads the layout: the
    Python steps do not pay for building programs."""
    import importlib.util
    from pathlib import Path

    from cosim.fmu.slave import FLAG_NATIVE
    path = Path(__file__).resolve().parents[1] / "fmu_src" / "avis_plant.py"
    spec = importlib.util.spec_from_file_location("native_test_unread", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = mod.AvisPlant(instance_name="s")
    _start(s)
    assert s.do_step(0.0, H)
    assert s._flags[FLAG_NATIVE] == 0 and s.native.code[1] == 0
    s.get_string([0])                    # the binary's handshake
    assert s.do_step(H, H)
    assert s._flags[FLAG_NATIVE] == 1 and s.native.code[1] > 0
