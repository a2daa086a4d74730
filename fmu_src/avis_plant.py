"""AvisPlant: the 6-DoF isolation table as a co-simulation FMU (thin FMI shell)."""

import importlib

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave, _iface = _pkg.fmu.slave, _pkg.fmu.interfaces
_par, _err, _faults, _plant = (_pkg.core.parameters, _pkg.core.errors, _pkg.core.faults,
                               _pkg.core.plant)


class AvisPlant(_slave.ArraySlave):
    """Top plate on four springs, eight voice-coil actuators, eight sensors.

    Exact discretisation over each communication step: forces held, ground
    ramped from its pose and rate at t_k (cosim.core.plant). The outputs come
    from the state alone (no direct feedthrough): the rates use the ground
    pose at the end of the last step's ramp.
    """

    description = ("6-DoF active vibration isolation table (noninteracting LMI paper, "
                   "2021): exact discretisation of the linear rigid-body model")

    outputs_before_step = False
    native_regions = _plant.Plant.PROGRAM_REGIONS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        baked = self.load_baked()
        with self.baked_errors():
            params = _par.AvisParameters.from_dict(baked.get("params", {}))
        self.v = _iface.declare_plant(self, params.to_dict(), params.sensor_shifts)
        self.finalize()
        self.native_values = {"u": self.v.u, "y": self.v.y}
        self.plant = None

    def check_other(self, name, value):
        if name == "noise_seed" and not (isinstance(value, int) and value >= 0):
            return f"noise_seed = {value!r} is out of range; expected a non-negative integer"
        if name.startswith("sensor_fault[") and value not in _faults.FAULT_MODES:
            return (f"{name} = {value!r} is unknown; expected one of "
                    f"{sorted(_faults.FAULT_MODES)} ({', '.join(_faults.FAULT_MODES.values())})")
        return None

    def apply_parameters(self):
        r, v = self.real, self.v
        geo = {n: r[i] for n, i in v.geometry.items()}
        shifts = {n: r[i] for n, i in v.shifts.items()}
        try:
            params = _par.AvisParameters(
                m=r[v.m], Jxx=r[v.J[0]], Jyy=r[v.J[1]], Jzz=r[v.J[2]],
                spring_stiffness=r[v.stiffness].reshape(4, 3),
                spring_damping=r[v.damping].reshape(4, 3), com_offset=r[v.com],
                **geo, **_par.AvisParameters.sensor_fields(shifts, **geo))
            plant = _plant.Plant(
                params, force_limit=float(r[v.force_limit]), actuator_gain=r[v.gain],
                sensor_noise=r[v.noise], noise_seed=int(self.noise_seed),
                sensor_faults=[getattr(self, f"sensor_fault_{i + 1}")
                               for i in range(_par.N_CHANNELS)],
                fault_values=r[v.fault_value], fault_time=float(r[v.fault_time]),
                payload_mass=float(r[v.payload_mass]), payload_time=float(r[v.payload_time]),
                state=self.native.region("state"), ordered=True,
                noise_rows=self.native.region("rows"), cursor=self.native.cursor())
        except _err.ParameterError as exc:
            return f"parameters rejected: {exc}"
        if self.plant is not None:
            plant.take_state(self.plant)
        self.plant = plant
        return None

    def update_outputs(self):
        self.real[self.v.y] = self.plant.outputs(self._time)

    def step(self, t, h):
        try:
            self.plant.step(t, h, self.real[self.v.u])    # [f; q_b; v_b], contiguous
        except _err.ParameterError as exc:                # a step map that overflows
            return f"{self.step_context(t, h)}: {exc}"
        return None

    def native_program(self, h):
        return self.plant.program(h, self._time)

    def internal_state(self):
        return self.plant.state()

    def set_internal_state(self, state):
        self.plant.set_state(state)
