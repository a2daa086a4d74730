"""The FMI 2.0 co-simulation state machine of the slaves, their steps, and their two kinds of error.

Errors. Bad input is never raised (pythonfmu's binary turns an exception into
``fmi2Fatal``, the project's binary into a broken instance): :meth:`FmiMachine.fail`
logs it at ``fmi2Error`` and puts the instance in the error state, where every later
``doStep`` returns ``False`` with the message; :meth:`FmiMachine.refuse` fails the
current call only. The FMU's binary reads the refusal counter and returns ``fmi2Error``.
A step whose outputs are not finite fails in that step.

Parameters. Setting a parameter calls :meth:`FmiMachine.invalidate_parameters`: the
parameters are applied again before the next output or step, and the published step
program is withdrawn at once (it was built from the old ones).
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from .abi import FLAG_ERRORS, TIME_RTOL

__all__ = ["FmiMachine", "STATE_WORDS"]

#: The FMI states, as messages name them.
STATE_WORDS = {"instantiated": "instantiated", "initialization": "in initialization mode",
               "step": "stepping", "terminated": "terminated"}


class FmiMachine:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: the call sequence, ``doStep``, the
    outputs' refresh, errors and the invalidation of the parameters."""

    _STATE_WORDS = STATE_WORDS

    def _machine_init(self) -> None:
        self.error_message: str | None = None
        self.initialised = False
        self._fmi_state = "instantiated"
        self._time = 0.0
        self._stale = True
        self._params_changed = True

    def invalidate_parameters(self) -> None:
        """Parameters changed: apply them before the next output or step, and withdraw the
        published step program now."""
        self._params_changed = True
        self.withdraw_program()

    # --- errors ---------------------------------------------------------------------
    def refuse(self, message: str) -> None:
        """Log ``message`` at fmi2Error for the current call only: the call fails (the
        binary reads the error counter), the instance goes on as before.

        Parameters
        ----------
        message : str
            What was refused, naming the call, the variable and the value.
        """
        self._flags[FLAG_ERRORS] += 1
        self.log(message, Fmi2Status.error)

    def fail(self, message: str) -> None:
        """Log ``message`` at fmi2Error and put the instance in the error state.

        The error counter tells the binary that the current call failed, whatever the
        host's logging settings. The outputs stay stale from now on, so every
        fmi2GetReal comes to Python, which refuses non-finite values.

        Parameters
        ----------
        message : str
            What failed, naming the variable, the value and what was expected.
        """
        self.error_message = message
        self.withdraw_program()
        self._stale = True
        self._flags[FLAG_ERRORS] += 1
        self.log(message, Fmi2Status.error)

    # --- FMI 2.0 call sequence ---------------------------------------------------------
    def _illegal(self, call: str, allowed: str) -> bool:
        """Refuse ``call`` if the state is not ``allowed``; True when refused."""
        if self._fmi_state == allowed:
            return False
        self.refuse(f"{call}: illegal call sequence: the instance is "
                    f"{STATE_WORDS[self._fmi_state]}, {call} is allowed only when "
                    f"{STATE_WORDS[allowed]}")
        return True

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self._illegal("fmi2SetupExperiment", "instantiated"):
            return
        if not math.isfinite(start_time):
            return self.refuse(f"fmi2SetupExperiment: startTime = {start_time!r}; expected a "
                               "finite time")
        self._time = float(start_time)
        self.experiment(self._time)

    def enter_initialization_mode(self):
        if self._illegal("fmi2EnterInitializationMode", "instantiated"):
            return
        self._fmi_state = "initialization"

    def exit_initialization_mode(self):
        if self._illegal("fmi2ExitInitializationMode", "initialization"):
            return
        self._fmi_state = "step"
        self.initialised = True
        with np.errstate(all="ignore"):
            self._refresh("fmi2ExitInitializationMode")

    def terminate(self):
        if self._illegal("fmi2Terminate", "step"):
            return
        self._fmi_state = "terminated"
        self.withdraw_program()     # doStep and setReal now go to Python, which refuse them
        self._fast_in[:] = 0

    def _refresh(self, context) -> None:
        """Apply changed parameters, compute the outputs and check that they are finite.

        ``context`` starts the message: the call, or ``(t, h)`` for a step (formatted only
        when something fails). Callers run it under ``np.errstate``.
        """
        if self._params_changed:
            self._params_changed = False
            msg = self.apply_parameters()
            if msg is not None:
                self.fail(msg)
        if self.error_message is None:
            self.update_outputs()
            out = self.real[self.variables.outputs]
            # a finite sum proves every output finite; only then is the exact test skipped
            if not math.isfinite(out.sum()) and not np.isfinite(out).all():
                k = int(np.argmax(~np.isfinite(out)))
                name = self.variables.real_name(self.variables.outputs.start + k)
                if isinstance(context, tuple):
                    context = self.step_context(*context)
                self.fail(f"{context}: outputs are not finite ({name} = {float(out[k])!r}): "
                          "the step overflowed (a step size, parameter or input out of "
                          "range, or a diverging closed loop)")
        self._stale = self.error_message is not None

    @staticmethod
    def step_context(t: float, h: float) -> str:
        """How messages about the step from ``t`` by ``h`` begin.

        Parameters
        ----------
        t, h : float
            The communication point and the step size [s].
        """
        return f"doStep from t = {t:.9g} s (h = {h:.6g} s)"

    def do_step(self, current_time, step_size):
        with np.errstate(all="ignore"):
            return self._do_step(current_time, step_size)

    def _do_step(self, current_time, step_size):
        if self._illegal("fmi2DoStep", "step"):
            return False
        if not math.isfinite(current_time):
            self.refuse(f"doStep: currentCommunicationPoint = {current_time!r}; expected a "
                        "finite time")
            return False
        if abs(current_time - self._time) > TIME_RTOL * max(abs(self._time), step_size):
            self.refuse(f"doStep: currentCommunicationPoint = {current_time:.12g} s, but this "
                        f"instance is at t = {self._time:.12g} s; it steps from where the "
                        "last step ended (restore an FMU state to go back)")
            return False
        if self.error_message is not None:
            self.log(f"doStep refused at t = {current_time:.9g} s: {self.error_message}",
                     Fmi2Status.error)
            return False
        if not (math.isfinite(step_size) and step_size > 0):
            self.fail(f"doStep: communicationStepSize = {step_size!r} at t = "
                      f"{current_time:.9g} s; expected a positive step")
            return False
        context = (current_time, step_size)
        if self._params_changed or (self._stale and self.outputs_before_step):
            self._refresh(context)
            if self.error_message is not None:
                return False
        msg = self.step(current_time, step_size)
        if msg is not None:
            self.fail(msg)
            return False
        self._time = current_time + step_size
        # the outputs of the new point, now: a step that overflows fails here, and the
        # binary serves the next fmi2GetReal without Python
        self._refresh(context)
        if self.error_message is not None:
            return False
        self._publish_program(step_size)
        return True

    def _native_step_failed(self, current_time, step_size) -> None:
        """Called by the FMU's binary after a native step from ``current_time`` stored
        outputs that are not finite: fail as the Python step fails, with its message
        (the outputs computed again from the state the program left, bit for bit the
        ones it stored)."""
        with np.errstate(all="ignore"):
            self.withdraw_program()
            self._refresh((current_time, step_size))
        if self.error_message is None:     # cannot happen: the two paths agree bit for bit
            self.fail(f"{self.step_context(current_time, step_size)}: the native step "
                      "stored outputs that are not finite")
