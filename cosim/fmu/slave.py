"""FMI plumbing shared by the pythonfmu slaves: array-backed variables, units, structure, errors.

Nothing here knows the physics; the slaves in ``fmu_src/`` combine this with
the numerical core (model, discretisation, control law, ground signals).
"""

from __future__ import annotations

import math
import sys

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, String
from pythonfmu.enums import Fmi2Status

from .access import ValueAccess
from .declare import (
    BAKED_FILE,
    DEFAULT_STOP_TIME,
    MAX_DEFAULT_STEPS,
    BakedValuesError,
    Declarations,
)
from .description import UNIT_DEFINITIONS, ModelDescription, unit_ratio
from .layout import (
    FAST_INPUT,
    FAST_STALES,
    FLAG_ERRORS,
    FLAG_NATIVE,
    FLAG_NATIVE_STEPS,
    FLAG_STALE,
    GATEWAY_LAYOUT_VERSION,
    GATEWAY_VARIABLE,
    TIME_RTOL,
)
from .native import TIME, NativeBlock
from .snapshot import FmuSnapshot

__all__ = ["ArraySlave", "UNIT_DEFINITIONS", "BAKED_FILE", "unit_ratio", "GATEWAY_VARIABLE",
           "GATEWAY_LAYOUT_VERSION", "FLAG_STALE", "FLAG_ERRORS", "FLAG_NATIVE",
           "FLAG_NATIVE_STEPS", "FAST_INPUT", "FAST_STALES", "TIME_RTOL", "BakedValuesError",
           "DEFAULT_STOP_TIME", "MAX_DEFAULT_STEPS"]

_C = Fmi2Causality
_V = Fmi2Variability


class ArraySlave(Declarations, ValueAccess, FmuSnapshot, ModelDescription, Fmi2Slave):
    """A pythonfmu slave whose Real variables live in one numpy array.

    Subclasses declare variables with :meth:`add_real` & co. in ``__init__``
    and call :meth:`finalize`; they implement :meth:`update_outputs`,
    :meth:`step` and, for FMU state, :meth:`internal_state` /
    :meth:`set_internal_state`.

    Errors. Bad input is never raised (pythonfmu's binary turns an exception into
    ``fmi2Fatal``, the project's binary into a broken instance): :meth:`fail` logs it
    at ``fmi2Error`` and puts the instance in the error state, where every later
    ``doStep`` returns ``False`` with the message; :meth:`refuse` fails the current
    call only. The FMU's binary reads the refusal counter and returns ``fmi2Error``.
    A step whose outputs are not finite fails in that step, and numpy's floating-point
    warnings never reach the host (every numeric entry point runs under
    ``np.errstate(all="ignore")`` and checks its results instead).

    Native steps. A subclass whose step can be purely linear sets
    :attr:`native_words`, keeps its state in :attr:`native` (a
    :class:`~cosim.fmu.native.NativeBlock`) and implements
    :meth:`native_program`; after each step that Python ran, the program is
    published, and the C binary runs the following steps of the same size
    itself, until anything the program does not cover happens.
    """

    #: Doubles of native block the subclass needs (0: no native steps).
    native_words = 0

    def __init__(self, **kwargs):
        # the native block first: it holds the time, which everything below may set
        self.native = NativeBlock(self.native_words)
        super().__init__(**kwargs)
        if self.resources is not None:
            # pythonfmu puts the resources folder on sys.path for every instance: once is enough
            res = str(self.resources)
            while sys.path.count(res) > 1:
                sys.path.remove(res)
        # flags[0]: outputs stale. Shared with the binary's C fast path (see _gateway).
        self._flags = np.array([1, 0, 0, 0], dtype=np.int64)
        self.native_step = bool(self.native_words)
        self._native_reader = False     # the C binary read the layout: programs have a reader
        self._real_list: list[float] = []
        self._ridx_list: list[int] = []          # per value reference: index in _real or -1
        self._names: list[str] = []
        self._units: dict[int, str] = {}
        self._depends: dict[int, list[str]] = {}
        self._settable_run: list[bool] = []     # settable after initialisation
        self._settable_init: list[bool] = []    # settable before initialisation ends
        self._lower: list[float] = []
        self._lower_open: list[bool] = []
        self._param: list[bool] = []
        self._other_attrs: dict[str, str] = {}
        self._plans: dict[tuple, tuple] = {}
        # value reference 0: the binary's handshake (memory layout of the values)
        hs = String(GATEWAY_VARIABLE, causality=_C.local, variability=_V.fixed,
                    initial=Fmi2Initial.calculated,
                    description="internal: memory layout for the fast path of the FMU's "
                                "binary (addresses valid for this instance only)",
                    getter=self._gateway, setter=self._refuse_layout)
        self._register(hs, GATEWAY_VARIABLE, False, False)
        self._ridx_list.append(-1)
        self.error_message: str | None = None
        self.initialised = False
        # FMI 2.0 co-simulation state machine, and the time of the next communication point
        self._fmi_state = "instantiated"
        self._time = 0.0
        self._stale = True
        self._params_dirty = True

    @property
    def _time(self) -> float:
        """The time of the next communication point, in the native block (the C binary
        advances it when it runs a step)."""
        return float(self.native.block[TIME])

    @_time.setter
    def _time(self, value: float) -> None:
        self.native.block[TIME] = value

    @property
    def _params_dirty(self) -> bool:
        return self.__params_dirty

    @_params_dirty.setter
    def _params_dirty(self, value: bool) -> None:
        self.__params_dirty = bool(value)
        if value:
            self._native_off()

    def _native_off(self) -> None:
        """Withdraw the native program: the next step runs in Python."""
        self._flags[FLAG_NATIVE] = 0
        self.native.clear()

    def _native_publish(self, h: float) -> None:
        """Publish the native program for steps of ``h``, if the slave has one now."""
        self._native_off()
        # without the project's binary (pythonfmu's, or in-process) nobody runs a program
        if (self.native_words and self.native_step and self._native_reader
                and self.error_message is None):
            self.native.begin(h)
            if not self.native_program(h):
                self.native.clear()
            elif not self._out_set <= self.native.stores():
                # the binary takes the outputs as fresh after a program: all or nothing
                self.native.clear()
                self.log("native step program withdrawn: it does not store every output; "
                         "every step runs in Python", Fmi2Status.warning)
            else:
                self.native.commit()
                self._flags[FLAG_NATIVE] = 1

    @property
    def _stale(self) -> bool:
        return bool(self._flags[FLAG_STALE])

    @_stale.setter
    def _stale(self, value: bool) -> None:
        self._flags[FLAG_STALE] = 1 if value else 0

    def _gateway(self) -> str:
        """Addresses for the FMU's binary: values, VR->index, fast-input mask, VR count,
        flags, the element sizes, then the value count, the native block and the code
        array with their sizes.

        The binary then serves fmi2SetReal of finite Real inputs and
        fmi2GetReal of fresh values from this memory without entering Python, and
        runs a published native step program; anything else (a non-finite value,
        a parameter, stale outputs, a step the program does not cover) comes here.
        """
        nb = self.native
        self._native_reader = True
        return (f"AVISGW{GATEWAY_LAYOUT_VERSION} {self.real.ctypes.data:#x} "
                f"{self._ridx.ctypes.data:#x} {self._fast_in.ctypes.data:#x} "
                f"{self._ridx.size} {self._flags.ctypes.data:#x} "
                f"{self.real.itemsize} {self._ridx.itemsize} {self._fast_in.itemsize} "
                f"{self._flags.size} {self.real.size} {nb.block.ctypes.data:#x} "
                f"{nb.block.size} {nb.code.ctypes.data:#x} {nb.code.size}")

    def _refuse_layout(self, value) -> None:
        self.refuse(f"setString: {GATEWAY_VARIABLE} is internal to this FMU and cannot be "
                    "set")

    def name_of_real(self, i) -> str:
        return self._names[self._vr_of_real[i]]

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

        The error counter ``flags[1]`` tells the binary that the current call
        failed, whatever the host's logging settings. The outputs stay stale from now
        on, so every fmi2GetReal comes to Python, which refuses non-finite values.

        Parameters
        ----------
        message : str
            What failed, naming the variable, the value and what was expected.
        """
        self.error_message = message
        self._native_off()
        self._stale = True
        self._flags[FLAG_ERRORS] += 1
        self.log(message, Fmi2Status.error)

    def check_other(self, name, value) -> str | None:
        """Validate a non-Real parameter; return an error message or ``None``."""
        return None

    # --- FMI 2.0 call sequence ---------------------------------------------------------
    _STATE_WORDS = {"instantiated": "instantiated", "initialization": "in initialization mode",
                    "step": "stepping", "terminated": "terminated"}

    def _illegal(self, call: str, allowed: str) -> bool:
        """Refuse ``call`` if the state is not ``allowed``; True when refused."""
        if self._fmi_state == allowed:
            return False
        self.refuse(f"{call}: illegal call sequence: the instance is "
                    f"{self._STATE_WORDS[self._fmi_state]}, {call} is allowed only when "
                    f"{self._STATE_WORDS[allowed]}")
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
        self._native_off()            # doStep and setReal now go to Python, which refuse them
        self._fast_in[:] = 0

    def _refresh(self, context) -> None:
        """Apply changed parameters, compute the outputs and check that they are finite.

        ``context`` starts the message: the call, or ``(t, h)`` for a step (formatted only
        when something fails). Callers run it under ``np.errstate``.
        """
        if self._params_dirty:
            self._params_dirty = False
            msg = self.apply_parameters()
            if msg is not None:
                self.fail(msg)
        if self.error_message is None:
            self.update_outputs()
            out = self.real[self._out_slice]
            # a finite sum proves every output finite; only then is the exact test skipped
            if not math.isfinite(out.sum()) and not np.isfinite(out).all():
                k = int(np.argmax(~np.isfinite(out)))
                name = self.name_of_real(self._out_slice.start + k)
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
        if self._params_dirty or (self._stale and self.outputs_before_step):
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
        if self.native_words:
            self._native_publish(step_size)
        return True

    def _native_step_failed(self, current_time, step_size) -> None:
        """Called by the FMU's binary after a native step from ``current_time`` stored
        outputs that are not finite: fail as the Python step fails, with its message
        (the outputs computed again from the state the program left, bit for bit the
        ones it stored)."""
        with np.errstate(all="ignore"):
            self._native_off()
            self._refresh((current_time, step_size))
        if self.error_message is None:     # cannot happen: the two paths agree bit for bit
            self.fail(f"{self.step_context(current_time, step_size)}: the native step "
                      "stored outputs that are not finite")

    # --- hooks ----------------------------------------------------------------------
    #: Whether :meth:`step` needs the outputs of the current point (a controller's
    #: saturation state); the plant and the source do not, and skip the work.
    outputs_before_step = True

    def apply_parameters(self) -> str | None:
        """Rebuild whatever depends on parameters; return an error message or None."""
        return None

    def native_program(self, h: float) -> bool:
        """Build the native program for steps of ``h`` into :attr:`native`, between its
        ``begin`` and ``commit`` (called here); return False when the next step needs
        Python (a feature the program does not cover is on)."""
        return False

    def experiment(self, start_time: float) -> None:
        """The experiment's start time, from fmi2SetupExperiment."""

    def update_outputs(self) -> None:
        raise NotImplementedError

    def step(self, t, h) -> str | None:
        raise NotImplementedError

    def internal_state(self) -> dict:
        return {}

    def set_internal_state(self, state: dict) -> None:
        pass
