"""A slave's variables: one record per variable, and the arrays the hot path reads, made from them.

Declaring a variable appends a :class:`Variable` to a :class:`VariableTable`; when the
slave is complete, :meth:`VariableTable.freeze` makes the arrays that the get and set
calls (and the C binary) index by value reference. A get or set of a tuple of value
references is planned once (:class:`RealPlan`) and reused.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pythonfmu import Fmi2Causality

from .abi import FAST_INPUT, FAST_STALES

__all__ = ["Variable", "RealPlan", "VariableTable"]


class Variable(NamedTuple):
    """One declared variable.

    Parameters
    ----------
    name : str
        Its FMI name.
    vr : int
        Its value reference.
    kind : str
        ``"Real"``, ``"Integer"``, ``"Boolean"`` or ``"String"``.
    index : int
        A Real's index in the value array; -1 for the others.
    causality : pythonfmu.Fmi2Causality
        Its causality.
    unit : str or None
        A Real's unit.
    lower : float
        A Real's lower bound (``-inf``: none).
    lower_open : bool
        Whether the bound itself is excluded.
    settable_init, settable_run : bool
        Whether the host may set it before initialisation ends, and after.
    attr : str or None
        The slave attribute holding a non-Real's value.
    depends : tuple of str or None
        An output's declared dependencies (the inputs it depends on).
    """

    name: str
    vr: int
    kind: str
    index: int
    causality: Fmi2Causality
    unit: str | None = None
    lower: float = -np.inf
    lower_open: bool = False
    settable_init: bool = False
    settable_run: bool = False
    attr: str | None = None
    depends: tuple | None = None

    @property
    def parameter(self) -> bool:
        """Whether it is a parameter (setting it changes what the slave computes)."""
        return self.causality == Fmi2Causality.parameter


class RealPlan(NamedTuple):
    """What a get or set of one tuple of Real value references needs, computed once.

    Parameters
    ----------
    vrs : numpy.ndarray
        The value references.
    index : slice or numpy.ndarray
        Their places in the value array (a slice when contiguous: no gather).
    settable_init, settable_run : numpy.ndarray of bool
        Per reference: settable before initialisation ends, and after.
    lower, lower_open : numpy.ndarray
        Per reference: the lower bound and whether it is open.
    has_lower : bool
        Any reference has a finite lower bound.
    has_parameter : bool
        Any reference is a parameter.
    all_init, all_run : bool
        Every reference is settable before initialisation ends, and after.
    """

    vrs: np.ndarray
    index: slice | np.ndarray
    settable_init: np.ndarray
    settable_run: np.ndarray
    lower: np.ndarray
    lower_open: np.ndarray
    has_lower: bool
    has_parameter: bool
    all_init: bool
    all_run: bool


class VariableTable:
    """The variables of one slave, in value-reference order, and their frozen arrays."""

    def __init__(self):
        self.records: list[Variable] = []
        self.by_name: dict[str, Variable] = {}
        self.starts: list[float] = []          # the Reals' start values, by index
        self._plans: dict[tuple, RealPlan | None] = {}

    def add(self, var: Variable) -> Variable:
        """Append ``var`` (its value reference must be the next one).

        Parameters
        ----------
        var : Variable
            The record.
        """
        if var.vr != len(self.records):
            raise ValueError(f"variable {var.name!r}: value reference {var.vr}, expected "
                             f"{len(self.records)}")
        self.records.append(var)
        self.by_name[var.name] = var
        return var

    def freeze(self) -> None:
        """Make the arrays of the hot path (call once, after the last :meth:`add`)."""
        recs = self.records
        self.names = [v.name for v in recs]
        self.index = np.array([v.index for v in recs], dtype=np.int64)   # per vr
        self.real_vrs = np.flatnonzero(self.index >= 0)                 # per Real index
        reals = [recs[vr] for vr in self.real_vrs]
        self.settable_init = np.array([v.settable_init for v in recs], bool)
        self.settable_run = np.array([v.settable_run for v in recs], bool)
        self.lower = np.array([v.lower for v in reals], float)
        self.lower_open = np.array([v.lower_open for v in reals], bool)
        self.is_parameter = np.array([v.parameter for v in reals], bool)
        self.others = {v.name: v for v in recs if v.attr is not None}
        outs = [v.index for v in reals if v.causality == Fmi2Causality.output]
        self.outputs = slice(min(outs), max(outs) + 1) if outs else slice(0, 0)
        # inputs that an output depends on (direct feedthrough): setting one makes the
        # outputs stale; any other input leaves them as they are (they come from the state)
        fed = {name for v in recs for name in (v.depends or ())}
        self.fast_in = np.zeros(len(recs), dtype=np.uint8)
        for v in reals:
            # the binary checks finiteness only: inputs with a lower bound stay in Python
            if v.causality == Fmi2Causality.input and not np.isfinite(v.lower):
                self.fast_in[v.vr] = FAST_INPUT | (FAST_STALES if v.name in fed else 0)

    def real_name(self, i: int) -> str:
        """The name of the Real at index ``i`` of the value array.

        Parameters
        ----------
        i : int
            An index into the value array.
        """
        return self.names[self.real_vrs[i]]

    def plan(self, vrs) -> RealPlan | None:
        """The plan of a get or set of ``vrs`` (cached); None when one of them is not a
        Real variable of this slave (not cached).

        Parameters
        ----------
        vrs : sequence of int
            Value references.
        """
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            v = np.asarray(vrs, dtype=np.int64)
            if v.size and (v.min() < 0 or v.max() >= self.index.size):
                return None                          # unknown value references
            idx = self.index[v]
            if idx.size and idx.min() < 0:
                return None                          # a variable of another type
            if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
                idx = slice(int(idx[0]), int(idx[0]) + idx.size)   # contiguous: no gather
            lo = self.lower[idx]
            ok_init, ok_run = self.settable_init[v], self.settable_run[v]
            plan = RealPlan(v, idx, ok_init, ok_run, lo, self.lower_open[idx],
                            bool(np.isfinite(lo).any()), bool(self.is_parameter[idx].any()),
                            bool(ok_init.all()), bool(ok_run.all()))
            self._plans[key] = plan
        return plan
