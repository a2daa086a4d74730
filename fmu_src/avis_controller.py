"""AvisController: the sampled-data servo controller as a co-simulation FMU (thin FMI shell).

Each controller FMU (NoninteractingController, ItsController) bundles this file
as its ``<module>_core/shell.py``; the FMU's own entry point subclasses
``AvisController`` under the FMU's name, so every FMU has a module name of its
own (pythonfmu issue 228).
"""

import importlib

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Variability

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave = _pkg.fmu.slave
_par = _pkg.core.parameters
_model = _pkg.core.model
_law = _pkg.core.control_law
_err = _pkg.core.errors
_native = _pkg.fmu.native

C, V = Fmi2Causality, Fmi2Variability
GROUND, GROUND_RATE, REFS = _par.GROUND_POSE, _par.GROUND_RATE, _par.REFERENCES
LIN, VEL = _par.POSE_UNITS, _par.RATE_UNITS
NQ = _par.N_DOF
SHAPES = {"F": (NQ, 2 * NQ), "G": (NQ, NQ), "Kff": (NQ, 2 * NQ)}
U_UNIT = ("N", "N", "N", "N.m", "N.m", "N.m")
X_UNIT = LIN + VEL
V_UNIT = ("m.s", "m.s", "m.s", "rad.s", "rad.s", "rad.s")
GEOMETRY = ("c", "l_xy", "l_xz", "l_yx", "l_yz", "l_zx", "l_zy")
# sensor offsets relative to the actuators, as the plant's parameters
SHIFTS = ("dL_xy", "dL_xz", "dL_yx", "dL_yz", "dL_zx", "dL_zy")


class AvisController(_slave.ArraySlave):
    """U = -F [R⁺d; R⁺s] + G v + Kff [q_b; v_b], f = Ba⁺ U, v+ = v + h (r - R⁺d).

    One step of computation delay: the forces over [t_k, t_k+1) come from the
    inputs at t_k-1 (cosim.control_law), so no output depends on an input.
    """

    description = ("Integral-type servo controller of the 6-DoF isolation table, sampled "
                   "at the communication points with one step of computation delay "
                   "(noninteracting or ITS gains)")

    outputs_before_step = False
    # state [v; f], [x; v], f+, r, R⁺d, r - R⁺d, h (r - R⁺d), the stacked gains, R⁺
    NX, NXV = _law.N_X, _law.N_X + NQ
    native_words = (_law.STATE_SIZE + NXV + _par.N_ACT + 4 * NQ + _par.N_ACT * NXV
                    + NQ * _par.N_SENS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        nb = self.native
        self.w_state, self.w_xv, self.w_fn = (nb.alloc(_law.STATE_SIZE), nb.alloc(self.NXV),
                                              nb.alloc(_par.N_ACT))
        self.w_r, self.w_ry, self.w_e, self.w_he = (nb.alloc(NQ) for _ in range(4))
        self.w_k, self.w_rp = nb.alloc(_par.N_ACT * self.NXV), nb.alloc(NQ * _par.N_SENS)
        baked = self.load_baked()
        with self.baked_errors():
            params = _par.AvisParameters.from_dict(baked.get("params", {}))
            gains = {key: _law.check_shape(key, baked.get(key, np.zeros(shape)), shape)
                     for key, shape in SHAPES.items()}
            force_limit = float(baked.get("force_limit", 0.0))
            max_step = float(baked.get("max_step", 0.0))
            self.ground_feedforward = bool(baked.get("ground_feedforward", False))
        p, shifts = params.to_dict(), params.sensor_shifts
        A = self.add_real
        self.i_d = [A(n, 0.0, C.input, "m", f"displacement sensor {n[2:]}")
                    for n in _par.SENSORS_D]
        self.i_s = [A(n, 0.0, C.input, "m/s", f"velocity sensor {n[2:]}")
                    for n in _par.SENSORS_S]
        self.i_qb = [A(n, 0.0, C.input, u, "ground pose (bottom-plate sensors), feedforward")
                     for n, u in zip(GROUND, LIN, strict=True)]
        self.i_vb = [A(n, 0.0, C.input, u, "ground rate (bottom-plate sensors), feedforward")
                     for n, u in zip(GROUND_RATE, VEL, strict=True)]
        self.i_r = [A(n, 0.0, C.input, u, "pose reference") for n, u in zip(REFS, LIN,
                                                                         strict=True)]
        self.o_f = [A(n, 0.0, C.output, "N", f"force command of actuator {n[2:]}, computed "
                      "from the inputs one step earlier (zero over the first step)",
                      depends=[]) for n in _par.ACTUATORS]
        tun = V.tunable
        ur = _slave.unit_ratio
        self.p_F = [A(f"F[{i + 1},{j + 1}]", gains["F"][i, j], C.parameter,
                      ur(U_UNIT[i], X_UNIT[j]), "state feedback gain, U = -F X + ...",
                      variability=tun) for i in range(NQ) for j in range(2 * NQ)]
        self.p_G = [A(f"G[{i + 1},{j + 1}]", gains["G"][i, j], C.parameter,
                      ur(U_UNIT[i], V_UNIT[j]), "integral gain on v = int (r - Y) dt",
                      variability=tun) for i in range(NQ) for j in range(NQ)]
        self.p_K = [A(f"Kff[{i + 1},{j + 1}]", gains["Kff"][i, j], C.parameter,
                      ur(U_UNIT[i], X_UNIT[j]), "ground feedforward gain on [q_b; v_b]",
                      variability=tun) for i in range(NQ) for j in range(2 * NQ)]
        self.p_flim = A("force_limit", force_limit, C.parameter, "N",
                        "saturate each force command at this magnitude, with anti-windup "
                        "(0 = off)", variability=tun, lower=0)
        self.p_hmax = A("max_step", max_step, C.parameter, "s",
                        "largest communication step at which the loop with these gains is "
                        "certified stable; a larger doStep is refused (0 = no limit)",
                        variability=tun, lower=0)
        self.p_geo = {n: A(n, p[n], C.parameter, "m",
                           "actuator/sensor lever arm, for Ba⁺ and R⁺ (as the plant)",
                           lower=0) for n in GEOMETRY}
        self.p_shift = {n: A(n, shifts[n], C.parameter, "m",
                             "sensor offset from its actuator, for R⁺ (as the plant)")
                        for n in SHIFTS}
        self.add_other("boolean", "ground_feedforward", "ground_feedforward", C.parameter,
                       "apply Kff (cross-axis ground-force cancellation)", variability=tun)
        self.finalize()
        self.sl_r = slice(self.i_r[0], self.i_r[-1] + 1)
        self.sl_f = slice(self.o_f[0], self.o_f[-1] + 1)
        self.sl_x = slice(self.i_d[0], self.i_vb[-1] + 1)     # [d; s; q_b; v_b] contiguous
        self.law = None
        self.max_step = 0.0

    def default_step(self):
        # the controller step, or the certified limit of these gains if it is smaller
        hmax = float(self.real[self.p_hmax])
        return min(_par.CONTROLLER_STEP, hmax) if hmax > 0.0 else _par.CONTROLLER_STEP

    def default_stop_time(self, step):
        # as many steps as fmpy's simulate_fmu takes at this step, not one more
        n = _slave.MAX_DEFAULT_STEPS
        stop = n * step
        while stop / step > n:
            stop = float(np.nextafter(stop, 0.0))
        return stop

    def apply_parameters(self):
        r = self.real
        try:
            geo = {n: r[i] for n, i in self.p_geo.items()}
            shifts = {n: r[i] for n, i in self.p_shift.items()}
            model = _model.AvisModel(_par.AvisParameters(
                **geo, **_par.AvisParameters.sensor_fields(shifts, **geo)))
            F = r[self.p_F].reshape(SHAPES["F"])
            G = r[self.p_G].reshape(SHAPES["G"])
            K = r[self.p_K].reshape(SHAPES["Kff"])
            if self.law is None or not self.initialised:
                old = self.law
                self.law = _law.SampledController(
                    model, F, G, K, state=self.native.view(self.w_state, _law.STATE_SIZE),
                    ordered=True)
                if old is not None:
                    self.law.v, self.law.f = old.v, old.f
            else:
                self.law.set_gains(F, G, K)
        except _err.ParameterError as exc:
            return f"parameters rejected: {exc}"
        self.law.ground_feedforward = bool(self.ground_feedforward)
        self.law.force_limit = float(r[self.p_flim])
        self.max_step = float(r[self.p_hmax])
        if not self.max_step >= 0.0:      # refused at every entry; never "no limit"
            return f"parameters rejected: max_step = {self.max_step!r}; expected >= 0"
        return None

    def update_outputs(self):
        r = self.real
        r[self.sl_f] = self.law.f

    def step(self, t, h):
        if self.max_step > 0.0 and h > self.max_step * (1.0 + 1e-9):
            return (f"doStep: communicationStepSize = {h:.6g} s at t = {t:.6g} s exceeds "
                    f"max_step = {self.max_step:.6g} s, the largest step at which the loop "
                    "with these gains is certified stable; use a smaller step, or set "
                    "max_step (0 = no limit) at your own risk")
        r = self.real
        self.law.step(h, r[self.sl_x], r[self.sl_r])
        return None

    def native_program(self, h):
        # f+ = K [x; v], v+ = v + h (r - R⁺d), f = f+: the law's step without saturation
        law = self.law
        if law.force_limit > 0.0:
            return False
        nb, NX, NXV, na, ns = self.native, self.NX, self.NXV, _par.N_ACT, _par.N_SENS
        xv, v, f = self.w_xv, self.w_state, self.w_state + NQ
        # any step the Python step would take: h only scales the integration
        nb.accept(h, np.inf, self.max_step * (1.0 + 1e-9) if self.max_step > 0.0 else np.inf)
        nb.put(self.w_k, law.stacked_gain())
        nb.put(self.w_rp, law.R_pinv)
        nb.op("LOAD", xv, self.sl_x.start, NX)
        nb.op("COPY", xv + NX, v, NQ)
        nb.op("GEMV", self.w_fn, self.w_k, xv, na, NXV)
        nb.op("LOAD", self.w_r, self.sl_r.start, NQ)
        nb.op("GEMV", self.w_ry, self.w_rp, xv, NQ, ns)
        nb.op("SUB", self.w_e, self.w_r, self.w_ry, NQ)
        nb.op("SCALE", self.w_he, self.w_e, NQ, _native.H)
        nb.op("ADD", v, v, self.w_he, NQ)
        nb.op("COPY", f, self.w_fn, na)
        nb.op("STORE", self.sl_f.start, f, na)
        return True

    def internal_state(self):
        return {"v": self.law.v.copy(), "f": self.law.f.copy(),
                "saturated": self.law.saturated}

    def set_internal_state(self, state):
        self.law.v = state["v"]
        self.law.f = state["f"]
        self.law.saturated = state["saturated"]
