"""AvisPlant: the 6-DoF isolation table as a co-simulation FMU (thin FMI shell)."""

import importlib

from pythonfmu import Fmi2Causality, Fmi2Variability

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave = _pkg.fmu.slave
_par = _pkg.core.parameters
_err = _pkg.core.errors
_faults = _pkg.core.faults
_plant = _pkg.core.plant
_disc = _pkg.core.discretize
_native = _pkg.fmu.native

C, V = Fmi2Causality, Fmi2Variability
POSE, RATE, GROUND, GROUND_RATE = _par.AXES, _par.RATES, _par.GROUND_POSE, _par.GROUND_RATE
LIN, VEL, AXIS_WORDS = _par.POSE_UNITS, _par.RATE_UNITS, _par.AXIS_WORDS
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


class AvisPlant(_slave.ArraySlave):
    """Top plate on four springs, eight voice-coil actuators, eight sensors.

    Exact discretisation over each communication step: forces held, ground
    ramped from its pose and rate at t_k (cosim.discretize). The outputs come
    from the state alone (no direct feedthrough): the rates use the ground
    pose at the end of the last step's ramp.
    """

    description = ("6-DoF active vibration isolation table (noninteracting LMI paper, "
                   "2021): exact discretisation of the linear rigid-body model")

    outputs_before_step = False
    # state [z; q_b,end], workspace [z; u], z+, h v_b, the outputs, [Phi Gu], C
    NZ, NU, NY = 2 * _par.N_DOF, _plant.N_INPUTS, _plant.N_OUTPUTS
    native_words = (_disc.STATE_SIZE + (NZ + NU) + NZ + _par.N_DOF + NY
                    + NZ * (NZ + NU) + NY * _disc.STATE_SIZE)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        nb, NZ, NU, NY = self.native, self.NZ, self.NU, self.NY
        self.w_state = nb.alloc(_disc.STATE_SIZE)
        self.w_zu, self.w_zn = nb.alloc(NZ + NU), nb.alloc(NZ)
        self.w_hv, self.w_y = nb.alloc(_par.N_DOF), nb.alloc(NY)
        self.w_phigu, self.w_c = nb.alloc(NZ * (NZ + NU)), nb.alloc(NY * _disc.STATE_SIZE)
        baked = self.load_baked()
        with self.baked_errors():
            params = _par.AvisParameters.from_dict(baked.get("params", {}))
        p, shifts = params.to_dict(), params.sensor_shifts
        A = self.add_real
        self.i_f = [A(n, 0.0, C.input, "N", f"force of actuator {n[2:]} along its axis")
                    for n in _par.ACTUATORS]
        self.i_qb = [A(n, 0.0, C.input, u, f"ground (bottom plate) pose, {w}")
                     for n, u, w in zip(GROUND, LIN, AXIS_WORDS, strict=True)]
        self.i_vb = [A(n, 0.0, C.input, u, f"ground (bottom plate) rate, {w}")
                     for n, u, w in zip(GROUND_RATE, VEL, AXIS_WORDS, strict=True)]
        self.o = [A(n, 0.0, C.output, u, f"top-plate pose, {w}", depends=[])
                  for n, u, w in zip(POSE, LIN, AXIS_WORDS, strict=True)]
        self.o += [A(n, 0.0, C.output, u, f"top-plate rate, {w}", depends=[])
                   for n, u, w in zip(RATE, VEL, AXIS_WORDS, strict=True)]
        self.o += [A(n, 0.0, C.output, "m", f"displacement sensor {n[2:]} along its axis",
                     depends=[]) for n in _par.SENSORS_D]
        self.o += [A(n, 0.0, C.output, "m/s", f"velocity sensor {n[2:]} along its axis",
                     depends=[]) for n in _par.SENSORS_S]
        self.p_m = A("m", p["m"], C.parameter, "kg", "sprung mass", lower=0, lower_open=True)
        self.p_J = [A(n, p[n], C.parameter, "kg.m2", f"moment of inertia {n[1:]}",
                      lower=0, lower_open=True) for n in ("Jxx", "Jyy", "Jzz")]
        self.p_geo = {n: A(n, p[n], C.parameter, "m", d, lower=0)
                      for n, d in GEOMETRY.items()}
        self.p_shift = {n: A(n, shifts[n], C.parameter, "m",
                             f"{d}: sensor offset from its actuator (0 = at the actuator)")
                        for n, d in SHIFTS.items()}
        ax = "xyz"
        self.p_k = [A(f"spring_stiffness[{i + 1},{j + 1}]", p["spring_stiffness"][i][j],
                      C.parameter, "N/m", f"stiffness of spring {i + 1} along {ax[j]}",
                      lower=0, lower_open=True) for i in range(4) for j in range(3)]
        self.p_c = [A(f"spring_damping[{i + 1},{j + 1}]", p["spring_damping"][i][j],
                      C.parameter, "N.s/m", f"damping of spring {i + 1} along {ax[j]}",
                      lower=0) for i in range(4) for j in range(3)]
        self.p_com = [A(f"com_offset[{i + 1}]", p["com_offset"][i], C.parameter, "m",
                        f"centre of mass displaced along {ax[i]} from the nominal point the "
                        "lever arms are measured from (off-centre payload)") for i in range(3)]
        self.p_noise_d = A("sensor_noise_d", 0.0, C.parameter, "m",
                           "standard deviation of white noise on each displacement sensor "
                           "(0 = off)", lower=0)
        self.p_noise_s = A("sensor_noise_s", 0.0, C.parameter, "m/s",
                           "standard deviation of white noise on each velocity sensor "
                           "(0 = off)", lower=0)
        self.p_flim = A("force_limit", 0.0, C.parameter, "N",
                        "actuator force saturation |f_i| <= force_limit (0 = off)", lower=0)
        self.noise_seed = 0
        self.add_other("integer", "noise_seed", "noise_seed", C.parameter,
                       "seed of the sensor-noise generator")
        # fault injection (all off by default)
        self.p_again = [A(f"actuator_gain[{i + 1}]", 1.0, C.parameter, "1",
                          f"effectiveness of actuator {n[2:]} (1 = healthy, 0 = failed)",
                          lower=0) for i, n in enumerate(_par.ACTUATORS)]
        channels = _par.SENSORS_D + _par.SENSORS_S
        for i, n in enumerate(channels):
            setattr(self, f"sensor_fault_{i + 1}", 0)
            self.add_other("integer", f"sensor_fault[{i + 1}]", f"sensor_fault_{i + 1}",
                           C.parameter, f"fault of sensor channel {n}: 0 none, 1 stuck, "
                                        "2 bias, 3 dropout, 4 noise")
        self.p_fval = [A(f"sensor_fault_value[{i + 1}]", 0.0, C.parameter,
                         "m" if i < _par.N_SENS else "m/s",
                         f"bias (mode 2) or noise standard deviation (mode 4) of {n}")
                       for i, n in enumerate(channels)]
        self.p_ftime = A("sensor_fault_time", 0.0, C.parameter, "s",
                         "time from which the sensor faults act")
        self.p_pmass = A("payload_mass", 0.0, C.parameter, "kg",
                         "mass added to the plate at payload_time (0 = no payload change)")
        self.p_ptime = A("payload_time", 1.0, C.parameter, "s",
                         "time of the payload change", lower=0)
        self.finalize()
        self.sl_f = slice(self.i_f[0], self.i_vb[-1] + 1)        # [f, q_b, v_b] contiguous
        self.sl_o = slice(self.o[0], self.o[-1] + 1)
        self.plant = None

    def check_other(self, name, value):
        if name == "noise_seed" and not (isinstance(value, int) and value >= 0):
            return f"noise_seed = {value!r} is out of range; expected a non-negative integer"
        if name.startswith("sensor_fault[") and value not in _faults.FAULT_MODES:
            return (f"{name} = {value!r} is unknown; expected one of "
                    f"{sorted(_faults.FAULT_MODES)} ({', '.join(_faults.FAULT_MODES.values())})")
        return None

    def _geometry(self) -> dict:
        r = self.real
        geo = {n: r[i] for n, i in self.p_geo.items()}
        shifts = {n: r[i] for n, i in self.p_shift.items()}
        return {**geo, **_par.AvisParameters.sensor_fields(shifts, **geo)}

    # parameters -> the plant core
    def apply_parameters(self):
        r = self.real
        try:
            params = _par.AvisParameters(
                m=r[self.p_m], Jxx=r[self.p_J[0]], Jyy=r[self.p_J[1]], Jzz=r[self.p_J[2]],
                spring_stiffness=r[self.p_k].reshape(4, 3),
                spring_damping=r[self.p_c].reshape(4, 3), com_offset=r[self.p_com],
                **self._geometry())
            plant = _plant.Plant(
                params, force_limit=float(r[self.p_flim]), actuator_gain=r[self.p_again],
                sensor_noise=(r[self.p_noise_d], r[self.p_noise_s]),
                noise_seed=int(self.noise_seed),
                sensor_faults=[getattr(self, f"sensor_fault_{i + 1}")
                               for i in range(_par.N_CHANNELS)],
                fault_values=r[self.p_fval], fault_time=float(r[self.p_ftime]),
                payload_mass=float(r[self.p_pmass]), payload_time=float(r[self.p_ptime]),
                state=self.native.view(self.w_state, _disc.STATE_SIZE), ordered=True)
        except _err.ParameterError as exc:
            return f"parameters rejected: {exc}"
        if self.plant is not None:
            plant.take_state(self.plant)
        self.plant = plant
        return None

    def update_outputs(self):
        self.real[self.sl_o] = self.plant.outputs(self._time)

    def step(self, t, h):
        try:
            self.plant.step(t, h, self.real[self.sl_f])   # [f; q_b; v_b], contiguous
        except _err.ParameterError as exc:                # a step map that overflows
            return f"{self.step_context(t, h)}: {exc}"
        return None

    def native_program(self, h):
        # z+ = [Phi Gu] [z; u], q_b,end = q_b + h v_b, y = C [z; q_b,end]: the plant core's
        # step and outputs, whenever nothing nonlinear or random is on
        pl = self.plant
        if (pl.noise_on or pl.faults.active or pl.force_limit > 0.0 or pl.gain_on
                or (pl.model_after is not None and not pl.payload_done)):
            return False
        nb, NZ, NU, NQ = self.native, self.NZ, self.NU, _par.N_DOF
        zu, st, na = self.w_zu, self.w_state, _par.N_ACT
        d = pl.stepper.disc(h)
        # the steps whose map is this one: the discretiser's own test (the last map first)
        nb.accept(d.h, pl.stepper.disc.rtol)
        nb.put(self.w_phigu, d.PhiGu)
        nb.put(self.w_c, pl.C)
        nb.op("COPY", zu, st, NZ)
        nb.op("LOAD", zu + NZ, self.sl_f.start, NU)
        nb.op("GEMV", self.w_zn, self.w_phigu, zu, NZ, NZ + NU)
        nb.op("COPY", st, self.w_zn, NZ)
        nb.op("SCALE", self.w_hv, zu + NZ + na + NQ, NQ, _native.H)      # h v_b
        nb.op("ADD", st + NZ, zu + NZ + na, self.w_hv, NQ)
        nb.op("GEMV", self.w_y, self.w_c, st, self.NY, _disc.STATE_SIZE)
        nb.op("STORE", self.sl_o.start, self.w_y, self.NY)
        return True

    def internal_state(self):
        return self.plant.state()

    def set_internal_state(self, state):
        self.plant.set_state(state)
