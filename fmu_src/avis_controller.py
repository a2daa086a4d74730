"""AvisController: the sampled-data servo controller as a co-simulation FMU (thin FMI shell).

Each controller FMU (NoninteractingController, ItsController) bundles this file
as its ``<module>_core/shell.py``; the FMU's own entry point subclasses
``AvisController`` under the FMU's name, so every FMU has a module name of its
own (pythonfmu issue 228).
"""

import importlib

import numpy as np

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave, _iface = _pkg.fmu.slave, _pkg.fmu.interfaces
_par, _model, _law, _err = (_pkg.core.parameters, _pkg.core.model, _pkg.core.control_law,
                            _pkg.core.errors)
SHAPES = _iface.GAIN_SHAPES
#: The last model built, by its geometry, which every run of a sweep shares: a model costs
#: milliseconds to build (its matrices once computed are only read), and fmi2Reset would
#: build the same one again.
_MODELS: dict = {}


class AvisController(_slave.ArraySlave):
    """U = -F [R⁺d; R⁺s] + G v + Kff [q_b; v_b], f = Ba⁺ U, v+ = v + h (r - R⁺d).

    One step of computation delay: the forces over [t_k, t_k+1) come from the
    inputs at t_k-1 (cosim.core.control_law), so no output depends on an input.
    """

    description = ("Integral-type servo controller of the 6-DoF isolation table, sampled "
                   "at the communication points with one step of computation delay "
                   "(noninteracting or ITS gains)")

    outputs_before_step = False
    native_regions = _law.SampledController.PROGRAM_REGIONS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        baked = self.load_baked()
        with self.baked_errors():
            params = _par.AvisParameters.from_dict(baked.get("params", {}))
            gains = {key: _law.check_shape(key, baked.get(key, np.zeros(shape)), shape)
                     for key, shape in SHAPES.items()}
            limits = [float(baked.get(k, 0.0)) for k in ("force_limit", "max_step")]
            self.ground_feedforward = bool(baked.get("ground_feedforward", False))
        self.v = _iface.declare_controller(self, params.to_dict(), params.sensor_shifts,
                                           gains, *limits)
        self.finalize()
        self.native_values = {"x": self.v.x, "r": self.v.r, "f": self.v.f}
        self.law = None
        self.max_step = 0.0

    def default_step(self):
        # the controller step, or the certified limit of these gains if it is smaller
        hmax = float(self.real[self.v.max_step])
        return min(_par.CONTROLLER_STEP, hmax) if hmax > 0.0 else _par.CONTROLLER_STEP

    def default_stop_time(self, step):
        # as many steps as fmpy's simulate_fmu takes at this step, not one more
        n = _slave.MAX_DEFAULT_STEPS
        stop = n * step
        while stop / step > n:
            stop = float(np.nextafter(stop, 0.0))
        return stop

    def apply_parameters(self):
        r, v = self.real, self.v
        try:
            key = b"".join(r[i].tobytes() for d in (v.geometry, v.shifts) for i in d.values())
            model = _MODELS.get(key)
            if model is None:
                geo = {n: r[i] for n, i in v.geometry.items()}
                shifts = {n: r[i] for n, i in v.shifts.items()}
                model = _model.AvisModel(_par.AvisParameters(
                    **geo, **_par.AvisParameters.sensor_fields(shifts, **geo)))
                _MODELS.clear()
                _MODELS[key] = model
            F, G, K = (r[v.gains[k]].reshape(SHAPES[k]) for k in ("F", "G", "Kff"))
            if self.law is None or not self.initialised:
                old = self.law
                self.law = _law.SampledController(
                    model, F, G, K, state=self.native.region("state"), ordered=True)
                if old is not None:
                    self.law.v, self.law.f = old.v, old.f
            else:
                self.law.set_gains(F, G, K)
        except _err.ParameterError as exc:
            return f"parameters rejected: {exc}"
        self.law.ground_feedforward = bool(self.ground_feedforward)
        self.law.force_limit = float(r[v.force_limit])
        self.max_step = float(r[v.max_step])
        if not self.max_step >= 0.0:      # refused at every entry; never "no limit"
            return f"parameters rejected: max_step = {self.max_step!r}; expected >= 0"
        return None

    def update_outputs(self):
        self.real[self.v.f] = self.law.f

    def step(self, t, h):
        if self.max_step > 0.0 and h > self.max_step * (1.0 + 1e-9):
            return (f"doStep: communicationStepSize = {h:.6g} s at t = {t:.6g} s exceeds "
                    f"max_step = {self.max_step:.6g} s, the largest step at which the loop "
                    "with these gains keeps its certified margins; use a smaller step, or set "
                    "max_step (0 = no limit) at your own risk")
        self.law.step(h, self.real[self.v.x], self.real[self.v.r])
        return None

    def native_program(self, h):
        # any step the Python step takes: up to max_step (the test of step() above)
        return self.law.program(h, self.max_step * (1.0 + 1e-9) if self.max_step > 0.0
                                else np.inf)

    def internal_state(self):
        return self.law.state_dict()

    def set_internal_state(self, state):
        self.law.set_state_dict(state)
