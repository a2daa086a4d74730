"""FMI calls that fail cleanly: wrong types and unknown references, lastSuccessfulTime, steps
whose results overflow, and the DefaultExperiment every FMU declares."""

import re
import warnings

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from cosim.core.parameters import CONTROLLER_STEP
from cosim.run.fmi import FmuInstance, fmi2Error

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FMUS = ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController")
H = CONTROLLER_STEP
#: fmi2StatusKind fmi2LastSuccessfulTime (fmi2FunctionTypes.h)
LAST_SUCCESSFUL_TIME = 2


def _open(fmu_dir, name, instance="i", **start):
    return FmuInstance(fmu_dir / f"{name}.fmu", instance, start).initialize()


def _vr(inst, name):
    return inst.vars[name].valueReference


# (call, how to make it, what the value reference names): every wrong-type and
# unknown-reference call of issue 23 item 3, and the Real ones for comparison
UNKNOWN = 99999
BAD_CALLS = [
    ("fmi2GetInteger", lambda f, vr: f.getInteger([vr]), UNKNOWN),
    ("fmi2SetInteger", lambda f, vr: f.setInteger([vr], [1]), UNKNOWN),
    ("fmi2GetBoolean", lambda f, vr: f.getBoolean([vr]), UNKNOWN),
    ("fmi2SetBoolean", lambda f, vr: f.setBoolean([vr], [True]), UNKNOWN),
    ("fmi2GetString", lambda f, vr: f.getString([vr]), UNKNOWN),
    ("fmi2SetString", lambda f, vr: f.setString([vr], ["x"]), UNKNOWN),
    ("fmi2GetReal", lambda f, vr: f.getReal([vr]), UNKNOWN),
    ("fmi2SetReal", lambda f, vr: f.setReal([vr], [1.0]), UNKNOWN),
    ("fmi2GetString", lambda f, vr: f.getString([vr]), "m"),           # a Real
    ("fmi2GetBoolean", lambda f, vr: f.getBoolean([vr]), "m"),          # a Real
    ("fmi2SetInteger", lambda f, vr: f.setInteger([vr], [3]), "m"),     # a Real
    ("fmi2SetBoolean", lambda f, vr: f.setBoolean([vr], [True]), "noise_seed"),  # an Integer
    ("fmi2GetInteger", lambda f, vr: f.getInteger([vr]), "native_step"),  # a Boolean
    ("fmi2GetReal", lambda f, vr: f.getReal([vr]), "noise_seed"),       # an Integer
    ("fmi2SetReal", lambda f, vr: f.setReal([vr], [1.0]), "native_step"),  # a Boolean
]


@pytest.mark.parametrize("call, bad, target", BAD_CALLS,
                         ids=[f"{c}-{t}" for c, _, t in BAD_CALLS])
def test_a_wrong_type_or_unknown_reference_is_refused_and_the_instance_goes_on(
        fmu_dir, call, bad, target):
    """fmi2Error with one message naming the call and the reference, no Python
    traceback, and the instance is not wedged: the next doStep returns OK (before, all
    but the Real calls ended in "unexpected Python exception" and every later call was
    refused until fmi2Reset)."""
    with _open(fmu_dir, "AvisPlant") as p:
        p.fmu.doStep(0.0, H)
        vr = target if isinstance(target, int) else _vr(p, target)
        n_before = len(p.messages(fmi2Error))
        with pytest.raises(FMICallException) as exc:
            bad(p.fmu, vr)
        assert exc.value.status == fmi2Error
        new = p.messages(fmi2Error)[n_before:]
        assert len(new) == 1, new
        assert re.match(rf"{call}: value reference {vr} is ", new[0]), new
        assert "Traceback" not in new[0] and "unexpected Python exception" not in new[0]
        p.fmu.doStep(H, H)                        # OK: the instance goes on
        assert p.fmu.getReal([_vr(p, "m")])[0] > 0.0
        assert len(p.messages(fmi2Error)) == n_before + 1


def test_a_mixed_call_sets_nothing(fmu_dir):
    """A refused set changes no value, even the valid ones before the bad reference."""
    inst = FmuInstance(fmu_dir / "AvisPlant.fmu", "mixed")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        seed = _vr(inst, "noise_seed")
        with pytest.raises(FMICallException):
            inst.fmu.setInteger([seed, UNKNOWN], [5, 1])
        assert inst.fmu.getInteger([seed]) == [0]
        inst.fmu.setInteger([seed], [5])
        assert inst.fmu.getInteger([seed]) == [5]
        inst.fmu.exitInitializationMode()
        inst.fmu.doStep(0.0, H)
    finally:
        inst.close()


@pytest.mark.parametrize("name", FMUS)
def test_last_successful_time_follows_a_restored_state(fmu_dir, name):
    """fmi2GetRealStatus(fmi2LastSuccessfulTime) is the time of the restored state (it
    stayed at the latest step's end before), and a doStep there is accepted; the same
    for a state that went through bytes."""
    with _open(fmu_dir, name) as c:
        f = c.fmu
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == 0.0
        for k in range(10):
            f.doStep(k * H, H)
        t_saved = 10 * H
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == 9 * H + H
        state = f.getFMUstate()
        data = f.serializeFMUstate(state)
        for k in range(10, 20):
            f.doStep(k * H, H)
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == 19 * H + H
        f.setFMUstate(state)
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == 9 * H + H
        f.doStep(t_saved, H)
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == t_saved + H
        back = f.deSerializeFMUstate(data)
        f.setFMUstate(back)
        assert f.getRealStatus(LAST_SUCCESSFUL_TIME) == 9 * H + H
        f.doStep(t_saved, H)
        f.freeFMUstate(back)
        f.freeFMUstate(state)


@pytest.mark.parametrize("name", FMUS)
def test_every_fmu_declares_a_default_experiment_that_runs(fmu_dir, name):
    """startTime 0, stepSize the controller step (or the baked max_step if smaller), and
    stopTime 7 s (the Fig. 4 run) or, for a controller, 1000 steps: fmpy.simulate_fmu
    with no arguments doubles a stepSize that gives more than 1000 steps, which a
    controller refuses above its max_step. So it runs each FMU, at that step (before,
    there was no DefaultExperiment: fmpy's 2 ms steps were refused by the controllers)."""
    from fmpy import read_model_description, simulate_fmu
    path = str(fmu_dir / f"{name}.fmu")
    de = read_model_description(path).defaultExperiment
    assert de is not None
    step, stop = H, 7.0
    if "Controller" in name:
        with FmuInstance(fmu_dir / f"{name}.fmu", "x") as c:
            hmax = c.value("max_step")
        assert hmax > 0.0
        step = min(H, hmax)
        stop = float(de.stopTime)
        assert stop / step <= 1000 and stop == pytest.approx(1000 * step, rel=1e-15)
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, stop, step)
    res = simulate_fmu(path)
    assert res["time"][-1] == pytest.approx(stop, rel=1e-12)
    assert len(res) == (1001 if "Controller" in name else 876)   # 7 s: fmpy's 8 ms points
    for col in res.dtype.names:
        assert np.isfinite(res[col]).all(), col
    for col in res.dtype.names:
        assert np.isfinite(res[col]).all(), col


# --- a step whose result overflows fails in that step --------------------------------

OVERFLOWS = [
    ("h = 1e300", {}, {}, 1e300),
    ("m = 1e-300", {"m": 1e-300}, {}, H),
    ("spring_stiffness = 1e300", {"spring_stiffness[1,1]": 1e300}, {}, H),
    ("x_b = 1e308", {}, {"x_b": 1e308}, H),
]


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("case, start, inputs, h", OVERFLOWS, ids=[c[0] for c in OVERFLOWS])
def test_a_plant_step_that_overflows_fails_in_that_step(fmu_dir, case, start, inputs, h,
                                                         native):
    """fmi2Error in the doStep itself, with a message naming what is not finite; every
    later getReal is fmi2Error too (never fmi2OK with inf), and no numpy RuntimeWarning
    reaches the host. Before, the step returned OK, the next get failed and a second get
    returned OK with inf."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = FmuInstance(fmu_dir / "AvisPlant.fmu", "overflow",
                        {**start, "native_step": native})
        try:
            try:
                p.initialize()
            except FMICallException:
                pytest.fail(f"initialisation refused: {p.messages(fmi2Error)}")
            t = 0.0
            if not start:                               # a good step first
                p.fmu.doStep(0.0, H)
                t = H
            for name, value in inputs.items():
                p.set(name, value)
            with pytest.raises(FMICallException) as exc:
                p.fmu.doStep(t, h)
            assert exc.value.status == fmi2Error
            msg = " ".join(p.messages(fmi2Error))
            head = re.escape(f"doStep from t = {t:g} s (h = {h:g} s): ")
            assert re.search(rf"^{head}.+ (is|are) not finite", msg), msg
            _never_ok_with_nonfinite(p)
            with pytest.raises(FMICallException):
                p.fmu.doStep(t + h, H)                  # and it stays failed
        finally:
            p.close()
    runtime = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not runtime, [str(w.message) for w in runtime]


def _never_ok_with_nonfinite(inst):
    """Every output, read twice: fmi2Error, or fmi2OK with finite values (the outputs of
    the last good point, when the failed step changed nothing)."""
    outputs = [v.valueReference for v in inst.md.modelVariables if v.causality == "output"]
    for _ in range(2):
        try:
            values = inst.fmu.getReal(outputs)
        except FMICallException as exc:
            assert exc.status == fmi2Error
        else:
            assert np.isfinite(values).all(), values


def test_an_overflowing_native_step_fails_in_that_step_as_in_python(fmu_dir):
    """The C binary checks the outputs its program stores: a step that runs natively and
    overflows is fmi2Error in that step, with the message of the Python path."""
    messages = []
    for native in (True, False):
        with _open(fmu_dir, "AvisPlant", native_step=native) as p:
            p.fmu.doStep(0.0, H)                        # Python: publishes the program
            p.fmu.doStep(H, H)                          # native when on
            assert p.value("native_steps") == (1 if native else 0)
            p.set("x_b", 1e308)                         # the fast path: still native
            with pytest.raises(FMICallException) as exc:
                p.fmu.doStep(2 * H, H)
            assert exc.value.status == fmi2Error
            assert p.value("native_steps") == (2 if native else 0)
            messages.append(p.messages(fmi2Error))
            with pytest.raises(FMICallException):     # an inf among them: never OK
                p.fmu.getReal([v.valueReference for v in p.md.modelVariables
                               if v.causality == "output"])
    assert messages[0] == messages[1] and len(messages[0]) == 1, messages
