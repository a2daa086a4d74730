"""Physical parameters of the 6-DoF vibration isolation table (paper Table 1)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError

__all__ = ["AvisParameters", "AXES", "RATES", "ACTUATORS", "SENSORS_D", "SENSORS_S",
           "GROUND_POSE", "GROUND_RATE", "REFERENCES", "POSE_UNITS", "RATE_UNITS",
           "AXIS_WORDS", "CONTROLLER_STEP", "N_DOF", "N_ACT", "N_SENS", "N_CHANNELS",
           "ACTUATOR_AXES", "SENSOR_AXES"]

#: Default communication step [s]: the controller's sample time (4 kHz). The LMI
#: designs are certified at this step with the controller's one step of delay.
CONTROLLER_STEP = 2.5e-4

#: Generalised coordinates of the top plate, in the order of ``q``.
AXES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
#: Top-plate rates, in the order of ``dq`` (docs/fmus.md).
RATES = ("v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z")
#: Ground (bottom-plate) pose and rate (docs/fmus.md).
GROUND_POSE = ("x_b", "y_b", "z_b", "phi_xb", "phi_yb", "phi_zb")
GROUND_RATE = ("v_xb", "v_yb", "v_zb", "omega_xb", "omega_yb", "omega_zb")
#: Pose references of the controller (docs/fmus.md).
REFERENCES = ("r_x", "r_y", "r_z", "r_phi_x", "r_phi_y", "r_phi_z")
#: Units of a pose and of a rate, per axis.
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
#: Plain words for the axes, for variable descriptions.
AXIS_WORDS = ("x", "y", "z", "rotation about x", "rotation about y", "rotation about z")
#: Actuator names, in the order of ``f`` (paper Eq. 4).
ACTUATORS = ("f_x1", "f_x2", "f_y1", "f_y2", "f_z1", "f_z2", "f_z3", "f_z4")
#: Displacement sensor names (docs/fmus.md).
SENSORS_D = ("d_x1", "d_x2", "d_y1", "d_y2", "d_z1", "d_z2", "d_z3", "d_z4")
#: Velocity sensor names (docs/fmus.md).
SENSORS_S = ("s_x1", "s_x2", "s_y1", "s_y2", "s_z1", "s_z2", "s_z3", "s_z4")

#: Sizes of the interface, from the names above: pose DoF, actuators, sensors of each
#: kind (displacement, velocity), sensor channels.
N_DOF = len(AXES)
N_ACT = len(ACTUATORS)
N_SENS = len(SENSORS_D)
N_CHANNELS = len(SENSORS_D) + len(SENSORS_S)
#: Axis of each actuator's line of action, and of each sensor (the same by default:
#: every sensor measures along its actuator's axis), in the order of the names.
ACTUATOR_AXES = "xxyyzzzz"
SENSOR_AXES = ACTUATOR_AXES

_SCALARS_POSITIVE = ("m", "Jxx", "Jyy", "Jzz")
_SCALARS_GEOMETRY = ("a", "b", "c", "l_xy", "l_xz", "l_yx", "l_yz", "l_zx", "l_zy")
_SENSOR_FIELDS = ("L_xy", "L_xz", "L_yx", "L_yz", "L_zx", "L_zy")


def _real(name: str, value, expected: str) -> float:
    """``value`` as a finite float, or :class:`ParameterError` naming the parameter."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"parameter {name!r} must be {expected}, got {value!r}") from None
    if not np.isfinite(out):
        raise ParameterError(f"parameter {name!r} must be finite, got {value!r}")
    return out


def _unit_axes(axes: str) -> np.ndarray:
    return np.array([np.eye(3)["xyz".index(a)] for a in axes])


def _spring_default(value: float) -> np.ndarray:
    return np.full((4, 3), value)


@dataclass(frozen=True, eq=False)
class AvisParameters:
    """Parameters of the table, with the defaults of the paper's Table 1.

    All lengths are distances from the top plate's centre of mass, in metres.
    Springs sit at ``(±a, ±b, -c)`` in the order (a,-b), (a,b), (-a,b), (-a,-b)
    (docs/theory.md).

    Parameters
    ----------
    m : float
        Sprung mass [kg].
    Jxx, Jyy, Jzz : float
        Principal moments of inertia about the centre of mass [kg m^2].
    a, b, c : float
        Spring attachment offsets along x, y and (downwards) z [m].
    spring_stiffness : array_like, shape (4, 3)
        Stiffness ``(k_x, k_y, k_z)`` of each of the four springs [N/m].
        Default 14180 N/m for every entry (the text's reading, docs/theory.md).
    spring_damping : array_like, shape (4, 3)
        Damping ``(c_x, c_y, c_z)`` of each spring [N s/m]. Default 100.
    l_xy, l_xz : float
        x actuators sit at ``y = ∓l_xy``, ``z = -(c + l_xz)`` [m].
    l_yx, l_yz : float
        y actuators sit at ``x = ±l_yx``, ``z = -(c + l_yz)`` [m]. Table 1
        prints ``l_yx`` as ``l_xx`` (docs/theory.md).
    l_zx, l_zy : float
        z actuators sit at ``(±l_zx, ±l_zy)`` in the order z1..z4 of docs/theory.md.
    L_xy, L_xz, L_yx, L_yz, L_zx, L_zy : float or None
        Sensor offsets in the same convention as the actuators, except that the
        ``z`` offsets are measured from the centre of mass (``L_xz = c + l_xz``
        when the sensor sits at its actuator). ``None``, the default (the paper
        gives no values), places the sensor at its actuator; it stays
        unresolved, so :meth:`replace` of an actuator offset or of ``c`` moves
        the sensor too. :attr:`sensor_arms` gives the resolved values.
    com_offset : array_like, shape (3,)
        Displacement of the centre of mass from the nominal one (the point the
        lever arms above are measured from) [m]; default zero. The frame T
        stays at the true centre of mass, so every spring, actuator and sensor
        point moves by ``-com_offset`` (a payload placed off centre).
    """

    m: float = 288.0
    Jxx: float = 34.8
    Jyy: float = 15.6
    Jzz: float = 49.92
    a: float = 0.4
    b: float = 0.6
    c: float = 0.2
    spring_stiffness: np.ndarray = field(default_factory=lambda: _spring_default(14180.0))
    spring_damping: np.ndarray = field(default_factory=lambda: _spring_default(100.0))
    l_xy: float = 0.53
    l_xz: float = 0.015
    l_yx: float = 0.29
    l_yz: float = 0.015
    l_zx: float = 0.37
    l_zy: float = 0.53
    L_xy: float | None = None
    L_xz: float | None = None
    L_yx: float | None = None
    L_yz: float | None = None
    L_zx: float | None = None
    L_zy: float | None = None
    com_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for name in _SCALARS_POSITIVE + _SCALARS_GEOMETRY:
            value = _real(name, getattr(self, name), "a real number")
            if name in _SCALARS_POSITIVE and value <= 0.0:
                raise ParameterError(
                    f"parameter {name!r} must be positive, got {value!r}")
            if name in _SCALARS_GEOMETRY and value < 0.0:
                raise ParameterError(
                    f"parameter {name!r} is a distance and must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        for name in _SENSOR_FIELDS:
            value = getattr(self, name)
            if value is not None:    # None stays unresolved: the sensor follows its actuator
                object.__setattr__(self, name, _real(name, value, "a real number or None"))
        off = np.array(self.com_offset, dtype=float).reshape(-1)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ParameterError(f"parameter 'com_offset' must be 3 finite numbers [m], "
                                 f"got {np.asarray(self.com_offset).tolist()}")
        off.setflags(write=False)
        object.__setattr__(self, "com_offset", off)
        for name, positive in (("spring_stiffness", True), ("spring_damping", False)):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.ndim == 0:
                arr = np.full((4, 3), float(arr))
            if arr.shape != (4, 3):
                raise ParameterError(
                    f"parameter {name!r} must have shape (4, 3) (springs x axes), "
                    f"got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"parameter {name!r} must be finite, got {arr.tolist()}")
            bad = arr <= 0.0 if positive else arr < 0.0
            if np.any(bad):
                i, j = np.argwhere(bad)[0]
                need = "positive" if positive else ">= 0"
                raise ParameterError(
                    f"parameter {name}[{i + 1},{j + 1}] must be {need}, got {float(arr[i, j])!r}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # --- geometry -------------------------------------------------------------------
    @property
    def spring_positions(self) -> np.ndarray:
        """Spring attachment points, shape (4, 3) [m]."""
        a, b, c = self.a, self.b, self.c
        return np.array([[a, -b, -c], [a, b, -c], [-a, b, -c], [-a, -b, -c]]) - self.com_offset

    @property
    def actuator_directions(self) -> np.ndarray:
        """Unit line of action of each actuator, shape (8, 3)."""
        return _unit_axes(ACTUATOR_AXES)

    @property
    def sensor_directions(self) -> np.ndarray:
        """Unit measuring axis of each sensor, shape (8, 3) (Eq. A4)."""
        return _unit_axes(SENSOR_AXES)

    @property
    def actuator_positions(self) -> np.ndarray:
        """A point on each actuator's line of action, shape (8, 3) [m]."""
        zx, zy = self.l_zx, self.l_zy
        dz_x, dz_y = -(self.c + self.l_xz), -(self.c + self.l_yz)
        return np.array([
            [0.0, -self.l_xy, dz_x], [0.0, self.l_xy, dz_x],
            [self.l_yx, 0.0, dz_y], [-self.l_yx, 0.0, dz_y],
            [zx, -zy, 0.0], [zx, zy, 0.0], [-zx, zy, 0.0], [-zx, -zy, 0.0]]) - self.com_offset

    def _at_actuator(self) -> dict:
        """Sensor offsets of a sensor placed at its actuator."""
        return {"L_xy": self.l_xy, "L_xz": self.c + self.l_xz, "L_yx": self.l_yx,
                "L_yz": self.c + self.l_yz, "L_zx": self.l_zx, "L_zy": self.l_zy}

    @property
    def sensor_arms(self) -> dict:
        """Resolved sensor offsets ``{"L_xy": ..., ...}`` [m].

        A field left at ``None`` resolves to the sensor's actuator, from the
        current actuator offsets, so :meth:`replace` keeps following them.
        """
        base = self._at_actuator()
        return {n: base[n] if getattr(self, n) is None else getattr(self, n)
                for n in _SENSOR_FIELDS}

    @property
    def sensor_shifts(self) -> dict:
        """Sensor offsets relative to the actuators, ``{"dL_xy": L_xy - l_xy, ...}`` [m].

        Zero for a sensor at its actuator: the form the FMUs take as parameters.
        """
        base, arms = self._at_actuator(), self.sensor_arms
        return {"d" + n: arms[n] - base[n] for n in _SENSOR_FIELDS}

    @classmethod
    def sensor_fields(cls, shifts: dict, **geometry) -> dict:
        """``L_*`` fields from shifts relative to the actuators given in ``geometry``.

        The inverse of :attr:`sensor_shifts`; a zero shift stays ``None``, so
        the sensor keeps following its actuator.
        """
        probe = cls(**{k: v for k, v in geometry.items() if k in _SCALARS_GEOMETRY})
        base = probe._at_actuator()
        return {n: None if float(shifts.get("d" + n, 0.0)) == 0.0
                else base[n] + float(shifts["d" + n]) for n in _SENSOR_FIELDS}

    @property
    def sensor_positions(self) -> np.ndarray:
        """A point on each sensor's measuring axis, shape (8, 3) [m] (Eq. A4)."""
        L = self.sensor_arms
        zx, zy = L["L_zx"], L["L_zy"]
        return np.array([
            [0.0, -L["L_xy"], -L["L_xz"]], [0.0, L["L_xy"], -L["L_xz"]],
            [L["L_yx"], 0.0, -L["L_yz"]], [-L["L_yx"], 0.0, -L["L_yz"]],
            [zx, -zy, 0.0], [zx, zy, 0.0], [-zx, zy, 0.0], [-zx, -zy, 0.0]]) - self.com_offset

    # --- conversion -----------------------------------------------------------------
    def replace(self, **changes) -> AvisParameters:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-JSON dictionary; unresolved sensor offsets stay ``None``."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    @classmethod
    def from_dict(cls, data: dict) -> AvisParameters:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ParameterError`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {unknown}; expected a subset of {sorted(names)}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def __eq__(self, other):
        if not isinstance(other, AvisParameters):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in dataclasses.fields(self))

    __hash__ = None
