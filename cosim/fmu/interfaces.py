"""The variables of the four FMUs (names, units, descriptions, bounds), declared for their shells.

Each ``declare_*`` function declares one FMU's variables on a slave, in value-reference
order, and returns where they are (a named record of value-array indices and slices), so
a shell in ``fmu_src/`` holds nothing but the glue to its core. The interface itself,
with signs and positions, is docs/interface.md.
"""

from __future__ import annotations

from typing import NamedTuple

from pythonfmu import Fmi2Causality, Fmi2Variability

from ..core import parameters as par
from ..core.faults import FAULT_MODES
from ..core.gains import element_names
from ..core.ground import GROUND_NAMES, VC_CLASSES
from .description import unit_ratio

__all__ = ["PlantVariables", "ControllerVariables", "SourceVariables", "declare_plant",
           "declare_controller", "declare_source", "GEOMETRY", "SHIFTS", "GAIN_SHAPES"]

C, V = Fmi2Causality, Fmi2Variability
NQ, NA, NS = par.N_DOF, par.N_ACT, par.N_SENS
GEOMETRY = {
    "a": "spring offset along x", "b": "spring offset along y",
    "c": "spring offset below the centre of mass",
    "l_xy": "x actuators at y = -/+ l_xy", "l_xz": "x actuators at z = -(c + l_xz)",
    "l_yx": "y actuators at x = +/- l_yx", "l_yz": "y actuators at z = -(c + l_yz)",
    "l_zx": "z actuators at x = +/- l_zx", "l_zy": "z actuators at y = -/+ l_zy",
}
# Sensors are placed relative to their actuators, so that moving an actuator (or c)
# moves its sensor too; the absolute offsets are L_* = actuator offset + dL_*.
SHIFTS = {
    "dL_xy": "x sensors at y = -/+ (l_xy + dL_xy)",
    "dL_xz": "x sensors at z = -(c + l_xz + dL_xz)",
    "dL_yx": "y sensors at x = +/- (l_yx + dL_yx)",
    "dL_yz": "y sensors at z = -(c + l_yz + dL_yz)",
    "dL_zx": "z sensors at x = +/- (l_zx + dL_zx)",
    "dL_zy": "z sensors at y = -/+ (l_zy + dL_zy)",
}
#: The controller's tunable gain matrices and their shapes.
GAIN_SHAPES = {"F": (NQ, 2 * NQ), "G": (NQ, NQ), "Kff": (NQ, 2 * NQ)}
_U_UNIT = ("N", "N", "N", "N.m", "N.m", "N.m")
_X_UNIT = par.POSE_UNITS + par.RATE_UNITS
_V_UNIT = ("m.s", "m.s", "m.s", "rad.s", "rad.s", "rad.s")
_WORDS = par.AXIS_WORDS


def _span(idx) -> slice:
    return slice(idx[0], idx[-1] + 1)


class PlantVariables(NamedTuple):
    """Where the plant's variables are in the value array.

    Parameters
    ----------
    u, y : slice
        The inputs ``u = [f; q_b; v_b]`` and the outputs ``y = [q; dq; d; s]``.
    m : int
        The mass.
    J, stiffness, damping, com, noise, gain, fault_value : list of int
        The inertias, the springs' stiffnesses and dampings, the centre-of-mass offset,
        the sensor-noise levels (displacement, velocity), the actuator gains and the
        sensor-fault values.
    geometry, shifts : dict of str to int
        The lever arms and the sensors' offsets, by name.
    force_limit, fault_time, payload_mass, payload_time : int
        The other parameters.
    """

    u: slice
    y: slice
    m: int
    J: list
    geometry: dict
    shifts: dict
    stiffness: list
    damping: list
    com: list
    noise: list
    force_limit: int
    gain: list
    fault_value: list
    fault_time: int
    payload_mass: int
    payload_time: int


def declare_plant(s, p: dict, shifts: dict) -> PlantVariables:
    """Declare the plant's variables on slave ``s``, with the start values ``p`` and
    ``shifts`` (:class:`~cosim.core.parameters.AvisParameters` as a dict, sensor shifts).

    Parameters
    ----------
    s : cosim.fmu.slave.ArraySlave
        The slave being constructed.
    p, shifts : dict
        The model parameters and the sensors' offsets from their actuators.
    """
    R = s.add_reals
    u = R(par.ACTUATORS, 0.0, C.input, "N", [f"force of actuator {n[2:]} along its axis"
                                            for n in par.ACTUATORS])
    u += R(par.GROUND_POSE, 0.0, C.input, par.POSE_UNITS,
           [f"ground (bottom plate) pose, {w}" for w in _WORDS])
    u += R(par.GROUND_RATE, 0.0, C.input, par.RATE_UNITS,
           [f"ground (bottom plate) rate, {w}" for w in _WORDS])
    out = dict(depends=[])
    y = R(par.AXES, 0.0, C.output, par.POSE_UNITS, [f"top-plate pose, {w}" for w in _WORDS],
          **out)
    y += R(par.RATES, 0.0, C.output, par.RATE_UNITS, [f"top-plate rate, {w}" for w in _WORDS],
           **out)
    y += R(par.SENSORS_D, 0.0, C.output, "m", [f"displacement sensor {n[2:]} along its axis"
                                               for n in par.SENSORS_D], **out)
    y += R(par.SENSORS_S, 0.0, C.output, "m/s", [f"velocity sensor {n[2:]} along its axis"
                                                 for n in par.SENSORS_S], **out)
    pos = dict(lower=0, lower_open=True)
    m = R(["m"], p["m"], C.parameter, "kg", "sprung mass", **pos)[0]
    J = R(["Jxx", "Jyy", "Jzz"], [p[n] for n in ("Jxx", "Jyy", "Jzz")], C.parameter, "kg.m2",
          [f"moment of inertia {a}" for a in ("xx", "yy", "zz")], **pos)
    geo = dict(zip(GEOMETRY, R(list(GEOMETRY), [p[n] for n in GEOMETRY], C.parameter, "m",
                               list(GEOMETRY.values()), lower=0), strict=True))
    sh = dict(zip(SHIFTS, R(list(SHIFTS), [shifts[n] for n in SHIFTS], C.parameter, "m",
                            [f"{d}: sensor offset from its actuator (0 = at the actuator)"
                             for d in SHIFTS.values()]), strict=True))
    springs = [(i, j) for i in range(4) for j in range(3)]
    k = R([f"spring_stiffness[{i + 1},{j + 1}]" for i, j in springs],
          [p["spring_stiffness"][i][j] for i, j in springs], C.parameter, "N/m",
          [f"stiffness of spring {i + 1} along {'xyz'[j]}" for i, j in springs], **pos)
    c = R([f"spring_damping[{i + 1},{j + 1}]" for i, j in springs],
          [p["spring_damping"][i][j] for i, j in springs], C.parameter, "N.s/m",
          [f"damping of spring {i + 1} along {'xyz'[j]}" for i, j in springs], lower=0)
    com = R([f"com_offset[{i + 1}]" for i in range(3)], p["com_offset"], C.parameter, "m",
            [f"centre of mass displaced along {a} from the nominal point the lever arms are "
             "measured from (off-centre payload)" for a in "xyz"])
    noise = R(["sensor_noise_d", "sensor_noise_s"], 0.0, C.parameter, ["m", "m/s"],
              [f"standard deviation of white noise on each {w} sensor (0 = off)"
               for w in ("displacement", "velocity")], lower=0)
    flim = R(["force_limit"], 0.0, C.parameter, "N",
             "actuator force saturation |f_i| <= force_limit (0 = off)", lower=0)[0]
    s.add_other("integer", "noise_seed", "noise_seed", C.parameter,
                "seed of the sensor-noise generator", start=0)
    # fault injection (all off by default)
    gain = R([f"actuator_gain[{i + 1}]" for i in range(NA)], 1.0, C.parameter, "1",
             [f"effectiveness of actuator {n[2:]} (1 = healthy, 0 = failed)"
              for n in par.ACTUATORS], lower=0)
    channels = par.SENSORS_D + par.SENSORS_S
    modes = ", ".join(f"{k} {w}" for k, w in FAULT_MODES.items())
    for i, n in enumerate(channels):
        s.add_other("integer", f"sensor_fault[{i + 1}]", f"sensor_fault_{i + 1}", C.parameter,
                    f"fault of sensor channel {n}: {modes}", start=0)
    fval = R([f"sensor_fault_value[{i + 1}]" for i in range(len(channels))], 0.0, C.parameter,
             ["m"] * NS + ["m/s"] * NS,
             [f"bias (mode 2) or noise standard deviation (mode 4) of {n}" for n in channels])
    tail = R(["sensor_fault_time", "payload_mass"], 0.0, C.parameter, ["s", "kg"],
             ["time from which the sensor faults act",
              "mass added to the plate at payload_time (0 = no payload change)"])
    tail += R(["payload_time"], 1.0, C.parameter, "s", "time of the payload change", lower=0)
    return PlantVariables(_span(u), _span(y), m, J, geo, sh, k, c, com, noise, flim, gain,
                          fval, *tail)


class ControllerVariables(NamedTuple):
    """Where the controller's variables are in the value array.

    Parameters
    ----------
    x, r, f : slice
        The inputs ``x = [d; s; q_b; v_b]`` and ``r``, the outputs ``f``.
    gains : dict of str to list of int
        ``F``, ``G`` and ``Kff``, row by row.
    force_limit, max_step : int
        The saturation and the step limit.
    geometry, shifts : dict of str to int
        The lever arms and the sensors' offsets, by name.
    """

    x: slice
    r: slice
    f: slice
    gains: dict
    force_limit: int
    max_step: int
    geometry: dict
    shifts: dict


def declare_controller(s, p: dict, shifts: dict, gains: dict, force_limit: float,
                       max_step: float) -> ControllerVariables:
    """Declare the controller's variables on slave ``s``, with these start values.

    Parameters
    ----------
    s : cosim.fmu.slave.ArraySlave
        The slave being constructed.
    p, shifts : dict
        The model parameters (for the lever arms) and the sensors' offsets.
    gains : dict of str to numpy.ndarray
        ``F``, ``G``, ``Kff`` of :data:`GAIN_SHAPES`.
    force_limit, max_step : float
        Their start values.
    """
    R = s.add_reals
    x = R(par.SENSORS_D, 0.0, C.input, "m", [f"displacement sensor {n[2:]}"
                                            for n in par.SENSORS_D])
    x += R(par.SENSORS_S, 0.0, C.input, "m/s", [f"velocity sensor {n[2:]}"
                                               for n in par.SENSORS_S])
    x += R(par.GROUND_POSE, 0.0, C.input, par.POSE_UNITS,
           "ground pose (bottom-plate sensors), feedforward")
    x += R(par.GROUND_RATE, 0.0, C.input, par.RATE_UNITS,
           "ground rate (bottom-plate sensors), feedforward")
    r = R(par.REFERENCES, 0.0, C.input, par.POSE_UNITS, "pose reference")
    f = R(par.ACTUATORS, 0.0, C.output, "N",
          [f"force command of actuator {n[2:]}, computed from the inputs one step earlier "
           "(zero over the first step)" for n in par.ACTUATORS], depends=[])
    what = {"F": ("state feedback gain, U = -F X + ...", _X_UNIT),
            "G": ("integral gain on v = int (r - Y) dt", _V_UNIT),
            "Kff": ("ground feedforward gain on [q_b; v_b]", _X_UNIT)}
    idx = {}
    for key, (rows, cols) in GAIN_SHAPES.items():
        cells = [(i, j) for i in range(rows) for j in range(cols)]
        idx[key] = R(element_names(key, (rows, cols)),
                     [float(gains[key][i, j]) for i, j in cells], C.parameter,
                     [unit_ratio(_U_UNIT[i], what[key][1][j]) for i, j in cells],
                     what[key][0], variability=V.tunable)
    flim, hmax = R(["force_limit", "max_step"], [force_limit, max_step], C.parameter,
                   ["N", "s"], ["saturate each force command at this magnitude, with "
                                "anti-windup (0 = off)",
                                "largest communication step at which the loop with these "
                                "gains keeps the design's margin targets (delay and gain "
                                "margins); a larger doStep is refused (0 = no limit)"],
                   variability=V.tunable, lower=0)
    names = ("c", "l_xy", "l_xz", "l_yx", "l_yz", "l_zx", "l_zy")
    geo = dict(zip(names, R(names, [p[n] for n in names], C.parameter, "m",
                            "actuator/sensor lever arm, for Ba⁺ and R⁺ (as the plant)",
                            lower=0), strict=True))
    sh = dict(zip(SHIFTS, R(list(SHIFTS), [shifts[n] for n in SHIFTS], C.parameter, "m",
                            "sensor offset from its actuator, for R⁺ (as the plant)"),
                  strict=True))
    s.add_other("boolean", "ground_feedforward", "ground_feedforward", C.parameter,
                "apply Kff (cross-axis ground-force cancellation)", variability=V.tunable)
    return ControllerVariables(_span(x), _span(r), _span(f), idx, flim, hmax, geo, sh)


class SourceVariables(NamedTuple):
    """Where the ground source's variables are in the value array.

    Parameters
    ----------
    y : slice
        The outputs ``[q_b; dq_b]``.
    params : dict of str to int or list of int
        The Real parameters, by the keyword of
        :func:`~cosim.core.ground.make_ground_signal` they are passed as.
    """

    y: slice
    params: dict


def declare_source(s) -> SourceVariables:
    """Declare the ground source's variables on slave ``s`` (the Fig. 4 steps by default).

    Parameters
    ----------
    s : cosim.fmu.slave.ArraySlave
        The slave being constructed.
    """
    R, axes, lin = s.add_reals, par.AXES, par.POSE_UNITS
    y = R(GROUND_NAMES[:6], 0.0, C.output, lin, [f"ground pose, {a}" for a in axes],
          depends=[])
    y += R(GROUND_NAMES[6:], 0.0, C.output, par.RATE_UNITS,
           [f"ground rate, {a} (exact derivative of the pose)" for a in axes], depends=[])
    s.add_other("string", "mode", "mode", C.parameter, "signal: steps | sine | chirp | vc | "
                "table", start="steps")
    vec = {"step_time": ([float(i + 1) for i in range(6)], "s", "steps: time of the step"),
           "step_amplitude": (0.01, lin, "steps: size of the step"),
           "amplitude": (0.0, lin, "sine/chirp: amplitude"),
           "frequency": (1.0, "Hz", "sine: frequency"),
           "phase": (0.0, "rad", "sine: phase")}
    i = {"rise_time": R(["rise_time"], 0.0, C.parameter, "s",
                        "steps: raised-cosine rise time (0 = ideal step)", lower=0)[0]}
    for key, (start, unit, text) in vec.items():
        i[key] = R([f"{key}[{k + 1}]" for k in range(6)], start, C.parameter, unit,
                   [f"{text} along {a}" for a in axes], lower=0 if key == "frequency" else None)
    i["chirp_f0"], i["chirp_f1"] = R(["chirp_f0", "chirp_f1"], [0.5, 100.0], C.parameter, "Hz",
                                     ["chirp: start frequency", "chirp: end frequency"], lower=0)
    i["chirp_duration"] = R(["chirp_duration"], 10.0, C.parameter, "s",
                            "chirp: sweep duration", lower=0, lower_open=True)[0]
    s.add_other("string", "vc_class", "vc_class", C.parameter,
                "vc: class, one of " + ", ".join(VC_CLASSES), start="VC-A")
    i["horizontal_fraction"] = R(["horizontal_fraction"], 0.3, C.parameter, "1",
                                 "vc: horizontal floor level as a fraction of the vertical",
                                 lower=0)[0]
    s.add_other("integer", "seed", "seed", C.parameter, "vc: random seed", start=0)
    s.add_other("string", "table_file", "table_file", C.parameter,
                "table: path of a CSV file with 'time' and any ground columns", start="")
    return SourceVariables(_span(y), i)
