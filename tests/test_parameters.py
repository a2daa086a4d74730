"""Parameter object: Table 1 defaults and validation messages."""

import numpy as np
import pytest

from cosim import AvisModel, AvisParameters, ParameterError


def test_table1_defaults():
    p = AvisParameters()
    assert (p.m, p.Jxx, p.Jyy, p.Jzz) == (288.0, 34.8, 15.6, 49.92)
    assert (p.a, p.b, p.c) == (0.4, 0.6, 0.2)
    assert (p.l_zy, p.l_xz, p.l_zx, p.l_xy, p.l_yx, p.l_yz) == (0.53, 0.015, 0.37, 0.53,
                                                               0.29, 0.015)
    np.testing.assert_array_equal(p.spring_stiffness, np.full((4, 3), 14180.0))
    np.testing.assert_array_equal(p.spring_damping, np.full((4, 3), 100.0))
    # sensors default to their actuators (docs/theory.md)
    L = p.sensor_arms
    assert L["L_xz"] == pytest.approx(p.c + p.l_xz)
    assert L["L_yz"] == pytest.approx(p.c + p.l_yz)
    assert (L["L_xy"], L["L_yx"], L["L_zx"], L["L_zy"]) == (p.l_xy, p.l_yx, p.l_zx, p.l_zy)
    assert set(p.sensor_shifts.values()) == {0.0}


GEOMETRY = ("a", "b", "c", "l_xy", "l_xz", "l_yx", "l_yz", "l_zx", "l_zy",
            "L_xy", "L_xz", "L_yx", "L_yz", "L_zx", "L_zy")


@pytest.mark.parametrize("name", GEOMETRY)
def test_replace_equals_construction(name):
    """A changed actuator offset (or c) moves the sensor that sits at it."""
    start = {"c": 0.3, "l_xy": 0.6}
    changed = AvisParameters(**start).replace(**{name: 0.45})
    built = AvisParameters(**{**start, name: 0.45})
    assert changed == built
    np.testing.assert_array_equal(changed.sensor_positions, built.sensor_positions)
    np.testing.assert_array_equal(AvisModel(changed).R, AvisModel(built).R)


def test_replace_moves_sensor_with_actuator():
    p = AvisParameters().replace(c=0.3, l_xy=0.6)
    assert p.sensor_arms["L_xz"] == pytest.approx(0.315)
    assert p.sensor_arms["L_xy"] == 0.6
    # an explicit sensor offset stays where it was put
    q = AvisParameters(L_xz=0.25).replace(c=0.3)
    assert q.sensor_arms["L_xz"] == 0.25


def test_shifts_roundtrip():
    p = AvisParameters(c=0.25, L_xz=0.3, L_zy=0.5)
    geo = {n: getattr(p, n) for n in GEOMETRY[:9]}
    fields = AvisParameters.sensor_fields(p.sensor_shifts, **geo)
    assert fields["L_xy"] is None
    q = AvisParameters(**geo, **fields)
    np.testing.assert_allclose(q.sensor_positions, p.sensor_positions, rtol=0, atol=1e-16)


def test_dict_roundtrip():
    p = AvisParameters(m=300.0, L_zx=0.4)
    q = AvisParameters.from_dict(p.to_dict())
    assert q == p
    assert q != AvisParameters()


@pytest.mark.parametrize("name, value, match", [
    ("m", -1.0, r"parameter 'm' must be positive, got -1\.0"),
    ("m", 0.0, r"parameter 'm' must be positive, got 0\.0"),
    ("Jyy", -15.6, r"parameter 'Jyy' must be positive, got -15\.6"),
    ("Jzz", float("nan"), r"parameter 'Jzz' must be finite, got nan"),
    ("a", -0.4, r"parameter 'a' is a distance and must be >= 0, got -0\.4"),
    ("l_xy", "wide", r"parameter 'l_xy' must be a real number, got 'wide'"),
])
def test_bad_scalar_rejected(name, value, match):
    with pytest.raises(ParameterError, match=match):
        AvisParameters(**{name: value})


def test_bad_spring_arrays_rejected():
    k = np.full((4, 3), 14180.0)
    k[2, 1] = -5.0
    with pytest.raises(ParameterError,
                       match=r"spring_stiffness\[3,2\] must be positive, got -5\.0"):
        AvisParameters(spring_stiffness=k)
    with pytest.raises(ParameterError,
                       match=r"'spring_damping' must have shape \(4, 3\).*got shape \(4,\)"):
        AvisParameters(spring_damping=np.ones(4))
    with pytest.raises(ParameterError, match=r"spring_damping\[1,1\] must be >= 0"):
        AvisParameters(spring_damping=np.full((4, 3), -1.0))


def test_parameter_error_is_value_error():
    with pytest.raises(ValueError):
        AvisParameters(m=-1)


def test_unknown_key_rejected():
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass'\]"):
        AvisParameters.from_dict({"mass": 1.0})


def test_rank_deficient_Ba_rejected():
    # no lever arm for tau_z: neither the x pair nor the y pair can twist the plate
    with pytest.raises(ParameterError, match=r"Ba has rank 5, expected 6.*unactuated"):
        AvisModel(AvisParameters(l_xy=0.0, l_yx=0.0))


def test_rank_deficient_R_rejected():
    with pytest.raises(ParameterError, match=r"R has rank 5, expected 6.*unobserved"):
        AvisModel(AvisParameters(L_xy=0.0, L_yx=0.0))
