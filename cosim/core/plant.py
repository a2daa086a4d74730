"""The plant as the plant FMU runs it: exact steps, outputs, actuation, sensor noise, faults."""

from __future__ import annotations

import numpy as np

from .discretize import STATE_SIZE, PlantStepper
from .errors import ParameterError
from .faults import FAULT_MODES, SensorFaults
from .linalg import matvec
from .model import AvisModel
from .parameters import ACTUATORS, AXES, RATES, SENSORS_D, SENSORS_S, AvisParameters
from .program import StepProgram, region, slot, value

__all__ = ["Plant", "N_INPUTS", "N_OUTPUTS"]

_NA, _NQ, _NS = len(ACTUATORS), len(AXES), len(SENSORS_D)
#: ``u = [f; q_b; v_b]``: actuator forces, ground pose, ground rate.
N_INPUTS = _NA + 2 * _NQ
#: ``y = [q; dq; d; s]``: pose, rate, displacement and velocity sensors.
N_OUTPUTS = len(AXES) + len(RATES) + len(SENSORS_D) + len(SENSORS_S)
_NZ = 2 * _NQ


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
    """

    #: The native block of :meth:`program`: the state ``[z; q_b,end]``, the workspace
    #: ``[z; u]``, ``z+``, ``h v_b``, the outputs, ``[Phi Gu]`` and ``C``.
    PROGRAM_REGIONS = {"state": STATE_SIZE, "zu": _NZ + N_INPUTS, "zn": _NZ, "hv": _NQ,
                       "y": N_OUTPUTS, "PhiGu": _NZ * (_NZ + N_INPUTS),
                       "C": N_OUTPUTS * STATE_SIZE}
    #: The value ranges of :meth:`program`: the inputs ``u = [f; q_b; v_b]``, the outputs.
    PROGRAM_VALUES = {"u": N_INPUTS, "y": N_OUTPUTS}

    def __init__(self, params: AvisParameters | None = None, force_limit: float = 0.0,
                 actuator_gain=None, sensor_noise=(0.0, 0.0), noise_seed: int = 0,
                 sensor_faults=None, fault_values=None, fault_time: float = 0.0,
                 payload_mass: float = 0.0, payload_time: float = 1.0, state=None,
                 ordered: bool = False):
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
        self.noise = self.sig * self.rng.standard_normal(2 * _NS) if self.noise_on \
            else np.zeros(2 * _NS)
        self.faults = SensorFaults(modes, values, fault_time, int(noise_seed))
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
        if self.noise_on:
            out[2 * _NQ:] += self.noise
        if self.faults.active:
            self.faults.apply(t, out[2 * _NQ:])
        return out

    def step(self, t: float, h: float, u) -> None:
        """Advance from ``t`` to ``t + h`` with ``u = [f; q_b; v_b]`` (20) held/ramped."""
        if self.model_after is not None and not self.payload_done \
                and t >= self.payload_time - 1e-9:
            self._switch_payload()
        if self.force_limit > 0.0 or self.gain_on:
            u = np.array(u, float)
            if self.gain_on:
                u[:_NA] *= self.gain
            if self.force_limit > 0.0:
                np.clip(u[:_NA], -self.force_limit, self.force_limit, out=u[:_NA])
        self.stepper.step_stacked(h, u)
        if self.noise_on:
            self.noise = self.sig * self.rng.standard_normal(2 * _NS)
        self.faults.advance()

    def program(self, h: float) -> StepProgram | None:
        """:meth:`step` by ``h`` and then :meth:`outputs`, as a program (None when the step
        is not linear: noise, a sensor fault, saturation, an actuator gain, a payload still
        to come; or not summed in the fixed order).

        ``z+ = [Phi Gu] [z; u]``, ``q_b,end = q_b + h v_b``, ``y = C [z; q_b,end]``, with
        the step map of :attr:`stepper` for ``h``; it accepts the steps that map is
        reused for (the discretiser's tolerance around its step).

        Parameters
        ----------
        h : float
            The step size [s].
        """
        if (self.noise_on or self.faults.active or self.force_limit > 0.0 or self.gain_on
                or (self.model_after is not None and not self.payload_done)
                or not self.ordered):
            return None
        d = self.stepper.disc(h)
        st, zu = region("state"), region("zu")
        ops = (("COPY", zu, st, _NZ),
               ("LOAD", zu.at(_NZ), value("u"), N_INPUTS),
               ("GEMV", region("zn"), region("PhiGu"), zu, _NZ, _NZ + N_INPUTS),
               ("COPY", st, region("zn"), _NZ),
               ("SCALE", region("hv"), zu.at(_NZ + _NA + _NQ), _NQ, slot("H")),    # h v_b
               ("ADD", st.at(_NZ), zu.at(_NZ + _NA), region("hv"), _NQ),
               ("GEMV", region("y"), region("C"), st, N_OUTPUTS, STATE_SIZE),
               ("STORE", value("y"), region("y"), N_OUTPUTS))
        return StepProgram(ops, {"PhiGu": d.PhiGu, "C": self.C}, d.h, self.stepper.disc.rtol)

    def _switch_payload(self) -> None:
        q, dq = self.stepper.outputs()
        qb_end = self.stepper.qb_end
        self.stepper = PlantStepper(self.model_after, state=self.stepper.state,
                                    ordered=self.ordered)
        self.stepper.reset(q0=q, dq0=dq, qb0=qb_end)
        self._output_map(self.model_after)
        self.payload_done = True

    def state(self) -> dict:
        return {"z": self.stepper.z.copy(), "qb_end": self.stepper.qb_end.copy(),
                "noise": self.noise.copy(), "rng": self.rng.bit_generator.state,
                "payload_done": self.payload_done, "faults": self.faults.state()}

    def set_state(self, state: dict) -> None:
        if state["payload_done"] != self.payload_done:    # the model of that state
            model = self.model_after if state["payload_done"] else self.model
            self.stepper = PlantStepper(model, state=self.stepper.state, ordered=self.ordered)
            self._output_map(model)
        self.stepper.z = state["z"]
        self.stepper.qb_end = state["qb_end"]
        self.noise = state["noise"]
        self.rng.bit_generator.state = state["rng"]
        self.payload_done = state["payload_done"]
        self.faults.set_state(state["faults"])
