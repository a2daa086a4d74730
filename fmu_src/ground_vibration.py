"""GroundVibration: ground (bottom-plate) motion source as a co-simulation FMU (thin FMI shell)."""

import importlib
import os

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Variability

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave = _pkg.fmu.slave
_ground = _pkg.core.ground
_err = _pkg.core.errors
_par = _pkg.core.parameters

C, V = Fmi2Causality, Fmi2Variability
LIN, VEL, AXES = _par.POSE_UNITS, _par.RATE_UNITS, _par.AXES


class GroundVibration(_slave.ArraySlave):
    """Ground pose and rate; the rate is the exact derivative of the pose signal.

    mode: steps (Fig. 4 schedule, raised-cosine rise), sine, chirp, vc
    (floor vibration to a vibration-criterion class), table (CSV file).
    """

    description = ("Ground-vibration source for the 6-DoF isolation table: steps, sine, "
                   "chirp, VC-class floor vibration or a recorded table")

    outputs_before_step = False
    # a table of ideal steps: thresholds, rows [q_b; dq_b] (one more than thresholds), out
    NT, NY = _par.N_DOF, 2 * _par.N_DOF
    native_words = NT + (NT + 1) * NY + NY

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        nb = self.native
        self.w_thr, self.w_rows = nb.alloc(self.NT), nb.alloc((self.NT + 1) * self.NY)
        self.w_y = nb.alloc(self.NY)
        A = self.add_real
        self.o = [A(n, 0.0, C.output, u, f"ground pose, {a}", depends=[])
                  for n, u, a in zip(_ground.GROUND_NAMES[:6], LIN, AXES, strict=True)]
        self.o += [A(n, 0.0, C.output, u, f"ground rate, {a} (exact derivative of the pose)",
                     depends=[])
                   for n, u, a in zip(_ground.GROUND_NAMES[6:], VEL, AXES, strict=True)]
        self.mode = "steps"
        self.add_other("string", "mode", "mode", C.parameter,
                       "signal: steps | sine | chirp | vc | table")
        self.p_rise = A("rise_time", 0.0, C.parameter, "s",
                        "steps: raised-cosine rise time (0 = ideal step)", lower=0)
        self.p_st = [A(f"step_time[{i + 1}]", float(i + 1), C.parameter, "s",
                       f"steps: time of the step along {a}") for i, a in enumerate(AXES)]
        self.p_sa = [A(f"step_amplitude[{i + 1}]", 0.01, C.parameter, u,
                       f"steps: size of the step along {a}")
                     for i, (a, u) in enumerate(zip(AXES, LIN, strict=True))]
        self.p_amp = [A(f"amplitude[{i + 1}]", 0.0, C.parameter, u,
                        f"sine/chirp: amplitude along {a}")
                      for i, (a, u) in enumerate(zip(AXES, LIN, strict=True))]
        self.p_freq = [A(f"frequency[{i + 1}]", 1.0, C.parameter, "Hz",
                         f"sine: frequency along {a}", lower=0) for i, a in enumerate(AXES)]
        self.p_ph = [A(f"phase[{i + 1}]", 0.0, C.parameter, "rad", f"sine: phase along {a}")
                     for i, a in enumerate(AXES)]
        self.p_f0 = A("chirp_f0", 0.5, C.parameter, "Hz", "chirp: start frequency", lower=0)
        self.p_f1 = A("chirp_f1", 100.0, C.parameter, "Hz", "chirp: end frequency", lower=0)
        self.p_T = A("chirp_duration", 10.0, C.parameter, "s", "chirp: sweep duration",
                     lower=0, lower_open=True)
        self.vc_class = "VC-A"
        self.add_other("string", "vc_class", "vc_class", C.parameter,
                       "vc: class, one of " + ", ".join(_ground.VC_CLASSES))
        self.p_hf = A("horizontal_fraction", 0.3, C.parameter, "1",
                      "vc: horizontal floor level as a fraction of the vertical", lower=0)
        self.seed = 0
        self.add_other("integer", "seed", "seed", C.parameter, "vc: random seed")
        self.table_file = ""
        self.add_other("string", "table_file", "table_file", C.parameter,
                       "table: path of a CSV file with 'time' and any ground columns")
        self.finalize()
        self.sl_q = slice(self.o[0], self.o[5] + 1)
        self.sl_dq = slice(self.o[6], self.o[-1] + 1)
        self.signal = None

    def check_other(self, name, value):
        if name == "seed" and not (isinstance(value, int) and value >= 0):
            return f"seed = {value!r} is out of range; expected a non-negative integer"
        if name == "mode" and value not in _ground.MODES:
            return f"mode = {value!r} is unknown; expected one of {list(_ground.MODES)}"
        if name == "vc_class" and value not in _ground.VC_CLASSES:
            return (f"vc_class = {value!r} is unknown; expected one of "
                    f"{list(_ground.VC_CLASSES)}")
        return None

    def apply_parameters(self):
        r = self.real
        # an FMU state restore applies the parameters again: keep a signal built from the
        # same ones (a long table is not parsed again)
        key = (self.mode, self.vc_class, self.seed, self.table_file,
               b"".join(r[i].tobytes() for i in (self.p_st, self.p_sa, self.p_rise, self.p_amp,
                                                  self.p_freq, self.p_ph, self.p_f0, self.p_f1,
                                                  self.p_T, self.p_hf)))
        if key == getattr(self, "_signal_key", None):
            return None
        try:
            self.signal = _ground.make_ground_signal(
                self.mode, step_time=r[self.p_st], step_amplitude=r[self.p_sa],
                rise_time=r[self.p_rise], amplitude=r[self.p_amp], frequency=r[self.p_freq],
                phase=r[self.p_ph], chirp_f0=r[self.p_f0], chirp_f1=r[self.p_f1],
                chirp_duration=r[self.p_T], vc_class=self.vc_class,
                horizontal_fraction=r[self.p_hf], seed=self.seed, table_file=self._table_path())
        except _err.ParameterError as exc:
            return f"parameters rejected ({self.mode} mode): {exc}"
        self._signal_key = key
        return None

    def _table_path(self) -> str:
        # a relative path names a file in the FMU's resources (an SSP export's copy carries
        # its table there), else the importer's working folder
        path = self.table_file
        if path and not os.path.isabs(path) and self.resources is not None:
            inside = os.path.join(str(self.resources), path)
            if os.path.exists(inside):
                return inside
        return path

    def update_outputs(self):
        q, dq = self.signal(self._time)
        r = self.real
        r[self.sl_q] = q
        r[self.sl_dq] = dq

    def step(self, t, h):
        return None                  # the time is all the state there is

    def native_program(self, h):
        # the outputs at the new time, looked up in the signal's own table (ideal steps)
        table = self.signal.tabulated()
        if table is None or self.sl_dq.start != self.sl_q.stop:
            return False
        thr, rows = table
        nb = self.native
        nb.accept(h, np.inf)                # the outputs depend on the time alone
        nb.put(self.w_thr, thr)
        nb.put(self.w_rows, rows)
        nb.op("TABLE", self.w_y, self.w_thr, thr.size, self.w_rows, self.NY)
        nb.op("STORE", self.sl_q.start, self.w_y, self.NY)
        return True
