"""FMI plumbing shared by the pythonfmu slaves: array-backed variables, units, structure, errors.

Nothing here knows the physics; the slaves in ``fmu_src/`` combine this with
the numerical core (model, discretisation, control law, ground signals).
"""

from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path
from xml.etree.ElementTree import Element, ParseError, SubElement
from xml.etree.ElementTree import parse as parse_xml

import numpy as np
from pythonfmu import (
    Boolean,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

from .native import TIME, NativeBlock
from .state import StateFormatError, check_like, decode_state, encode_state

__all__ = ["ArraySlave", "UNIT_DEFINITIONS", "BAKED_FILE", "unit_ratio", "GATEWAY_VARIABLE",
           "GATEWAY_LAYOUT_VERSION", "FLAG_STALE", "FLAG_ERRORS", "FLAG_NATIVE",
           "FLAG_NATIVE_STEPS", "FAST_INPUT", "FAST_STALES", "TIME_RTOL"]

#: A communication point within this of the instance's time (relative to the time or the
#: step, whichever is larger) is the same point: hosts accumulate times in floating point.
TIME_RTOL = 1e-9

#: Name of the String variable (value reference 0) through which the gateway finds
#: the slave's value array.
GATEWAY_VARIABLE = "_gateway_layout"
#: Version of the layout string the C binary reads; it checks the version and the
#: element sizes, and turns its fast path off on a mismatch.
GATEWAY_LAYOUT_VERSION = 2
#: Slots of the flag array shared with the C binary (the same names there): outputs stale,
#: refusals so far, a native step program published (cosim.fmu.native), native steps run.
FLAG_STALE, FLAG_ERRORS, FLAG_NATIVE, FLAG_NATIVE_STEPS = 0, 1, 2, 3
#: Bits of the gateway's fast-input mask: the C binary may set the value itself; setting
#: it makes the outputs stale (an output depends on it).
FAST_INPUT, FAST_STALES = 1, 2

#: Name of the baked-parameter file in an FMU's resources folder.
BAKED_FILE = "baked.json"

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 UnitDefinitions).
UNIT_DEFINITIONS = {
    "m": {"m": 1}, "rad": {"rad": 1}, "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
    "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2}, "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1}, "s": {"s": 1}, "Hz": {"s": -1}, "1": {},
    "m.s": {"m": 1, "s": 1}, "rad.s": {"rad": 1, "s": 1},
    "N.s": {"kg": 1, "m": 1, "s": -1}, "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
    "N/(m.s)": {"kg": 1, "s": -3},
}



def _parse_unit(name: str) -> dict:
    return dict(UNIT_DEFINITIONS[name]) if name in UNIT_DEFINITIONS else _derived[name]


_derived: dict[str, dict] = {"N.m": {"kg": 1, "m": 2, "s": -2}}


def unit_ratio(num: str, den: str) -> str:
    """Name of the unit ``num / den`` (e.g. ``"N/m"``), registered for UnitDefinitions.

    Parameters
    ----------
    num, den : str
        Units of the numerator and the denominator (``N``, ``m.s``, ...).
    """
    if den == "1":
        return num
    name = f"{num}/{den}" if "/" not in den and "." not in den else f"{num}/({den})"
    if name not in UNIT_DEFINITIONS and name not in _derived:
        a, b = _parse_unit(num), _parse_unit(den)
        exps = {k: a.get(k, 0) - b.get(k, 0) for k in set(a) | set(b)}
        _derived[name] = {k: v for k, v in exps.items() if v}
    return name


_C = Fmi2Causality
_V = Fmi2Variability


class ArraySlave(Fmi2Slave):
    """A pythonfmu slave whose Real variables live in one numpy array.

    Subclasses declare variables with :meth:`add_real` & co. in ``__init__``
    and call :meth:`finalize`; they implement :meth:`update_outputs`,
    :meth:`step` and, for FMU state, :meth:`internal_state` /
    :meth:`set_internal_state`.

    Errors. pythonfmu turns a Python exception into ``fmi2Fatal`` and drops
    the instance, so bad input is never raised: :meth:`fail` logs it at
    ``fmi2Error`` and refuses the value, and every later ``doStep`` returns
    ``False`` with the message. The status gateway that ``build_fmus.py``
    compiles into the FMU turns a call that logged an error into
    ``fmi2Error``.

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
        # flags[0]: outputs stale. Shared with the gateway's C fast path (see _gateway).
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
        # value reference 0: the gateway's handshake (memory layout of the values)
        hs = String(GATEWAY_VARIABLE, causality=_C.local, variability=_V.fixed,
                    initial=Fmi2Initial.calculated,
                    description="internal: memory layout for the FMI status gateway's fast "
                                "path (addresses valid for this instance only)",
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

    # --- declaration ----------------------------------------------------------------
    def _register(self, var, name, settable_init, settable_run, unit=None, depends=None):
        self.register_variable(var, nested=False)
        vr = var.value_reference
        self._names.append(name)
        self._settable_init.append(settable_init)
        self._settable_run.append(settable_run)
        if unit is not None:
            self._units[vr] = unit
        if depends is not None:
            self._depends[vr] = list(depends)
        return vr

    def add_real(self, name, start, causality, unit, description, variability=None,
                 lower=None, lower_open=False, depends=None) -> int:
        """Declare a Real; return its index in the value array ``self.real``."""
        i = len(self._real_list)
        self._real_list.append(float(start))
        param = causality == _C.parameter
        if variability is None:
            variability = _V.continuous if causality in (_C.input, _C.output) else _V.fixed
        initial = Fmi2Initial.exact if causality == _C.parameter else None
        var = Real(name, causality=causality, variability=variability, initial=initial,
                   description=description,
                   getter=lambda: float(self.real[i]), setter=lambda v: None)
        settable_init = causality in (_C.input, _C.parameter)
        settable_run = causality == _C.input or variability == _V.tunable
        vr = self._register(var, name, settable_init, settable_run, unit, depends)
        self._ridx_list.extend([-1] * (vr + 1 - len(self._ridx_list)))
        self._ridx_list[vr] = i
        self._lower.append(-np.inf if lower is None else float(lower))
        self._lower_open.append(bool(lower_open))
        self._param.append(param)
        return i

    def add_other(self, kind, name, attr, causality, description, variability=_V.fixed):
        """Declare an Integer, Boolean or String parameter stored in ``self.<attr>``."""
        cls = {"integer": Integer, "boolean": Boolean, "string": String}[kind]
        var = cls(name, causality=causality, variability=variability,
                  initial=Fmi2Initial.exact, description=description,
                  getter=lambda: getattr(self, attr),
                  setter=lambda v: self._set_other(name, attr, kind, v))
        vr = self._register(var, name, True, variability == _V.tunable)
        self._other_attrs[name] = attr
        self._ridx_list.extend([-1] * (vr + 1 - len(self._ridx_list)))
        return vr

    def finalize(self):
        """Freeze the declarations into arrays (call at the end of ``__init__``)."""
        if self.native_words:
            self.add_other("boolean", "native_step", "native_step", _C.parameter,
                           "run purely linear steps in the FMU's C binary, without "
                           "Python (false: every step in Python, for debugging; the "
                           "results are the same, bit for bit)")
            var = Integer("native_steps", causality=_C.local, variability=_V.discrete,
                          initial=Fmi2Initial.calculated,
                          description="diagnostics: number of steps the C binary ran "
                                      "natively so far",
                          getter=lambda: int(self._flags[FLAG_NATIVE_STEPS]),
                          setter=lambda v: self.refuse("setInteger: native_steps is a "
                                                       "diagnostic of this FMU and cannot "
                                                       "be set"))
            self._register(var, "native_steps", False, False)
            self._ridx_list.extend([-1] * (var.value_reference + 1 - len(self._ridx_list)))
        self.real = np.array(self._real_list, dtype=float)
        self._ridx = np.array(self._ridx_list, dtype=np.int64)
        self._vr_of_real = np.flatnonzero(self._ridx >= 0)
        n = len(self._names)
        self._sett_init = np.array(self._settable_init, bool)[:n]
        self._sett_run = np.array(self._settable_run, bool)[:n]
        self._lo = np.array(self._lower)
        self._lo_open = np.array(self._lower_open, bool)
        self._is_param = np.array(self._param, bool)
        self._fast_in = np.zeros(len(self._names), dtype=np.uint8)
        # inputs that an output depends on (direct feedthrough): setting one makes the
        # outputs stale; any other input leaves them as they are (they come from the state)
        fed = {name for deps in self._depends.values() for name in deps}
        for v in self.vars.values():
            i = self._ridx[v.value_reference]
            # the gateway checks finiteness only: inputs with a lower bound stay in Python
            if v.causality == _C.input and i >= 0 and not np.isfinite(self._lo[i]):
                self._fast_in[v.value_reference] = FAST_INPUT | (
                    FAST_STALES if v.name in fed else 0)
        self._fast_in_all = self._fast_in.copy()
        outs = [self._ridx[v.value_reference] for v in self.vars.values()
                if v.causality == _C.output and self._ridx[v.value_reference] >= 0]
        self._out_slice = slice(min(outs), max(outs) + 1) if outs else slice(0, 0)
        self._out_set = set(range(self._out_slice.start, self._out_slice.stop))
        self._apply_baked_start()

    def _apply_baked_start(self) -> None:
        """Apply the start values baked into ``resources/baked.json`` under ``"start"``
        (an SSP export's copy of this FMU carries its scenario's there, for importers that
        ignore parameter bindings), with the checks of the host's set calls."""
        start = self.load_baked().get("start") or {}
        if not isinstance(start, dict):
            return self.fail(f"baked start values in resources are invalid: expected an "
                             f"object of name: value, got {type(start).__name__}")
        for name, value in start.items():
            vr = self._names.index(name) if name in self._names else -1
            if vr < 0 or name == GATEWAY_VARIABLE or not self._sett_init[vr]:
                return self.fail(f"baked start value {name!r} is not a settable variable "
                                 "of this FMU")
            if name in self._other_attrs:
                kind = type(self.vars[vr]).__name__
                want = {"Integer": int, "Boolean": bool, "String": str}[kind]
                if type(value) is not want:
                    return self.fail(f"baked start value {name} = {value!r} is not "
                                     f"{kind}")
                self._set_other(name, self._other_attrs[name], kind.lower(), value)
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                return self.fail(f"baked start value {name} = {value!r} is not a number")
            else:
                self.set_real([vr], [float(value)])
            if self.error_message is not None:
                return None
        return None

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
        """Addresses for the gateway: values, VR->index, fast-input mask, VR count, flags,
        the element sizes, then the value count, the native block and the code array
        with their sizes.

        The gateway then serves fmi2SetReal of finite Real inputs and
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

    # --- baked values ---------------------------------------------------------------
    def load_baked(self) -> dict:
        """Values baked by ``build_fmus.py`` into ``resources/baked.json`` (``{}`` if none);
        read once per instance."""
        baked = getattr(self, "_baked", None)
        if baked is None:
            path = None if self.resources is None else Path(self.resources) / BAKED_FILE
            baked = json.loads(path.read_text()) if path is not None and path.exists() else {}
            self._baked = baked
        return baked

    # --- errors ---------------------------------------------------------------------
    def refuse(self, message: str) -> None:
        """Log ``message`` at fmi2Error for the current call only: the call fails (the
        gateway reads the error counter), the instance goes on as before."""
        self._flags[FLAG_ERRORS] += 1
        self.log(message, Fmi2Status.error)

    def fail(self, message: str) -> None:
        """Log ``message`` at fmi2Error and put the instance in the error state.

        The error counter ``flags[1]`` tells the gateway that the current call
        failed, whatever the host's logging settings.
        """
        self.error_message = message
        self._native_off()
        self._flags[FLAG_ERRORS] += 1
        self.log(message, Fmi2Status.error)

    # --- FMI callbacks --------------------------------------------------------------
    def _plan(self, vrs):
        """Per value-reference tuple: indices and checks, computed once (hot path)."""
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            v = np.asarray(vrs, dtype=np.int64)
            if v.size and (v.min() < 0 or v.max() >= self._ridx.size):
                plan = (v, None, False)             # unknown value references
                self._plans[key] = plan
                return plan
            idx = self._ridx[v]
            real = bool(idx.min(initial=0) >= 0)
            if real and idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
                idx = slice(int(idx[0]), int(idx[0]) + idx.size)   # contiguous: no gather
            plan = (v, idx, real)
            if real:
                lo = self._lo[idx]
                ok_init, ok_run = self._sett_init[v], self._sett_run[v]
                plan += (ok_init, ok_run, lo, self._lo_open[idx],
                         bool(np.isfinite(lo).any()), bool(self._is_param[idx].any()),
                         bool(ok_init.all()), bool(ok_run.all()))
            self._plans[key] = plan
        return plan

    def get_real(self, vrs):
        if self._stale:
            self._refresh()
        plan = self._plan(vrs)
        if not plan[2]:
            self.fail(f"getReal: value references {list(vrs)} include one that is not a "
                      "Real variable of this FMU")
            return [0.0] * len(vrs)
        return self.real[plan[1]].tolist()

    def set_real(self, vrs, values):
        if self._fmi_state == "terminated":
            return self.refuse("setReal: illegal call sequence: the instance is terminated")
        plan = self._plan(vrs)
        if not plan[2]:
            return self.fail(f"setReal: value references {list(vrs)} include a "
                             "non-Real variable")
        v, idx, _, ok_init, ok_run, lo, lo_open, has_lo, is_param, all_init, all_run = plan
        if not (all_run if self.initialised else all_init):
            allowed = ok_run if self.initialised else ok_init
            name = self._names[v[~allowed][0]]
            return self.fail(f"setReal: variable {name!r} cannot be set "
                             f"{'after initialisation' if self.initialised else 'at all'}")
        # a finite sum means every value is finite (NaN and Inf both poison it); only
        # an overflowing sum of huge values takes the slow path, which then accepts them
        try:
            finite_sum = math.isfinite(math.fsum(values))
        except (OverflowError, ValueError):     # fsum raises on inf - inf and on overflow
            finite_sum = False
        if finite_sum and not has_lo:
            self.real[idx] = values
            self._stale = True
            if is_param:
                self._params_dirty = True
            return None
        vals = np.array(values, dtype=float)
        if not np.isfinite(vals).all():
            k = int(np.argmax(~np.isfinite(vals)))
            name, x = self._names[v[k]], float(vals[k])
            return self.fail(f"setReal: {name} = {x!r} is not finite; expected a finite number")
        if has_lo:
            below = np.where(lo_open, vals <= lo, vals < lo)
            if below.any():
                k = int(np.argmax(below))
                need = f"> {lo[k]:g}" if lo_open[k] else f">= {lo[k]:g}"
                name, x = self._names[v[k]], float(vals[k])
                return self.fail(f"setReal: {name} = {x!r} is out of range; expected {need}")
        self.real[idx] = vals
        self._stale = True
        if is_param:
            self._params_dirty = True

    def _set_other(self, name, attr, kind, value):
        if self.initialised and not self._sett_run[self._names.index(name)]:
            return self.fail(f"set: variable {name!r} cannot be set after initialisation")
        msg = self.check_other(name, value)
        if msg is not None:
            return self.fail(msg)
        setattr(self, attr, value)
        self._stale = True
        self._params_dirty = True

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
        self._refresh()

    def terminate(self):
        if self._illegal("fmi2Terminate", "step"):
            return
        self._fmi_state = "terminated"
        self._native_off()            # doStep and setReal now go to Python, which refuse them
        self._fast_in[:] = 0

    def _refresh(self):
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
                self.fail(f"outputs are not finite ({name} = {float(out[k])!r}): the "
                          "computation diverged; check the closed loop's stability")
        self._stale = False

    def do_step(self, current_time, step_size):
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
        if self._params_dirty or (self._stale and self.outputs_before_step):
            self._refresh()
            if self.error_message is not None:
                return False
        msg = self.step(current_time, step_size)
        if msg is not None:
            self.fail(msg)
            return False
        self._time = current_time + step_size
        self._stale = True
        if self.eager_outputs:
            self._refresh()          # fresh for the next getReal, served by the gateway
        if self.native_words:
            self._native_publish(step_size)
        return True

    # --- hooks ----------------------------------------------------------------------
    #: Whether :meth:`step` needs the outputs of the current point (a controller's
    #: saturation state); the plant and the source do not, and skip the work.
    outputs_before_step = True
    #: Whether to compute the outputs at the end of doStep: for a slave without inputs
    #: (the source), whose outputs then need no Python call to be read.
    eager_outputs = False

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

    # --- FMU state: registered values and the internal numpy state -----------------
    @property
    def fmu_guid(self) -> str:
        """This FMU's GUID, from resources/guid.txt or modelDescription.xml ("" if neither)."""
        guid = getattr(self, "_fmu_guid", None)
        if guid is None:
            guid = ""
            if self.resources is not None:
                try:            # baked by the build; the XML where a host extracted it
                    guid = (Path(self.resources) / "guid.txt").read_text().strip()
                except OSError:
                    try:
                        md = parse_xml(Path(self.resources).parent / "modelDescription.xml")
                        guid = md.getroot().get("guid", "")
                    except (OSError, ParseError):
                        pass
            self._fmu_guid = guid
        return guid

    def _state_tree(self) -> dict:
        if self._params_dirty:
            self._refresh()          # the internal objects exist only once parameters apply
        others = {attr: getattr(self, attr) for attr in self._other_attrs.values()}
        internal = (None if self.error_message is not None
                    else copy.deepcopy(self.internal_state()))
        return {"real": self.real.copy(), "others": others, "internal": internal,
                "flags": [self.error_message, self.initialised],
                "clock": [self._fmi_state, float(self._time)]}

    def _get_fmu_state(self):
        return {"model": type(self).__name__, "guid": self.fmu_guid, "tree": self._state_tree()}

    def _set_fmu_state(self, state):
        own = type(self).__name__
        try:
            if not isinstance(state, dict):
                raise StateFormatError("not an FMU state")
            if "invalid" in state:
                raise StateFormatError(state["invalid"])
            if not self.fmu_guid:
                raise StateFormatError("this FMU's GUID cannot be read from its "
                                       "modelDescription.xml, so no state can be checked")
            if state.get("model") != own or state.get("guid") != self.fmu_guid:
                raise StateFormatError(
                    f"it is a state of {state.get('model')!r} (GUID {state.get('guid')!r}), "
                    f"not of {own!r} (GUID {self.fmu_guid!r})")
            tree = state["tree"]
            snapshot = self._state_tree()
            check_like(tree, snapshot)
            self._check_values(tree)
        except StateFormatError as exc:
            return self.refuse(f"setFMUstate: state refused: {exc}; the instance keeps its "
                               "own state")
        try:
            self._apply_tree(tree)
        except Exception as exc:  # noqa: BLE001 - a state that does not fit, whatever breaks
            self._apply_tree(snapshot)
            return self.refuse(f"setFMUstate: state refused: it does not fit this instance "
                               f"({type(exc).__name__}: {exc}); the instance keeps its own "
                               "state")

    def _check_values(self, tree) -> None:
        """What the structure check cannot see: the values a valid state can hold."""
        err = tree["flags"][0]
        if not (err is None or isinstance(err, str)) or not isinstance(tree["flags"][1], bool):
            raise StateFormatError("malformed flags")
        if tree["clock"][0] not in self._STATE_WORDS:
            raise StateFormatError(f"unknown FMI state {tree['clock'][0]!r}")
        if not math.isfinite(tree["clock"][1]):
            raise StateFormatError(f"time {tree['clock'][1]!r} is not finite")
        if not np.isfinite(tree["real"]).all():
            raise StateFormatError("a Real value is not finite")
        for name, attr in self._other_attrs.items():
            msg = self.check_other(name, tree["others"][attr])
            if msg is not None:
                raise StateFormatError(msg)

    def _apply_tree(self, tree) -> None:
        self._native_off()            # published again after the next step in Python
        self.real[:] = tree["real"]
        for attr, value in tree["others"].items():
            setattr(self, attr, value)      # valid when the state was taken
        self.error_message, self.initialised = tree["flags"]
        self._fmi_state, self._time = tree["clock"]
        self._fast_in[:] = 0 if self._fmi_state == "terminated" else self._fast_in_all
        self._params_dirty = False
        msg = self.apply_parameters()
        if msg is not None:
            raise StateFormatError(msg)
        if tree["internal"] is not None and self.error_message is None:
            self.set_internal_state(copy.deepcopy(tree["internal"]))
        self._stale = True

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if "invalid" in state:          # refused bytes serialise as they came: never raise
            return state.get("bytes", b"")
        return encode_state(state["model"], state["guid"], state["tree"])

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        # called on the class, without an instance: never raise (that would be fmi2Fatal);
        # bytes that do not decode are refused when the host sets the state
        try:
            model, guid, tree = decode_state(data)
        except StateFormatError as exc:
            return {"invalid": str(exc), "bytes": bytes(data)}
        except Exception as exc:  # noqa: BLE001 - any malformation of foreign bytes
            return {"invalid": f"corrupt FMU state ({type(exc).__name__})",
                    "bytes": bytes(data)}
        return {"model": model, "guid": guid, "tree": tree}

    # --- model description ----------------------------------------------------------
    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        cs = root.find("CoSimulation")
        units = sorted(set(self._units.values()))
        ud = Element("UnitDefinitions")
        for u in units:
            unit = SubElement(ud, "Unit", name=u)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in _parse_unit(u).items()})
        children = list(root)
        root.insert(children.index(cs) + 1, ud)
        index_of = {}
        for pos, sv in enumerate(root.find("ModelVariables"), start=1):
            index_of[sv.get("name")] = pos
            vr = int(sv.get("valueReference"))
            if vr in self._units:
                sv[0].set("unit", self._units[vr])
            if sv[0].tag == "Real" and sv[0].get("start") is not None:
                # pythonfmu writes 16 digits; 17 (repr) are needed to round-trip a double
                sv[0].set("start", repr(float(self.real[self._ridx[vr]])))
        ms = root.find("ModelStructure")
        for child in list(ms):
            ms.remove(child)
        outs = [v for v in self.vars.values() if v.causality == _C.output]
        if outs:
            o = SubElement(ms, "Outputs")
            iu = SubElement(ms, "InitialUnknowns")
            for v in outs:
                deps = " ".join(str(index_of[d]) for d in self._depends.get(v.value_reference, []))
                for parent in (o, iu):
                    SubElement(parent, "Unknown", index=str(index_of[v.name]),
                               dependencies=deps)
        return root
