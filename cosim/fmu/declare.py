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
from .abi import FLAG_NATIVE_STEPS
from .snapshot import short_repr
from .variables import Variable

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

    The records live in ``self.variables`` (:class:`~cosim.fmu.variables.VariableTable`).
    """

    # --- declaration ----------------------------------------------------------------
    def _declare(self, var, kind, index=-1, **record) -> Variable:
        self.register_variable(var, nested=False)
        return self.variables.add(Variable(var.name, var.value_reference, kind, index,
                                           var.causality, **record))

    def add_real(self, name, start, causality, unit, description, variability=None,
                 lower=None, lower_open=False, depends=None) -> int:
        """Declare a Real; return its index in the value array ``self.real``.

        Parameters
        ----------
        name, unit, description : str
            Its name, unit and description.
        start : float
            Its start value.
        causality : pythonfmu.Fmi2Causality
            Its causality.
        variability : pythonfmu.Fmi2Variability, optional
            Default: continuous for inputs and outputs, fixed for the others.
        lower : float, optional
            Its lower bound.
        lower_open : bool
            Whether the bound itself is excluded.
        depends : sequence of str, optional
            An output's dependencies (the inputs it depends on).
        """
        i = len(self.variables.starts)
        self.variables.starts.append(float(start))
        if variability is None:
            variability = _V.continuous if causality in (_C.input, _C.output) else _V.fixed
        initial = Fmi2Initial.exact if causality == _C.parameter else None
        var = Real(name, causality=causality, variability=variability, initial=initial,
                   description=description,
                   getter=lambda: float(self.real[i]), setter=lambda v: None)
        self._declare(var, "Real", i, unit=unit,
                      lower=-np.inf if lower is None else float(lower),
                      lower_open=bool(lower_open),
                      settable_init=causality in (_C.input, _C.parameter),
                      settable_run=causality == _C.input or variability == _V.tunable,
                      depends=None if depends is None else tuple(depends))
        return i

    def add_reals(self, names, starts, causality, units, descriptions, **options) -> list[int]:
        """Declare Reals with :meth:`add_real`; return their indices (consecutive).

        Parameters
        ----------
        names : sequence of str
            Their names.
        starts : float or sequence of float
            Their start values (one for all, or one each).
        causality : pythonfmu.Fmi2Causality
            Their causality.
        units, descriptions : str or sequence of str
            One for all, or one each.
        **options
            The other keywords of :meth:`add_real`.
        """
        n = len(names)
        each = [x if isinstance(x, (list, tuple, np.ndarray)) else [x] * n
                for x in (starts, units, descriptions)]
        return [self.add_real(name, start, causality, unit, text, **options)
                for name, start, unit, text in zip(names, *each, strict=True)]

    def add_other(self, kind, name, attr, causality, description, variability=_V.fixed,
                  start=None) -> int:
        """Declare an Integer, Boolean or String parameter stored in ``self.<attr>``;
        return its value reference.

        Parameters
        ----------
        kind : str
            ``"integer"``, ``"boolean"`` or ``"string"``.
        name, attr, description : str
            Its name, the attribute holding its value, its description.
        causality : pythonfmu.Fmi2Causality
            Its causality.
        variability : pythonfmu.Fmi2Variability
            Its variability (tunable: settable after initialisation).
        start : object, optional
            Its start value (default: the attribute's value).
        """
        if start is not None:
            setattr(self, attr, start)
        cls = {"integer": Integer, "boolean": Boolean, "string": String}[kind]
        var = cls(name, causality=causality, variability=variability,
                  initial=Fmi2Initial.exact, description=description,
                  getter=lambda: getattr(self, attr),
                  setter=lambda v: self._set_other(name, attr, v))
        return self._declare(var, cls.__name__, settable_init=True,
                             settable_run=variability == _V.tunable, attr=attr).vr

    def finalize(self):
        """Freeze the declarations into arrays (call at the end of ``__init__``)."""
        if self.native_regions:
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
            self._declare(var, "Integer")
        table = self.variables
        table.freeze()
        self.real = np.array(table.starts, dtype=float)
        self._fast_in = table.fast_in                 # read by the C binary, in place
        self._fast_in_all = table.fast_in.copy()
        self._ridx = table.index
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
            var = self.variables.by_name.get(name)
            if var is None or not var.settable_init:
                raise BakedValuesError(f"resources/{BAKED_FILE}: start value {name!r} is "
                                       "not a settable variable of this FMU")
            vr = var.vr
            if var.attr is not None:
                kind = var.kind
                if type(value) is not {"Integer": int, "Boolean": bool, "String": str}[kind]:
                    raise BakedValuesError(f"resources/{BAKED_FILE}: start value {name} = "
                                           f"{value!r} is not {kind}")
                self._set_other(name, var.attr, value)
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
        msg = self.variables_out_of_range(self.real)
        if msg is not None:
            raise BakedValuesError(f"resources/{BAKED_FILE}: {msg}")

    def variables_out_of_range(self, real) -> str | None:
        """``"name = value is out of range; expected ..."`` for the first Real of ``real``
        that is not finite or below its lower bound, else None.

        Parameters
        ----------
        real : numpy.ndarray
            Values of the value array.
        """
        t = self.variables
        lo, lo_open = t.lower, t.lower_open
        bad = ~np.isfinite(real) | np.where(lo_open, real <= lo, real < lo)
        if not bad.any():
            return None
        k = int(np.argmax(bad))
        need = ("a finite number" if not np.isfinite(real[k]) else
                f"> {lo[k]:g}" if lo_open[k] else f">= {lo[k]:g}")
        return f"{t.real_name(k)} = {float(real[k])!r} is out of range; expected {need}"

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
