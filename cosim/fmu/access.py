"""fmi2Get/Set of the slaves' variables: Reals from the value array, the others by attribute.

Every call checks its value references first: a reference that is not a variable of
this FMU, or one of another type, is refused with fmi2Error and one message naming the
call and the reference, and nothing is read or set; the instance goes on (pythonfmu's
own methods raise there, which the FMU's binary took for a bug in the slave).
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu import Boolean, Integer, Real, String

__all__ = ["ValueAccess"]


def _article(word: str) -> str:
    return "an" if word[0] in "AEIOU" else "a"


class ValueAccess:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: the FMI get and set calls."""

    def _wrong_reference(self, call: str, vrs, cls, done: str) -> str | None:
        """The refusal message for the first reference of ``vrs`` that is not a ``cls``
        variable of this FMU (``None`` if there is none)."""
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None or not isinstance(var, cls):
                want = cls.__name__
                what = ("not a variable of this FMU" if var is None else
                        f"the {type(var).__name__} variable {var.name!r}, not "
                        f"{_article(want)} {want}")
                return f"{call}: value reference {vr} is {what}; nothing was {done}"
        return None

    def _typed(self, call: str, vrs, cls, done: str):
        """The variables of ``vrs``, or None after refusing the call."""
        msg = self._wrong_reference(call, vrs, cls, done)
        if msg is not None:
            self.refuse(msg)
            return None
        return [self.vars[vr] for vr in vrs]

    # --- Integer, Boolean, String -------------------------------------------------------
    def get_integer(self, vrs):
        found = self._typed("fmi2GetInteger", vrs, Integer, "read")
        return [0] * len(vrs) if found is None else [int(v.getter()) for v in found]

    def get_boolean(self, vrs):
        found = self._typed("fmi2GetBoolean", vrs, Boolean, "read")
        return [False] * len(vrs) if found is None else [bool(v.getter()) for v in found]

    def get_string(self, vrs):
        found = self._typed("fmi2GetString", vrs, String, "read")
        return [""] * len(vrs) if found is None else [str(v.getter()) for v in found]

    def _set_typed(self, call: str, vrs, values, cls) -> None:
        found = self._typed(call, vrs, cls, "set")
        if found is None:
            return
        if len(values) != len(found):
            return self.refuse(f"{call}: {len(found)} value references but {len(values)} "
                               "values")
        for var, value in zip(found, values, strict=True):
            var.setter(value)

    def set_integer(self, vrs, values):
        self._set_typed("fmi2SetInteger", vrs, values, Integer)

    def set_boolean(self, vrs, values):
        self._set_typed("fmi2SetBoolean", vrs, values, Boolean)

    def set_string(self, vrs, values):
        self._set_typed("fmi2SetString", vrs, values, String)

    def _set_other(self, name, attr, value):
        if self.initialised and not self.variables.by_name[name].settable_run:
            return self.fail(f"set: variable {name!r} cannot be set after initialisation")
        msg = self.check_other(name, value)
        if msg is not None:
            return self.fail(msg)
        setattr(self, attr, value)
        self._stale = True
        self.invalidate_parameters()

    # --- Real: the value array ------------------------------------------------------------
    def get_real(self, vrs):
        if self._stale:
            with np.errstate(all="ignore"):
                self._refresh("fmi2GetReal")
        plan = self.variables.plan(vrs)
        if plan is None:
            self.refuse(self._wrong_reference("fmi2GetReal", vrs, Real, "read"))
            return [0.0] * len(vrs)
        values = self.real[plan.index]
        if self.error_message is not None and not np.isfinite(values).all():
            # the values of a failed step: never handed out as if they were good
            k = int(np.argmax(~np.isfinite(values)))
            self.refuse(f"fmi2GetReal: {self.variables.names[plan.vrs[k]]} = "
                        f"{float(values[k])!r} is "
                        f"not finite; this instance failed: {self.error_message}")
        return values.tolist()

    def set_real(self, vrs, values):
        if self._fmi_state == "terminated":
            return self.refuse("setReal: illegal call sequence: the instance is terminated")
        plan = self.variables.plan(vrs)
        if plan is None:
            return self.refuse(self._wrong_reference("fmi2SetReal", vrs, Real, "set"))
        v, idx, names = plan.vrs, plan.index, self.variables.names
        if len(values) != v.size:
            return self.refuse(f"fmi2SetReal: {v.size} value references but {len(values)} "
                               "values")
        if not (plan.all_run if self.initialised else plan.all_init):
            allowed = plan.settable_run if self.initialised else plan.settable_init
            name = names[v[~allowed][0]]
            return self.fail(f"setReal: variable {name!r} cannot be set "
                             f"{'after initialisation' if self.initialised else 'at all'}")
        # a finite sum means every value is finite (NaN and Inf both poison it); only
        # an overflowing sum of huge values takes the slow path, which then accepts them
        try:
            finite_sum = math.isfinite(math.fsum(values))
        except (OverflowError, ValueError):     # fsum raises on inf - inf and on overflow
            finite_sum = False
        if finite_sum and not plan.has_lower:
            self.real[idx] = values
            self._stale = True
            if plan.has_parameter:
                self.invalidate_parameters()
            return None
        vals = np.array(values, dtype=float)
        if not np.isfinite(vals).all():
            k = int(np.argmax(~np.isfinite(vals)))
            name, x = names[v[k]], float(vals[k])
            return self.fail(f"setReal: {name} = {x!r} is not finite; expected a finite number")
        if plan.has_lower:
            lo = plan.lower
            below = np.where(plan.lower_open, vals <= lo, vals < lo)
            if below.any():
                k = int(np.argmax(below))
                need = f"> {lo[k]:g}" if plan.lower_open[k] else f">= {lo[k]:g}"
                name, x = names[v[k]], float(vals[k])
                return self.fail(f"setReal: {name} = {x!r} is out of range; expected {need}")
        self.real[idx] = vals
        self._stale = True
        if plan.has_parameter:
            self.invalidate_parameters()
