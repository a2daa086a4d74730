"""Crafted FMU states and baked values: refused cleanly, and the instance steps on."""

import re

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from cosim.core.parameters import CONTROLLER_STEP
from cosim.fmu.state import decode_state, encode_state
from cosim.run.fmi import FmuInstance, fmi2Error

pytestmark = [pytest.mark.integration, pytest.mark.slow]

H = CONTROLLER_STEP


def _open(fmu_dir, name, instance="i", **start):
    return FmuInstance(fmu_dir / f"{name}.fmu", instance, start).initialize()


def _state(fmu_dir, name, steps=3):
    with _open(fmu_dir, name, "src") as src:
        for k in range(steps):
            src.fmu.doStep(k * H, H)
        return bytes(src.fmu.serializeFMUstate(src.fmu.getFMUstate()))


def _tampered(fmu_dir, name, edit):
    data = _state(fmu_dir, name)
    model, guid, tree = decode_state(data)
    edit(tree)
    return encode_state(model, guid, tree)


def _real_index(fmu_dir, name, variable):
    """Index of ``variable`` in the state's Real array (the value array of the slave)."""
    with FmuInstance(fmu_dir / f"{name}.fmu", "layout") as c:
        reals = [v.name for v in c.md.modelVariables if v.type == "Real"]
    return reals.index(variable)


CASES = [
    ("AvisPlant", "clock time null", lambda t, i: t["clock"].__setitem__(1, None),
     r"time None is not a finite number"),
    ("AvisPlant", "clock time 10**400", lambda t, i: t["clock"].__setitem__(1, 10 ** 400),
     r"time 1000000000\d*\.\.\. is not a finite number"),
    ("AvisPlant", "clock state null", lambda t, i: t["clock"].__setitem__(0, None),
     r"unknown FMI state None"),
    ("AvisPlant", "plant z[0] = inf", lambda t, i: t["internal"]["z"].__setitem__(0, np.inf),
     r"state\.internal\.z\[0\] = inf is not finite"),
    ("NoninteractingController", "controller v[0] = nan",
     lambda t, i: t["internal"]["v"].__setitem__(0, np.nan),
     r"state\.internal\.v\[0\] = nan is not finite"),
    ("NoninteractingController", "max_step = -1",
     lambda t, i: t["real"].__setitem__(i, -1.0),
     r"max_step = -1\.0 is out of range; expected >= 0"),
    ("AvisPlant", "m = 0", lambda t, i: t["real"].__setitem__(i, 0.0),
     r"m = 0\.0 is out of range; expected > 0"),
    ("AvisPlant", "flags not a list", lambda t, i: t.__setitem__("flags", None),
     r"state\.flags: expected 2 items"),
]


@pytest.mark.parametrize("name, case, edit, match", CASES, ids=[c[1] for c in CASES])
def test_a_crafted_state_is_refused_and_the_instance_steps_on(fmu_dir, name, case, edit,
                                                               match):
    """fmi2SetFMUstate returns fmi2Error with a message (no "unexpected Python exception",
    which wedged the instance before), the instance keeps its own state, steps on, and a
    negative max_step in a state never switches the step limit off."""
    index = {"max_step = -1": ("max_step",), "m = 0": ("m",)}.get(case)
    i = _real_index(fmu_dir, name, index[0]) if index else None
    data = _tampered(fmu_dir, name, lambda t: edit(t, i))
    with _open(fmu_dir, name, "dst") as c:
        c.fmu.doStep(0.0, H)
        outputs = [v.name for v in c.md.modelVariables if v.causality == "output"]
        before = c.get(outputs)
        state = c.fmu.deSerializeFMUstate(data)
        with pytest.raises(FMICallException) as exc:
            c.fmu.setFMUstate(state)
        assert exc.value.status == fmi2Error
        msg = " ".join(c.messages(fmi2Error))
        assert re.search(match, msg), msg
        assert "setFMUstate: state refused" in msg and "unexpected Python" not in msg
        c.fmu.freeFMUstate(state)
        assert c.get(outputs) == before
        c.fmu.doStep(H, H)                          # OK: it steps on
        if "Controller" in name:                    # the limit holds
            with pytest.raises(FMICallException):
                c.fmu.doStep(2 * H, 0.02)
            assert "exceeds max_step" in c.messages(fmi2Error)[-1]
