"""FMU errors: bad input and bad calls give fmi2Error with a message, and the instance goes on."""

import re

import pytest
from fmpy.fmi1 import FMICallException

from cosim.core.parameters import CONTROLLER_STEP
from cosim.run.fmi import FmuInstance, fmi2Error

from .test_fmus import _open

pytestmark = [pytest.mark.integration, pytest.mark.slow]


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
