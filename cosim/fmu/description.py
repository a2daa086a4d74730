"""The slaves' modelDescription.xml: units with UnitDefinitions, exact start values, structure."""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality

__all__ = ["UNIT_DEFINITIONS", "BASE_UNITS", "unit_ratio", "ModelDescription"]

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

_derived: dict[str, dict] = {"N.m": {"kg": 1, "m": 2, "s": -2}}
#: BaseUnit's exponents in FMI 2.0's order: a unit's attributes in this order, not a
#: set's, which changes with the process's hash seed (and the XML with it).
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _parse_unit(name: str) -> dict:
    exps = UNIT_DEFINITIONS[name] if name in UNIT_DEFINITIONS else _derived[name]
    return {k: exps[k] for k in BASE_UNITS if k in exps}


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
        exps = {k: a.get(k, 0) - b.get(k, 0) for k in BASE_UNITS}
        _derived[name] = {k: v for k, v in exps.items() if v}
    return name


class ModelDescription:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: pythonfmu's XML with a unit on every
    Real (and UnitDefinitions), start values that round-trip (17 digits) and a
    ModelStructure whose outputs list their declared dependencies (none, for these FMUs).
    """

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        cs = root.find("CoSimulation")
        units = sorted({v.unit for v in self.variables.records if v.unit is not None})
        ud = Element("UnitDefinitions")
        for u in units:
            unit = SubElement(ud, "Unit", name=u)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in _parse_unit(u).items()})
        children = list(root)
        root.insert(children.index(cs) + 1, ud)
        de = root.find("DefaultExperiment")
        if de is not None:      # repr: 17 digits, so a baked max_step is the step exactly
            for key, value in (("startTime", self.default_experiment.start_time),
                               ("stopTime", self.default_experiment.stop_time),
                               ("stepSize", self.default_experiment.step_size)):
                de.set(key, repr(float(value)))
        index_of = {}
        for pos, sv in enumerate(root.find("ModelVariables"), start=1):
            index_of[sv.get("name")] = pos
            var = self.variables.records[int(sv.get("valueReference"))]
            if var.unit is not None:
                sv[0].set("unit", var.unit)
            if sv[0].tag == "Real" and sv[0].get("start") is not None:
                # pythonfmu writes 16 digits; 17 (repr) are needed to round-trip a double
                sv[0].set("start", repr(float(self.real[var.index])))
        ms = root.find("ModelStructure")
        for child in list(ms):
            ms.remove(child)
        outs = [v for v in self.vars.values() if v.causality == Fmi2Causality.output]
        if outs:
            o = SubElement(ms, "Outputs")
            iu = SubElement(ms, "InitialUnknowns")
            for v in outs:
                deps = " ".join(str(index_of[d]) for d in
                                self.variables.records[v.value_reference].depends or ())
                for parent in (o, iu):
                    SubElement(parent, "Unknown", index=str(index_of[v.name]),
                               dependencies=deps)
        return root
