"""The bench's controller interface: signals, mapping files, variants and harness connections."""

from __future__ import annotations

import difflib
import sys
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import CosimError
from ..core.ground import GROUND_NAMES
from ..core.parameters import (
    ACTUATORS,
    AXES,
    POSE_UNITS,
    RATE_UNITS,
    RATES,
    REFERENCES,
    SENSORS_D,
    SENSORS_S,
)

__all__ = ["BenchError", "Interface", "SIGNALS", "GENERALISED", "load_mapping",
           "resolve_interface", "harness_connections", "detect_variant", "close_to",
           "REQUIRED_IN", "REQUIRED_OUT", "OPTIONAL", "GROUPS"]

#: Generalised forces and torques of a controller in modal coordinates (``U``).
GENERALISED = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")
_GEN_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")

#: Every signal of the interface: name -> (direction seen from the controller, unit,
#: group, meaning).
SIGNALS: dict[str, tuple[str, str, str, str]] = {}
for _n in SENSORS_D:
    SIGNALS[_n] = ("input", "m", "sensors", f"displacement sensor {_n[2:]}: the top "
                   "plate's displacement along the sensor's axis at its point")
for _n in SENSORS_S:
    SIGNALS[_n] = ("input", "m/s", "sensors", f"velocity sensor {_n[2:]}: the top "
                   "plate's velocity along the sensor's axis at its point")
for _n, _u in zip(GROUND_NAMES, POSE_UNITS + RATE_UNITS, strict=True):
    SIGNALS[_n] = ("input", _u, "ground", "ground (bottom plate) pose or rate, from the "
                   "bottom-plate sensors; for feedforward")
for _n, _u, _a in zip(REFERENCES, POSE_UNITS, AXES, strict=True):
    SIGNALS[_n] = ("input", _u, "references", f"pose reference of {_a}")
for _n, _u, _a in zip(AXES + RATES, POSE_UNITS + RATE_UNITS, AXES + AXES, strict=True):
    SIGNALS[_n] = ("input", _u, "modal", f"top-plate {'pose' if _n in AXES else 'rate'} of "
                   f"{_a}, estimated from the sensors (R⁺ d, R⁺ s)")
for _n in ACTUATORS:
    SIGNALS[_n] = ("output", "N", "forces", f"force of actuator {_n[2:]} along its axis")
for _n, _u in zip(GENERALISED, _GEN_UNITS, strict=True):
    _kind = "force" if _u == "N" else "torque"
    SIGNALS[_n] = ("output", _u, "generalised", f"generalised {_kind} {_n}, mapped to the "
                   "actuators by Ba⁺")

REQUIRED_IN = {"sensors": SENSORS_D + SENSORS_S, "modal": AXES + RATES}
REQUIRED_OUT = {"sensors": ACTUATORS, "modal": GENERALISED}
OPTIONAL = GROUND_NAMES + REFERENCES
GROUPS = {"sensors": ("sensors", "forces", "ground", "references"),
          "modal": ("modal", "generalised", "ground", "references")}


class BenchError(CosimError, ValueError):
    """The controller FMU does not fit the interface (nothing was run); ``problems``
    lists each problem in full, the message may summarise them.

    Parameters
    ----------
    message : str
        What is wrong.
    problems : list of str, optional
        Every problem, one per item.
    """

    def __init__(self, message, problems=None):
        super().__init__(message)
        self.problems = list(problems or [])


def close_to(name: str, names) -> str:
    """`` (did you mean 'x'?)`` with the closest of ``names`` (difflib), or ''.

    Parameters
    ----------
    name : str
        The name that matched nothing.
    names : iterable of str
        The names it could have meant.
    """
    best = difflib.get_close_matches(name, list(names), n=1, cutoff=0.6)
    return f" (did you mean {best[0]!r}?)" if best else ""


@dataclass
class Interface:
    """How the bench connects a controller.

    ``variant`` is ``"sensors"`` (sixteen sensors in, eight actuator forces out) or
    ``"modal"`` (pose and rate in, six generalised forces out). ``inputs`` and
    ``outputs`` map our signal names to ``(controller variable, scale)``, where the
    controller's value is ``scale`` times ours. ``unused`` lists our optional signals
    the controller does not read; ``unconnected`` the controller's own Real inputs
    that the bench leaves at their start values.

    Parameters
    ----------
    variant : str
        ``sensors`` or ``modal``.
    inputs, outputs : dict
        Our signal -> (controller variable, scale).
    unused : list of str
        Our optional signals the controller does not read.
    unconnected : list of str
        The controller's Real inputs left at their start values.
    mapping_file : str, optional
        The mapping file used.
    """

    variant: str
    inputs: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    unused: list = field(default_factory=list)
    unconnected: list = field(default_factory=list)
    mapping_file: str | None = None

    def has(self, *signals) -> bool:
        return all(s in self.inputs or s in self.outputs for s in signals)

    def rows(self) -> list[tuple[str, str, float, str]]:
        """``(our signal, controller variable, scale, unit)`` of every connection."""
        out = []
        for table in (self.inputs, self.outputs):
            for ours, (theirs, scale) in table.items():
                out.append((ours, theirs, scale, SIGNALS[ours][1]))
        return out


def _toml(path):
    if sys.version_info >= (3, 11):
        import tomllib
    else:   # pragma: no cover
        import tomli as tomllib
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh), tomllib.TOMLDecodeError
    except OSError as exc:
        raise BenchError(f"--map {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BenchError(f"--map {str(path)!r} is not valid TOML: {exc}") from None


def load_mapping(path) -> dict[str, tuple[str, float]]:
    """Read a mapping file: ``[signals]`` with ``our_name = { name = "theirs", scale = k }``.

    ``scale`` (default 1) is the controller's units per ours: the controller reads
    ``scale * value`` and its output is divided by ``scale`` (1000 for a sensor in
    mm, -1 for one mounted reversed, 0.001 for a force in kN). ``name`` defaults to
    our name (a scale alone).

    Parameters
    ----------
    path : str or Path
        The TOML mapping file.
    """
    data, _ = _toml(path)
    unknown = sorted(set(data) - {"signals"})
    if unknown:
        raise BenchError(f"{path}: unknown table(s) {unknown}; expected [signals]")
    out, problems = {}, []
    for ours, spec in data.get("signals", {}).items():
        if ours not in SIGNALS:
            problems.append(f"{ours!r} is not a signal of the interface"
                            f"{close_to(ours, SIGNALS)}")
            continue
        if isinstance(spec, str):
            spec = {"name": spec}
        if not isinstance(spec, dict) or set(spec) - {"name", "scale"}:
            problems.append(f"{ours} = {spec!r}: expected {{ name = \"...\", scale = k }}")
            continue
        name, scale = spec.get("name", ours), spec.get("scale", 1.0)
        if not isinstance(name, str) or not name:
            problems.append(f"{ours}: name = {name!r} is not a variable name")
            continue
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or \
                not np.isfinite(scale) or scale == 0:
            problems.append(f"{ours}: scale = {scale!r}; expected a finite non-zero number")
            continue
        out[ours] = (name, float(scale))
    theirs = [n for n, _ in out.values()]
    dup = sorted({n for n in theirs if theirs.count(n) > 1})
    if dup:
        problems.append(f"controller variable(s) {dup} mapped to more than one signal")
    if problems:
        raise BenchError(f"{path}: " + "; ".join(problems) + " (the signals: `cosim bench "
                         "--print-interface`)", problems)
    return out


def resolve_interface(md, mapping: dict | None = None, variant: str = "auto",
                      mapping_file: str | None = None) -> Interface:
    """Match a controller's model description to the interface, after the mapping.

    Sensors (or, for ``modal``, pose and rate) and forces (or generalised forces) are
    required; ground signals and references are optional. Raises
    :class:`BenchError` with every problem at once.

    Parameters
    ----------
    md : fmpy ModelDescription
        The controller's model description.
    mapping : dict, optional
        Our signal -> (controller variable, scale).
    variant : str
        ``auto``, ``sensors`` or ``modal``.
    mapping_file : str, optional
        The file the mapping came from, for the report.
    """
    if variant not in ("auto", "sensors", "modal"):
        raise BenchError(f"interface variant {variant!r}; expected auto, sensors or modal")
    mapping = dict(mapping or {})
    by = {v.name: v for v in md.modelVariables}

    def where(ours):
        name, scale = mapping.get(ours, (ours, 1.0))
        return name, scale, by.get(name)

    def present(sig):
        return where(sig)[2] is not None

    if variant == "auto":
        variant = _detect(present)
    problems, inputs, outputs = [], {}, {}
    theirs = [v.name for v in md.modelVariables]
    for sig, (name, _) in mapping.items():
        if name not in by:
            problems.append(f"the mapping's {sig} = {name!r} is not a variable of the "
                            f"controller{close_to(name, theirs)}")
    wanted = [(s, "input", True) for s in REQUIRED_IN[variant]]
    wanted += [(s, "input", False) for s in OPTIONAL]
    wanted += [(s, "output", True) for s in REQUIRED_OUT[variant]]
    unused, missing = [], []
    for sig, causality, required in wanted:
        name, scale, v = where(sig)
        unit = SIGNALS[sig][1]
        label = sig if name == sig else f"{sig} (mapped to {name!r})"
        if v is None:
            if required:
                missing.append(sig)
                if sig not in mapping:        # a mapped one is named above
                    problems.append(f"missing {causality} {label} [{unit}]"
                                    f"{close_to(sig, theirs)}")
            elif sig not in mapping:          # a mapped name that matches nothing: above
                unused.append(sig)
            continue
        bad = False
        if v.causality != causality:
            problems.append(f"{name!r} has causality {v.causality!r}, expected {causality!r}")
            bad = True
        if v.type != "Real":
            problems.append(f"{name!r} is {v.type}, expected Real")
            bad = True
        # a mapping with a scale states the controller's unit; without one, it must match
        if sig not in mapping and v.unit not in (None, "", unit):
            problems.append(f"{name!r} has unit {v.unit!r}, expected {unit!r} (or map it "
                            "with a scale)")
            bad = True
        if not bad:
            (inputs if causality == "input" else outputs)[sig] = (name, scale)
    groups = GROUPS[variant]
    for sig in mapping:
        if SIGNALS[sig][2] not in groups:
            problems.append(f"the mapping names {sig}, which the {variant} interface does "
                            "not use")
    if problems:
        raise BenchError(_summary(problems, missing), problems)
    taken = {n for n, _ in inputs.values()}
    unconnected = sorted(v.name for v in md.modelVariables
                         if v.causality == "input" and v.type == "Real" and v.name not in taken)
    return Interface(variant, inputs, outputs, unused, unconnected, mapping_file)


def _detect(present) -> str:
    ins = "sensors" if all(present(s) for s in REQUIRED_IN["sensors"]) else \
        "modal" if all(present(s) for s in REQUIRED_IN["modal"]) else None
    outs = "sensors" if all(present(s) for s in REQUIRED_OUT["sensors"]) else \
        "modal" if all(present(s) for s in REQUIRED_OUT["modal"]) else None
    if ins is None or outs is None or ins != outs:
        return ins or outs or "sensors"     # report against the likelier one
    return ins


def detect_variant(md) -> str:
    """``sensors`` or ``modal``: the variant whose required signals the model description
    has by our names (``sensors`` when neither fits).

    Parameters
    ----------
    md : fmpy ModelDescription
        The controller's model description.
    """
    names = {v.name for v in md.modelVariables}
    return _detect(lambda s: s in names)


def _summary(problems: list[str], missing: list[str], most: int = 6) -> str:
    """The problems, short: at most ``most`` listed, the missing signals counted."""
    if len(problems) <= most:
        return "; ".join(problems)
    head = "; ".join(problems[:3])
    rest = len(problems) - 3
    return (f"{head}; and {rest} more ({len(missing)} required signals missing in all: "
            f"{', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''})")


def harness_connections(iface: Interface, model) -> dict:
    """``SystemSpec.connections`` that wire a controller instance named ``controller``
    to ``plant`` and ``ground`` through the interface (scales, and R⁺ / Ba⁺ for the
    modal variant); the controller's other inputs stay unconnected.

    Parameters
    ----------
    iface : Interface
        How the controller fits.
    model : AvisModel
        The plant's model, for ``R⁺`` and ``Ba⁺`` (modal variant).
    """
    conns: dict = {}
    if iface.variant == "sensors":
        for sig in SENSORS_D + SENSORS_S:
            name, k = iface.inputs[sig]
            conns[f"controller.{name}"] = {f"plant.{sig}": k}
        for sig in ACTUATORS:
            name, k = iface.outputs[sig]
            conns[f"plant.{sig}"] = {f"controller.{name}": 1.0 / k}
    else:
        Rp, Bp = np.asarray(model.R_pinv), np.asarray(model.Ba_pinv)
        for rows, sensors in ((AXES, SENSORS_D), (RATES, SENSORS_S)):
            for i, sig in enumerate(rows):
                name, k = iface.inputs[sig]
                conns[f"controller.{name}"] = {f"plant.{s}": k * float(Rp[i, j])
                                               for j, s in enumerate(sensors)
                                               if Rp[i, j] != 0.0}
        for a, act in enumerate(ACTUATORS):
            terms = {}
            for i, sig in enumerate(GENERALISED):
                name, k = iface.outputs[sig]
                if Bp[a, i] != 0.0:
                    terms[f"controller.{name}"] = float(Bp[a, i]) / k
            conns[f"plant.{act}"] = terms
    for sig in GROUND_NAMES:
        if sig in iface.inputs:
            name, k = iface.inputs[sig]
            conns[f"controller.{name}"] = {f"ground.{sig}": k}
    for name in iface.unconnected:
        conns[f"controller.{name}"] = None
    return conns
