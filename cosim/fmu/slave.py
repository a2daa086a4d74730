"""The base of the pythonfmu slaves: array-backed variables, the call sequence, the C binary's link.

Nothing here knows the physics; the slaves in ``fmu_src/`` combine this with the
numerical core (model, discretisation, control law, ground signals). The rooms:
:mod:`~cosim.fmu.variables` (one record per variable), :mod:`~cosim.fmu.declare`
(declaring them, baked values), :mod:`~cosim.fmu.access` (get and set),
:mod:`~cosim.fmu.machine` (the FMI state machine, steps, errors),
:mod:`~cosim.fmu.link` (the arrays, flags and step program shared with the binary),
:mod:`~cosim.fmu.snapshot` (FMU state) and :mod:`~cosim.fmu.description` (the XML).
"""

from __future__ import annotations

import sys

from pythonfmu import Fmi2Slave

from .abi import (
    FAST_INPUT,
    FAST_STALES,
    FLAG_ERRORS,
    FLAG_NATIVE,
    FLAG_NATIVE_STEPS,
    FLAG_READER,
    FLAG_STALE,
    TIME_RTOL,
)
from .access import ValueAccess
from .declare import (
    BAKED_FILE,
    DEFAULT_STOP_TIME,
    MAX_DEFAULT_STEPS,
    BakedValuesError,
    Declarations,
)
from .description import UNIT_DEFINITIONS, ModelDescription, unit_ratio
from .link import NativeLink
from .machine import FmiMachine
from .snapshot import FmuSnapshot
from .variables import VariableTable

__all__ = ["ArraySlave", "UNIT_DEFINITIONS", "BAKED_FILE", "unit_ratio", "FLAG_STALE",
           "FLAG_ERRORS", "FLAG_NATIVE", "FLAG_NATIVE_STEPS", "FLAG_READER", "FAST_INPUT",
           "FAST_STALES", "TIME_RTOL", "BakedValuesError", "DEFAULT_STOP_TIME",
           "MAX_DEFAULT_STEPS"]


class ArraySlave(Declarations, ValueAccess, FmiMachine, NativeLink, FmuSnapshot,
                 ModelDescription, Fmi2Slave):
    """A pythonfmu slave whose Real variables live in one numpy array.

    Subclasses declare variables with :meth:`add_real`, :meth:`add_reals` and
    :meth:`add_other` in ``__init__`` and call :meth:`finalize`; they implement
    :meth:`update_outputs`, :meth:`step` and, for FMU state, :meth:`internal_state` /
    :meth:`set_internal_state`.

    Native steps. A subclass whose step can be purely linear sets
    :attr:`native_regions` to its core object's ``PROGRAM_REGIONS``, keeps the core's
    state in the region ``"state"`` of :attr:`native`, maps the program's value ranges
    in :attr:`native_values` and returns the core's program from :meth:`native_program`;
    after each step that Python ran, the program is published, and the C binary runs
    the following steps it accepts itself, until anything the program does not cover
    happens (a parameter set, a state restored, an error), which withdraws it.
    """

    def __init__(self, **kwargs):
        self._link_init()
        self.variables = VariableTable()
        super().__init__(**kwargs)
        if self.resources is not None:
            # pythonfmu puts the resources folder on sys.path for every instance: once is enough
            res = str(self.resources)
            while sys.path.count(res) > 1:
                sys.path.remove(res)
        self.native_step = bool(self.native_regions)
        self._machine_init()

    def check_other(self, name, value) -> str | None:
        """Validate a non-Real parameter; return an error message or ``None``.

        Parameters
        ----------
        name : str
            The variable.
        value : object
            The value to be set.
        """
        return None

    # --- hooks ----------------------------------------------------------------------
    #: Whether :meth:`step` needs the outputs of the current point (a controller's
    #: saturation state); the plant and the source do not, and skip the work.
    outputs_before_step = True

    def apply_parameters(self) -> str | None:
        """Rebuild whatever depends on parameters; return an error message or None."""
        return None

    def experiment(self, start_time: float) -> None:
        """The experiment's start time, from fmi2SetupExperiment.

        Parameters
        ----------
        start_time : float
            The start time [s].
        """

    def update_outputs(self) -> None:
        """Write the outputs of the current point into the value array."""
        raise NotImplementedError

    def step(self, t, h) -> str | None:
        """Advance from ``t`` by ``h``; return an error message or None.

        Parameters
        ----------
        t, h : float
            The communication point and the step size [s].
        """
        raise NotImplementedError

    def internal_state(self) -> dict:
        """The internal state to save in an FMU state."""
        return {}

    def set_internal_state(self, state: dict) -> None:
        """Restore an internal state of :meth:`internal_state`.

        Parameters
        ----------
        state : dict
            As :meth:`internal_state` returned it.
        """
