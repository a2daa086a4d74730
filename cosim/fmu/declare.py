"""Declaring a slave's variables, and the values baked into its resources/baked.json."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Variability,
    Integer,
    Real,
    String,
)

from ..core.errors import CosimError
from ..core.parameters import CONTROLLER_STEP
from .layout import FAST_INPUT, FAST_STALES, FLAG_NATIVE_STEPS
from .snapshot import short_repr

__all__ = ["Declarations", "BakedValuesError", "BAKED_FILE", "DEFAULT_STOP_TIME",
           "MAX_DEFAULT_STEPS"]

#: Name of the baked-parameter file in an FMU's resources folder.
BAKED_FILE = "baked.json"
#: stopTime of the plant's and the source's DefaultExperiment [s]: the Fig. 4 run (ground
#: steps at 1 to 6 s). The controllers' is shorter (:data:`MAX_DEFAULT_STEPS` steps).
DEFAULT_STOP_TIME = 7.0
#: Steps of a controller's DefaultExperiment: fmpy's ``simulate_fmu`` doubles a stepSize
#: that gives more than 1000 steps, and a controller refuses a step above its max_step.
MAX_DEFAULT_STEPS = 1000


class BakedValuesError(CosimError, ValueError):
    """The FMU's ``resources/baked.json`` cannot be read, or holds a value out of range.

    Raised while the slave is constructed: ``fmi2Instantiate`` then returns NULL with
    this message (no instance exists).
    """


_C = Fmi2Causality
_V = Fmi2Variability


class Declarations:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: :meth:`add_real` and
    :meth:`add_other` in the subclass's ``__init__``, then :meth:`finalize`, which freezes
    them into the arrays the FMI calls (and the C binary) work on; and the baked values.
    """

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
            # the binary checks finiteness only: inputs with a lower bound stay in Python
            if v.causality == _C.input and i >= 0 and not np.isfinite(self._lo[i]):
                self._fast_in[v.value_reference] = FAST_INPUT | (
                    FAST_STALES if v.name in fed else 0)
        self._fast_in_all = self._fast_in.copy()
        outs = [self._ridx[v.value_reference] for v in self.vars.values()
                if v.causality == _C.output and self._ridx[v.value_reference] >= 0]
        self._out_slice = slice(min(outs), max(outs) + 1) if outs else slice(0, 0)
        self._out_set = set(range(self._out_slice.start, self._out_slice.stop))
        self._apply_baked_start()
        self._check_start_values()
        step = self.default_step()
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=self.default_stop_time(step), step_size=step)

    def _apply_baked_start(self) -> None:
        """Apply the start values baked into ``resources/baked.json`` under ``"start"``
        (an SSP export's copy of this FMU carries its scenario's there, for importers that
        ignore parameter bindings), with the checks of the host's set calls; a value they
        refuse fails construction with :class:`BakedValuesError`."""
        start = self.load_baked().get("start") or {}
        if not isinstance(start, dict):
            raise BakedValuesError(f"resources/{BAKED_FILE}: \"start\" holds a "
                                   f"{type(start).__name__}; expected an object of "
                                   "name: value")
        for name, value in start.items():
            vr = self._names.index(name) if name in self._names else -1
            if vr <= 0 or not self._sett_init[vr]:
                raise BakedValuesError(f"resources/{BAKED_FILE}: start value {name!r} is "
                                       "not a settable variable of this FMU")
            if name in self._other_attrs:
                kind = type(self.vars[vr]).__name__
                if type(value) is not {"Integer": int, "Boolean": bool, "String": str}[kind]:
                    raise BakedValuesError(f"resources/{BAKED_FILE}: start value {name} = "
                                           f"{value!r} is not {kind}")
                self._set_other(name, self._other_attrs[name], kind.lower(), value)
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                raise BakedValuesError(f"resources/{BAKED_FILE}: start value {name} = "
                                       f"{value!r} is not a number")
            else:
                self.set_real([vr], [float(value)])
            if self.error_message is not None:
                raise BakedValuesError(f"resources/{BAKED_FILE}: {self.error_message}")

    def _check_start_values(self) -> None:
        """Every Real's start value (the baked ones among them) is finite and within its
        lower bound, or construction fails with :class:`BakedValuesError`: a value that
        fmi2SetReal would refuse must not come in through ``baked.json`` either."""
        r, lo = self.real, self._lo
        bad = ~np.isfinite(r) | np.where(self._lo_open, r <= lo, r < lo)
        if bad.any():
            k = int(np.argmax(bad))
            need = ("a finite number" if not np.isfinite(r[k]) else
                    f"> {lo[k]:g}" if self._lo_open[k] else f">= {lo[k]:g}")
            raise BakedValuesError(f"resources/{BAKED_FILE}: {self.name_of_real(k)} = "
                                   f"{float(r[k])!r} is out of range; expected {need}")

    def default_step(self) -> float:
        """stepSize of the DefaultExperiment: the controller step [s]."""
        return CONTROLLER_STEP

    def default_stop_time(self, step: float) -> float:
        """stopTime of the DefaultExperiment [s]: :data:`DEFAULT_STOP_TIME`.

        Parameters
        ----------
        step : float
            Its stepSize [s].
        """
        return DEFAULT_STOP_TIME

    # --- baked values ---------------------------------------------------------------
    def load_baked(self) -> dict:
        """Values baked by ``build_fmus.py`` into ``resources/baked.json`` (``{}`` if none);
        :class:`BakedValuesError` if the file cannot be read or is not a JSON object. Read
        once per instance."""
        cached = getattr(self, "_baked", None)
        if cached is None:
            cached = self._baked = self._read_baked()
        return cached

    def _read_baked(self) -> dict:
        if self.resources is None:
            return {}
        path = Path(self.resources) / BAKED_FILE
        if not path.exists():
            return {}
        try:
            baked = json.loads(path.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise BakedValuesError(f"resources/{BAKED_FILE} is not valid JSON "
                                   f"({type(exc).__name__}: {short_repr(str(exc), 200)})"
                                   ) from None
        if not isinstance(baked, dict):
            raise BakedValuesError(f"resources/{BAKED_FILE} holds a "
                                   f"{type(baked).__name__}; expected a JSON object")
        return baked

    @contextlib.contextmanager
    def baked_errors(self):
        """Turn what a baked value raises while the subclass reads it (a parameter out of
        range, a matrix of the wrong size, a string for a number) into
        :class:`BakedValuesError` naming the file."""
        try:
            yield
        except BakedValuesError:
            raise
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise BakedValuesError(f"resources/{BAKED_FILE}: {exc}") from None
