"""Native linear steps: the C binary's programs against the Python path, through the FMUs.

The programs themselves (the core's against its steps, placing, the checker, the numpy
interpreter) are tests/test_fmu_programs.py; a slave publishing them,
tests/test_fmu_publish.py; the C checker and interpreter against their numpy twins,
tests/test_abi.py.
"""

import numpy as np
import pytest

from cosim.core.ground import Steps
from cosim.core.linalg import matvec, ordered_matvec
from cosim.core.model import AvisModel
from cosim.core.plant import Plant

from .test_fmu_programs import MALFORMED, SLAVE_STARTS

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


def test_ordered_and_blas_cores_agree_to_rounding():
    """The order changes only rounding: the Fig. 4 loop agrees to 1e-12 of its peak (the
    paper's printed gains: no design run)."""
    from cosim.core.monolithic import sampled_loop
    from cosim.core.presets import paper_noninteracting
    model = AvisModel()
    g = paper_noninteracting()
    n = 8000                                    # 2 s at 0.25 ms: the x and y steps
    _, qa, _, fa = sampled_loop(model, g, Steps(), 2.5e-4, n)
    _, qb, _, fb = sampled_loop(model, g, Steps(), 2.5e-4, n,
                                plant=Plant(model.params, ordered=True))
    assert np.abs(qa).max() > 1e-6                # the steps moved the table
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
    # every bench scenario: tests/test_native_scenarios.py; these beyond the bench's
    "saturation of both": (dict(stop=2.0), {"plant": {"force_limit": 500.0},
                                            "controller": {"force_limit": 500.0}},
                           {"ground", "plant"}),
    "noise, faults and a payload together": (
        dict(stop=1.0, rise_time=0.01), {"plant": {
            "sensor_noise_d": 1e-7, "sensor_noise_s": 1e-6, "noise_seed": 7,
            "sensor_fault[2]": 2, "sensor_fault_value[2]": 1e-4, "sensor_fault[9]": 4,
            "sensor_fault_value[9]": 1e-6, "sensor_fault[4]": 1, "sensor_fault_time": 0.3,
            "actuator_gain[3]": 0.5, "force_limit": 800.0, "payload_mass": 20.0,
            "payload_time": 0.6}},
        {"ground", "plant", "controller"}),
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
    # natively but the first step, the refills of a stream's block and the switches
    assert {k for k, c in na.items() if c >= 0.99 * n} == native
    assert all(c == 0 for k, c in na.items() if k not in native)


@pytest.mark.integration
@pytest.mark.slow
def test_payload_change_runs_in_python_at_the_switch_only(fmu_dir):
    start = {"plant": {"payload_mass": 40.0, "payload_time": 0.5}}
    a, na = _run(fmu_dir, True, start=start, stop=1.0)
    b, _ = _run(fmu_dir, False, start=start, stop=1.0)
    _assert_same_run(a, b)
    # Python for the first step and the one that starts at the switch (0.5 s)
    assert na["plant"] == round(1.0 / H) - 2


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
@pytest.mark.parametrize("case", list(MALFORMED))
def test_the_binary_refuses_a_malformed_program_and_runs_in_python(fmu_dir, tmp_path, case):
    """The cases the Python checker refuses (tests/test_fmu_programs.py), let through to the
    binary: an FMU whose bundled copy of cosim/fmu/native.py commits the changed program
    without checking it. The binary's checker refuses it before anything runs, with the
    Python checker's message; the instance warns once and goes on in Python, with the
    numbers of an FMU whose native steps are off."""
    import subprocess
    import sys

    from cosim.fmu.build import FMU_NAMES

    from .reference import rewrite_fmu
    slave, statements, message = MALFORMED[case]
    _, name, start = SLAVE_STARTS[slave]
    old = b"        rows = placed.rows\n"

    def edit(text):
        assert text.count(old) == 1
        body = "".join(f"    {line.strip()}\n" for line in statements.split(";"))
        helper = ("\n\ndef _op(rows, name):\n    return int(np.flatnonzero(rows[:, 0] == "
                  "abi.OP_BY_NAME[name].code)[0])\n")
        return (text.replace(old, b"        rows = _malform(placed.rows.copy())\n")
                + f"{helper}\n\ndef _malform(rows):\n{body}    return rows\n".encode())
    good = fmu_dir / f"{name}.fmu"
    bad = rewrite_fmu(good, tmp_path / f"{name}.fmu",
                      f"resources/{FMU_NAMES[name][1]}_core/fmu/native.py", edit)
    h = 2.5e-4 if name == "AvisPlant" else 0.25
    # a process of its own: in this one, the FMU's modules are loaded already
    code = f"""
import re
import numpy as np
from cosim.run.fmi import FmuInstance
ys = []
for path, native in (({str(bad)!r}, True), ({str(good)!r}, False)):
    inst = FmuInstance(path, "p", {{"native_step": native, **{start!r}}}).initialize()
    ins = [v.valueReference for v in inst.md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in inst.md.modelVariables if v.causality == "output"]
    rows = []
    for k in range(20):
        inst.fmu.setReal(ins, [float(k % 3)] * len(ins))
        inst.fmu.doStep(k * {h!r}, {h!r})
        rows.append(inst.fmu.getReal(outs))
    assert inst.value("native_steps") == 0
    warn = [m for m in inst.messages(1) if "native step program is malformed" in m]
    assert len(warn) == (1 if native else 0), inst.messages(0)
    if native:
        assert re.search("malformed \\(" + {message!r} + "\\); this instance runs every "
                         "step in Python", warn[0]), warn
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
