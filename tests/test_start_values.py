"""Start values named instance.variable: parsing, typing, and all problems at once."""

from types import SimpleNamespace

import pytest

from cosim.core.errors import ParameterError
from cosim.run.start_values import (
    coerce,
    group_by_instance,
    parse_assignments,
    resolve_start_values,
)


def _var(name, type_="Real", causality="parameter"):
    return SimpleNamespace(name=name, type=type_, causality=causality)


MDS = {"plant": SimpleNamespace(modelVariables=[
    _var("m"), _var("Jxx"), _var("noise_seed", "Integer"), _var("x", causality="output"),
    _var("f_x1", causality="input"), _var("energy", "Real", "local")]),
    "controller": SimpleNamespace(modelVariables=[
        _var("F[1,1]"), _var("ground_feedforward", "Boolean")])}


def _spec(**starts):
    return SimpleNamespace(instances=[SimpleNamespace(name=n, start_values=s)
                                      for n, s in starts.items()])


def test_parse_assignments():
    assert parse_assignments(["plant.m=300", " controller.F[1,1] = -2e7 "]) == {
        "plant.m": "300", "controller.F[1,1]": "-2e7"}
    assert parse_assignments(None) == {}


@pytest.mark.parametrize("item, match", [
    ("m=300", r"--set 'm=300': expected INSTANCE.VARIABLE=VALUE, for example plant.m=300; "
              r"did you mean controller.m\?"),
    ("plant.m", r"--set 'plant.m': expected INSTANCE.VARIABLE=VALUE"),
    ("plant.m=", r"--set 'plant.m=': expected"),
    (".m=1", r"--set '.m=1': expected"),
])
def test_parse_assignments_refuses_malformed_items(item, match):
    with pytest.raises(ParameterError, match=match):
        parse_assignments([item])


def test_group_by_instance():
    assert group_by_instance({"plant.m": 1, "ground.seed": 2}, ("plant", "ground")) == {
        "plant": {"m": 1}, "ground": {"seed": 2}}
    with pytest.raises(ParameterError, match=r"unknown instance\(s\) \['plnt'\]"):
        group_by_instance({"plnt.m": 1}, ("plant", "ground"))


@pytest.mark.parametrize("type_, value, expected", [
    ("Real", "300", 300.0), ("Real", 2, 2.0), ("Real", "-inf", float("-inf")),
    ("Integer", "3", 3), ("Integer", 4.0, 4), ("Boolean", "TRUE", True), ("Boolean", "0", False),
    ("Boolean", 1.0, True), ("Boolean", False, False), ("String", 5, "5"),
])
def test_coerce(type_, value, expected):
    got = coerce(_var("v", type_), value)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize("type_, value, match", [
    ("Real", "abc", "expected a real number"), ("Real", "nan", "not nan"),
    ("Real", True, "expected a real number"), ("Integer", "2.5", "expected an integer"),
    ("Integer", "inf", "expected an integer"), ("Boolean", "maybe", "expected true or false"),
])
def test_coerce_refuses(type_, value, match):
    with pytest.raises(ValueError, match=match):
        coerce(_var("v", type_), value)


def test_resolve_types_the_values():
    got = resolve_start_values(_spec(plant={"m": "300", "noise_seed": 7.0},
                                     controller={"ground_feedforward": "true"}), MDS)
    assert got == {"plant": {"m": 300.0, "noise_seed": 7},
                   "controller": {"ground_feedforward": True}}


def test_resolve_reports_every_problem_at_once_with_close_matches():
    spec = _spec(plant={"mass": 1, "Jx": 2, "x": 0.1, "m": "heavy", "energy": 1,
                        "zzz": 1},
                 controller={"F[1,l]": 0})
    with pytest.raises(ParameterError) as info:
        resolve_start_values(spec, MDS)
    msg = str(info.value)
    assert msg.startswith("start values refused: ")
    for part in ("plant.mass: no such variable", "plant.Jx: no such variable (did you mean "
                 "plant.Jxx?)", "plant.x has causality 'output'; only parameters and inputs "
                 "take start values", "plant.m = 'heavy': expected a real number",
                 "plant.energy has causality 'local'", "plant.zzz: no such variable;",
                 "controller.F[1,l]: no such variable (did you mean controller.F[1,1]?)"):
        assert part in msg, part
    # a local variable is never offered as a close match for a start value
    assert "did you mean plant.energy" not in msg
