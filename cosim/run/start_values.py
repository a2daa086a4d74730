"""Start values named ``instance.variable``: parsing, checking against the FMUs, typing."""

from __future__ import annotations

import difflib
import math

from ..core.errors import ParameterError

__all__ = ["parse_assignments", "group_by_instance", "resolve_start_values", "coerce",
           "out_of_range"]

#: Variables no user sets: the gateway's private handshake.


def parse_assignments(items, option: str = "--set") -> dict[str, str]:
    """``["plant.m=300", ...]`` -> ``{"plant.m": "300", ...}`` (values stay text).

    The FMU's model description decides a value's type later
    (:func:`resolve_start_values`); here only the form ``INST.VAR=VALUE`` is checked.

    Parameters
    ----------
    items : iterable of str
        ``INSTANCE.VARIABLE=VALUE`` items.
    option : str
        The command-line option, for messages.
    """
    out: dict[str, str] = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        name, value = name.strip(), value.strip()
        inst, dot, var = name.partition(".")
        if not sep or not dot or not inst or not var or not value:
            hint = f"; did you mean controller.{name}?" if sep and not dot and name else ""
            raise ParameterError(f"{option} {item!r}: expected INSTANCE.VARIABLE=VALUE, for "
                                 f"example plant.m=300{hint}")
        out[name] = value
    return out


def group_by_instance(values: dict, instances) -> dict[str, dict]:
    """``{"plant.m": v}`` -> ``{"plant": {"m": v}, ...}``; an unknown instance is an error.

    Parameters
    ----------
    values : dict
        ``{"instance.variable": value}``.
    instances : iterable of str
        The instance names.
    """
    out = {i: {} for i in instances}
    bad = sorted({n.partition(".")[0] for n in values} - set(out))
    if bad:
        raise ParameterError(f"unknown instance(s) {bad} in start values; the instances are "
                             f"{list(out)}")
    for name, value in values.items():
        inst, _, var = name.partition(".")
        out[inst][var] = value
    return out


_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def coerce(var, value):
    """``value`` (a number, a bool or text) as the Python value of FMI variable ``var``.

    Raises :class:`ValueError` with what was expected.

    Parameters
    ----------
    var : fmpy ScalarVariable
        The variable (its ``type`` decides).
    value : object
        A number, a bool or text.
    """
    kind = var.type
    if kind == "Real":
        try:
            if isinstance(value, bool):
                raise ValueError
            out = float(value)
        except (TypeError, ValueError):
            raise ValueError("expected a real number") from None
        if math.isnan(out):
            raise ValueError("expected a real number, not nan")
        return out
    if kind in ("Integer", "Enumeration"):
        try:
            if isinstance(value, bool):
                raise ValueError
            f = float(value)
            if not f.is_integer():
                raise ValueError
        except (TypeError, ValueError, OverflowError):
            raise ValueError("expected an integer") from None
        return int(f)
    if kind == "Boolean":
        if isinstance(value, bool):
            return value
        if isinstance(value, (int, float)) and value in (0, 1):
            return bool(value)
        text = str(value).strip().lower()
        if text in _TRUE:
            return True
        if text in _FALSE:
            return False
        raise ValueError("expected true or false")
    return str(value)


def out_of_range(var, value) -> str | None:
    """Why ``value`` is outside the ``min``/``max`` that ``var``'s model description
    declares (``None``: inside, or nothing declared).

    Parameters
    ----------
    var : fmpy ScalarVariable
        The variable.
    value : int or float
        Its typed value.
    """
    if var.type not in ("Real", "Integer", "Enumeration") or isinstance(value, bool):
        return None
    for bound, bad in (("min", lambda b: value < b), ("max", lambda b: value > b)):
        text = getattr(var, bound, None)
        if text in (None, ""):
            continue
        try:
            limit = float(text)
        except (TypeError, ValueError):
            continue
        if bad(limit):
            rel = ">=" if bound == "min" else "<="
            return f"out of range; the FMU declares {bound} = {limit:g}, expected {rel} {limit:g}"
    return None


def resolve_start_values(spec, mds: dict) -> dict[str, dict]:
    """The start values of every instance of ``spec``, checked and typed.

    Every name must be a parameter or an input of its FMU (``mds``: model
    descriptions by instance name), every value must fit its type and the
    ``min``/``max`` the model description declares. All problems are reported at
    once, unknown names with their closest matches. (Ranges an FMU checks itself,
    such as the plant's ``m > 0``, are refused by the FMU at initialisation.)

    Parameters
    ----------
    spec : SystemSpec
        The system.
    mds : dict
        Model descriptions by instance name.
    """
    problems, out = [], {}
    for inst in spec.instances:
        by = {v.name: v for v in mds[inst.name].modelVariables}
        settable = [n for n, v in by.items() if v.causality in ("parameter", "input")]
        typed = {}
        for name, value in inst.start_values.items():
            full = f"{inst.name}.{name}"
            v = by.get(name)
            if v is None:
                near = difflib.get_close_matches(name, settable, n=3, cutoff=0.6)
                hint = (f" (did you mean {', '.join(f'{inst.name}.{m}' for m in near)}?)"
                        if near else "")
                problems.append(f"{full}: no such variable{hint}")
                continue
            if v.causality not in ("parameter", "input"):
                problems.append(f"{full} has causality {v.causality!r}; only parameters "
                                "and inputs take start values")
                continue
            try:
                typed[name] = coerce(v, value)
            except (TypeError, ValueError) as exc:
                problems.append(f"{full} = {value!r}: {exc}")
                continue
            why = out_of_range(v, typed[name])
            if why is not None:
                problems.append(f"{full} = {value!r}: {why}")
        out[inst.name] = typed
    if problems:
        raise ParameterError("start values refused: " + "; ".join(problems))
    return out
