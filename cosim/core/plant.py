"""The plant as the plant FMU runs it: exact steps, outputs, actuation, sensor noise, faults."""

from __future__ import annotations

import numpy as np

from .discretize import STATE_SIZE, PlantStepper
from .errors import ParameterError
from .faults import (
    BIAS,
    DROPOUT,
    FAULT_MODES,
    FAULT_ON_TOL,
    NOISE,
    STUCK,
    NoiseStream,
    SensorFaults,
)
from .linalg import matvec
from .model import AvisModel
from .parameters import ACTUATORS, AXES, RATES, SENSORS_D, SENSORS_S, AvisParameters
from .program import StepProgram, region, slot, value

__all__ = ["Plant", "N_INPUTS", "N_OUTPUTS", "NOISE_ROWS", "PAYLOAD_TOL"]

_NA, _NQ, _NS = len(ACTUATORS), len(AXES), len(SENSORS_D)
#: ``u = [f; q_b; v_b]``: actuator forces, ground pose, ground rate.
N_INPUTS = _NA + 2 * _NQ
#: ``y = [q; dq; d; s]``: pose, rate, displacement and velocity sensors.
N_OUTPUTS = len(AXES) + len(RATES) + len(SENSORS_D) + len(SENSORS_S)
_NZ = 2 * _NQ
#: Rows of the sensor-noise stream in the plant FMU's native block (one per point: the
#: noise and the fault noise of the 16 channels): one step in this many runs in Python,
#: which draws the next block.
NOISE_ROWS = 256
_NW = 4 * _NS                                  # a row: noise (16), fault noise (16)
#: The payload is added at the first step that starts within this of its time [s].
PAYLOAD_TOL = 1e-9


class Plant:
    """The isolation table with everything the plant FMU adds to the rigid-body model.

    The step is exact for forces held and the ground ramped over ``[t, t + h]``
    (:class:`~cosim.core.discretize.PlantStepper`); the outputs come from the state
    alone. On top: actuator effectiveness ``actuator_gain`` (8, 1 = healthy) and
    saturation ``|f_i| <= force_limit`` (0 = off), applied to the forces in that
    order; white sensor noise of standard deviation ``sensor_noise = (d, s)``
    (seeded by ``noise_seed``); sensor faults (``sensor_faults``: 16 modes of
    :data:`~cosim.core.faults.FAULT_MODES`, ``fault_values``, from ``fault_time``);
    and a payload of ``payload_mass`` added at ``payload_time`` (pose and rate
    continuous, the model changes).

    Parameters
    ----------
    params : AvisParameters, optional
        The table (default: Table 1).
    force_limit : float
        Actuator saturation [N] (0 = off).
    actuator_gain : array_like, shape (8,), optional
        Effectiveness of each actuator (1 = healthy).
    sensor_noise : (float, float)
        Standard deviation of the noise on the displacement [m] and velocity [m/s]
        sensors.
    noise_seed : int
        Seed of the sensor noise (and of the fault noise).
    sensor_faults : array_like of int, shape (16,), optional
        Fault mode per sensor channel.
    fault_values : array_like, shape (16,), optional
        Bias or noise level per channel.
    fault_time : float
        Time from which the faults act [s].
    payload_mass : float
        Mass added at ``payload_time`` [kg] (0 = none).
    payload_time : float
        Time of the payload change [s].
    state : numpy.ndarray, optional
        Buffer ``[z; q_b,end]`` (18) of the state, used in place as it is
        (:class:`~cosim.core.discretize.PlantStepper`); default: a new one.
    ordered : bool
        Sum the step's and the outputs' products in the fixed order of
        :func:`~cosim.core.linalg.ordered_matvec` (the plant FMU does), not BLAS's.
    noise_rows, cursor : numpy.ndarray, optional
        The buffer of the noise stream (:data:`NOISE_ROWS` rows of 32) and its cursor
        (two doubles), used in place (:class:`~cosim.core.faults.NoiseStream`); default:
        new ones.
    """

    #: The native block of :meth:`program`: the state ``[z; q_b,end]``, the workspace
    #: ``[z; u]``, ``z+``, ``h v_b``, the outputs, ``[Phi Gu]`` and ``C``; the actuator
    #: gains, the force limits ``[-L, L]``; the noise row, the faults' masks, held values,
    #: biases, zeros and a work vector; the noise stream.
    PROGRAM_REGIONS = {"state": STATE_SIZE, "zu": _NZ + N_INPUTS, "zn": _NZ, "hv": _NQ,
                       "y": N_OUTPUTS, "PhiGu": _NZ * (_NZ + N_INPUTS),
                       "C": N_OUTPUTS * STATE_SIZE, "gain": _NA, "lim": 2, "nz": _NW,
                       "stuck": 2 * _NS, "bias": 2 * _NS, "dropout": 2 * _NS,
                       "noisy": 2 * _NS, "held": 2 * _NS, "values": 2 * _NS,
                       "zeros": 2 * _NS, "tmp": 2 * _NS, "rows": NOISE_ROWS * _NW}
    #: The value ranges of :meth:`program`: the inputs ``u = [f; q_b; v_b]``, the outputs.
    PROGRAM_VALUES = {"u": N_INPUTS, "y": N_OUTPUTS}

    def __init__(self, params: AvisParameters | None = None, force_limit: float = 0.0,
                 actuator_gain=None, sensor_noise=(0.0, 0.0), noise_seed: int = 0,
                 sensor_faults=None, fault_values=None, fault_time: float = 0.0,
                 payload_mass: float = 0.0, payload_time: float = 1.0, state=None,
                 ordered: bool = False, noise_rows=None, cursor=None):
        params = AvisParameters() if params is None else params
        gain = np.ones(_NA) if actuator_gain is None else np.array(actuator_gain, float)
        modes = np.zeros(2 * _NS, int) if sensor_faults is None else np.array(sensor_faults)
        values = np.zeros(2 * _NS) if fault_values is None else np.array(fault_values, float)
        noise = np.array(sensor_noise, float).reshape(-1)
        for name, arr, shape in (("actuator_gain", gain, (_NA,)),
                                 ("sensor_faults", modes, (2 * _NS,)),
                                 ("fault_values", values, (2 * _NS,)),
                                 ("sensor_noise", noise, (2,))):
            if arr.shape != shape:
                raise ParameterError(f"{name} must have shape {shape}, got shape {arr.shape}")
        checks = [("force_limit", force_limit, force_limit >= 0),
                  ("payload_time", payload_time, payload_time >= 0),
                  ("payload_mass", payload_mass, params.m + payload_mass > 0)]
        for name, x, ok in checks:
            if not (np.isfinite(x) and ok):
                raise ParameterError(f"{name} = {x!r} is out of range")
        if np.any(gain < 0) or not np.all(np.isfinite(gain)):
            raise ParameterError(f"actuator_gain must be finite and >= 0, got {gain.tolist()}")
        if np.any(noise < 0) or not np.all(np.isfinite(noise)):
            raise ParameterError(f"sensor_noise must be finite and >= 0, got {noise.tolist()}")
        bad = [int(m) for m in modes if int(m) not in FAULT_MODES]
        if bad:
            raise ParameterError(f"sensor_faults {bad} unknown; expected {sorted(FAULT_MODES)}")
        self.params = params
        self.model = AvisModel(params)
        self.model_after = (AvisModel(params.replace(m=params.m + payload_mass))
                            if payload_mass != 0.0 else None)
        self.payload_time = float(payload_time)
        self.payload_done = False
        self.force_limit = float(force_limit)
        self.gain = gain
        self.gain_on = bool(np.any(gain != 1.0))
        self.sig = np.concatenate([np.full(_NS, noise[0]), np.full(_NS, noise[1])])
        self.noise_on = bool(self.sig.any())
        self.rng = np.random.default_rng(int(noise_seed))
        self.faults = SensorFaults(modes, values, fault_time, int(noise_seed))
        sources = [(self.rng, self.sig, 0) if self.noise_on else None,
                   self.faults.noise_source()]
        # the sensor noise and the fault noise, one row per point, drawn in blocks ahead
        self.stream = None
        if any(src is not None for src in sources):
            self.stream = NoiseStream(sources, noise_rows, cursor, cap=NOISE_ROWS)
        self.ordered = bool(ordered)
        self._mv = matvec(self.ordered)
        self.stepper = PlantStepper(self.model, state=state, ordered=self.ordered)
        self._output_map(self.model)
        self._zq = np.zeros(3 * _NQ)                  # [z; q_b at the end of the step]

    def _output_map(self, model: AvisModel) -> None:
        # y = C [z; q_b]: pose, rate = w + Lw q_b, sensors R q and R dq
        R, Lw = np.array(model.R), np.array(self.stepper.Lw)
        Z, eye, Zs = np.zeros((_NQ, _NQ)), np.eye(_NQ), np.zeros((_NS, _NQ))
        self.C = np.block([[eye, Z, Z], [Z, eye, Lw], [R, Zs, Zs], [Zs, R, R @ Lw]])

    def take_state(self, other: Plant) -> None:
        """Continue from another plant's state (parameters changed before a run)."""
        self.stepper.state[:] = other.stepper.state     # the same buffer is fine

    def outputs(self, t: float) -> np.ndarray:
        """``[q; dq; d; s]`` at ``t`` from the state, with noise and faults (28)."""
        zq = self._zq
        zq[:2 * _NQ] = self.stepper.z
        zq[2 * _NQ:] = self.stepper.qb_end
        out = self._mv(self.C, zq)
        row = self.stream.current() if self.stream is not None else None
        if self.noise_on:
            out[2 * _NQ:] += row[:2 * _NS]
        if self.faults.active:
            self.faults.apply(t, out[2 * _NQ:], None if row is None else row[2 * _NS:])
        return out

    def step(self, t: float, h: float, u) -> None:
        """Advance from ``t`` to ``t + h`` with ``u = [f; q_b; v_b]`` (20) held/ramped."""
        if self.model_after is not None and not self.payload_done \
                and t >= self.payload_time - PAYLOAD_TOL:
            self._switch_payload()
        if self.force_limit > 0.0 or self.gain_on:
            u = np.array(u, float)
            if self.gain_on:
                u[:_NA] *= self.gain
            if self.force_limit > 0.0:
                np.clip(u[:_NA], -self.force_limit, self.force_limit, out=u[:_NA])
        self.stepper.step_stacked(h, u)
        if self.stream is not None:
            self.stream.advance()

    def program(self, h: float, t: float = 0.0) -> StepProgram | None:
        """:meth:`step` by ``h`` and then :meth:`outputs`, as a program, for the steps after
        the point at ``t`` (None when the products are not summed in the fixed order).

        ``z+ = [Phi Gu] [z; u]`` (the forces times ``actuator_gain`` and clipped to
        ``force_limit`` first, where they are on), ``q_b,end = q_b + h v_b``, ``y = C [z;
        q_b,end]``, plus the row of the noise stream, then the sensor faults (if they act
        at ``t``: each channel of a mode replaced by its held value, its value plus a
        bias or the fault noise, or zero), with the step map of :attr:`stepper` for ``h``;
        it accepts the steps that map is reused for (the discretiser's tolerance around
        its step), before the payload change (a step that starts within
        :data:`PAYLOAD_TOL` of it switches the model in Python) and, while the faults
        do not act yet, ending before they do.

        Parameters
        ----------
        h : float
            The step size [s].
        t : float
            The time of the current point [s].
        """
        if not self.ordered:
            return None
        d = self.stepper.disc(h)
        st, zu, f, ys = region("state"), region("zu"), region("zu", _NZ), region("y", 2 * _NQ)
        consts = {"PhiGu": d.PhiGu, "C": self.C}
        ops = [("COPY", zu, st, _NZ), ("LOAD", zu.at(_NZ), value("u"), N_INPUTS)]
        if self.gain_on:                                       # u[:8] *= gain
            ops.append(("MUL", f, f, region("gain"), _NA))
            consts["gain"] = self.gain
        if self.force_limit > 0.0:                             # clip to [-L, L]
            ops.append(("CLIP", f, f, _NA, region("lim"), region("lim", 1)))
            consts["lim"] = np.array([-self.force_limit, self.force_limit])
        ops += [("GEMV", region("zn"), region("PhiGu"), zu, _NZ, _NZ + N_INPUTS),
                ("COPY", st, region("zn"), _NZ),
                ("SCALE", region("hv"), zu.at(_NZ + _NA + _NQ), _NQ, slot("H")),    # h v_b
                ("ADD", st.at(_NZ), zu.at(_NZ + _NA), region("hv"), _NQ),
                ("GEMV", region("y"), region("C"), st, N_OUTPUTS, STATE_SIZE)]
        if self.stream is not None:
            ops.append(("STREAM", region("nz"), region("rows"), _NW, self.stream.cap))
        if self.noise_on:
            ops.append(("ADD", ys, ys, region("nz"), 2 * _NS))
        end_before = np.inf
        if self.faults.active and not self.faults.acting(t):
            end_before = self.faults.t_fault - FAULT_ON_TOL      # Python from that step
        elif self.faults.active:
            ops += self._fault_ops(consts)
        ops.append(("STORE", value("y"), region("y"), N_OUTPUTS))
        start_before = (self.payload_time - PAYLOAD_TOL
                        if self.model_after is not None and not self.payload_done else np.inf)
        return StepProgram(tuple(ops), consts, d.h, self.stepper.disc.rtol,
                           start_before=start_before, end_before=end_before)

    def _fault_ops(self, consts: dict) -> list:
        """The sensor faults as operations on the sensor outputs, in the modes' order of
        :meth:`~cosim.core.faults.SensorFaults.apply` (one mode per channel)."""
        fl, ys, tmp = self.faults, region("y", 2 * _NQ), region("tmp")
        held = np.where(np.isnan(fl.held), 0.0, fl.held)   # held at the first faulty point
        consts.update(stuck=fl.masks[STUCK], bias=fl.masks[BIAS], dropout=fl.masks[DROPOUT],
                      noisy=fl.masks[NOISE], held=held, values=fl.values,
                      zeros=np.zeros(2 * _NS))
        n, ops = 2 * _NS, []
        if fl.masks[STUCK].any():
            ops.append(("SELECT", ys, region("stuck"), region("held"), n))
        if fl.masks[BIAS].any():
            ops += [("ADD", tmp, ys, region("values"), n),
                    ("SELECT", ys, region("bias"), tmp, n)]
        if fl.masks[DROPOUT].any():
            ops.append(("SELECT", ys, region("dropout"), region("zeros"), n))
        if fl.masks[NOISE].any():
            ops += [("ADD", tmp, ys, region("nz", 2 * _NS), n),
                    ("SELECT", ys, region("noisy"), tmp, n)]
        return ops

    def _switch_payload(self) -> None:
        q, dq = self.stepper.outputs()
        qb_end = self.stepper.qb_end
        self.stepper = PlantStepper(self.model_after, state=self.stepper.state,
                                    ordered=self.ordered)
        self.stepper.reset(q0=q, dq0=dq, qb0=qb_end)
        self._output_map(self.model_after)
        self.payload_done = True

    def state(self) -> dict:
        """The state to save (the FMU state's ``internal``): ``z``, ``qb_end``, the current
        sensor noise and its generator (as one draw per point would have left it), the
        payload switch and the faults' (held values, fault noise and its generator)."""
        noise, fault_noise = (self.stream.state() if self.stream is not None
                              else [None, None])
        faults = self.faults.state()
        faults["noise"], faults["rng"] = (fault_noise if fault_noise is not None
                                          else (np.zeros(2 * _NS),
                                                self.faults.rng.bit_generator.state))
        noise, rng = (noise if noise is not None
                      else (np.zeros(2 * _NS), self.rng.bit_generator.state))
        return {"z": self.stepper.z.copy(), "qb_end": self.stepper.qb_end.copy(),
                "noise": noise, "rng": rng, "payload_done": self.payload_done,
                "faults": faults}

    def set_state(self, state: dict) -> None:
        """Restore a state of :meth:`state`.

        Parameters
        ----------
        state : dict
            As :meth:`state` returned it.
        """
        if state["payload_done"] != self.payload_done:    # the model of that state
            model = self.model_after if state["payload_done"] else self.model
            self.stepper = PlantStepper(model, state=self.stepper.state, ordered=self.ordered)
            self._output_map(model)
        self.stepper.z = state["z"]
        self.stepper.qb_end = state["qb_end"]
        self.payload_done = state["payload_done"]
        fs = state["faults"]
        self.faults.set_state(fs)
        self.rng.bit_generator.state = state["rng"]
        self.faults.rng.bit_generator.state = fs["rng"]
        if self.stream is not None:
            self.stream.set_state([(state["noise"], state["rng"]) if self.noise_on else None,
                                   (fs["noise"], fs["rng"]) if self.faults.noisy else None])
