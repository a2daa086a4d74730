"""Export a system to SSP 1.0 (SystemStructure.ssd with the FMUs under resources/)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

from ..core.errors import ParameterError
from .fmi import extracted
from .system import SystemSpec, connections

__all__ = ["export_ssp", "fmpy_parameter_set", "NS"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}


def _q(prefix, tag):
    return f"{prefix}:{tag}"


def _value_element(parent, prefix, vtype, value, unit=None):
    attrs = {}
    if vtype == "Real":
        attrs["value"] = repr(float(value))
        if unit:
            attrs["unit"] = unit
    elif vtype == "Integer":
        attrs["value"] = str(int(value))
    elif vtype == "Boolean":
        attrs["value"] = "true" if value else "false"
    else:
        attrs["value"] = str(value)
    SubElement(parent, _q(prefix, vtype), attrs)


def export_ssp(spec: SystemSpec, path, name: str = "avis") -> Path:
    """Write ``path`` (.ssp): the instances as components, their start values as inline
    parameter bindings, the connections of :func:`cosim.run.master.connections`, and a
    DefaultExperiment with the start and stop time. SSP 1.0 has no field for the
    step size, so it goes into the DefaultExperiment as the Open Simulation
    Platform's ``FixedStepAlgorithm`` annotation, which libcosim reads; other
    importers need it passed (fmpy's ``simulate_ssp(step_size=...)``).

    Parameters
    ----------
    spec : SystemSpec
        The system.
    path : str or Path
        The .ssp file to write.
    name : str
        The system's name in the SSD.
    """
    path = Path(path)
    mds = {i.name: extracted(i.fmu)[0] for i in spec.instances}
    conns = connections(spec, mds)
    root = Element("ssd:SystemStructureDescription",
                   {"xmlns:ssd": NS["ssd"], "xmlns:ssc": NS["ssc"], "xmlns:ssv": NS["ssv"],
                    "xmlns:osp": NS["osp"], "version": "1.0", "name": name})
    system = SubElement(root, "ssd:System", {"name": name})
    elements = SubElement(system, "ssd:Elements")
    sources = {}
    for inst in spec.instances:
        fmu = Path(inst.fmu)
        src = sources.setdefault(str(fmu.resolve()), f"resources/{fmu.name}")
        comp = SubElement(elements, "ssd:Component",
                          {"name": inst.name, "type": "application/x-fmu-sharedlibrary",
                           "source": src})
        md = mds[inst.name]
        cons = SubElement(comp, "ssd:Connectors")
        for v in md.modelVariables:
            if v.causality in ("input", "output") or v.name in inst.start_values:
                kind = v.causality if v.causality in ("input", "output") else "parameter"
                c = SubElement(cons, "ssd:Connector", {"name": v.name, "kind": kind})
                attrs = {"unit": v.unit} if (v.type == "Real" and v.unit) else {}
                SubElement(c, f"ssc:{v.type}", attrs)
        if inst.start_values:
            pb = SubElement(SubElement(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding")
            pv = SubElement(pb, "ssd:ParameterValues")
            ps = SubElement(pv, "ssv:ParameterSet", {"version": "1.0", "name": "start"})
            params = SubElement(ps, "ssv:Parameters")
            byname = {v.name: v for v in md.modelVariables}
            for pname, value in inst.start_values.items():
                p = SubElement(params, "ssv:Parameter", {"name": pname})
                _value_element(p, "ssv", byname[pname].type, value)
    cs = SubElement(system, "ssd:Connections")
    fan_in = {}
    for _, _, d, dv, _ in conns:
        fan_in[(d, dv)] = fan_in.get((d, dv), 0) + 1
    for s, sv, d, dv, gain in conns:
        if fan_in[(d, dv)] > 1:
            raise ParameterError(f"connection {d}.{dv} combines {fan_in[(d, dv)]} outputs; "
                                 "SSP 1.0 connections have one source each, so this system "
                                 "cannot be exported")
        c = SubElement(cs, "ssd:Connection", {"startElement": s, "startConnector": sv,
                                              "endElement": d, "endConnector": dv})
        if gain is not None and gain != 1.0:   # a scale: SSP's linear transformation
            SubElement(c, "ssc:LinearTransformation", {"factor": repr(float(gain))})
    de = SubElement(root, "ssd:DefaultExperiment",
                    {"startTime": repr(float(spec.start)), "stopTime": repr(float(spec.stop))})
    ann = SubElement(SubElement(de, "ssd:Annotations"), "ssc:Annotation",
                     {"type": "com.opensimulationplatform"})
    SubElement(SubElement(ann, "osp:Algorithm"), "osp:FixedStepAlgorithm",
               {"baseStepSize": repr(float(spec.step))})
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        for fmu, src in sources.items():
            z.write(fmu, src)
    return path


def fmpy_parameter_set(ssp_path):
    """The components' inline parameter bindings as one fmpy ParameterSet.

    ``fmpy.ssp.simulation.simulate_ssp`` applies only a ``parameter_set``
    argument with names ``component.variable``; String values are left out,
    as it cannot set them.

    Parameters
    ----------
    ssp_path : str or Path
        An .ssp file written by :func:`export_ssp`.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd

    ssd = read_ssd(str(ssp_path))
    out = ParameterSet(name="start")
    for comp in find_components(ssd.system):
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    if p.type == "String":
                        continue
                    value = {"Real": float, "Integer": int}.get(p.type, lambda x: x)(p.value)
                    if p.type == "Boolean":
                        value = 1.0 if p.value == "true" else 0.0
                    out.parameters.append(Parameter(name=f"{comp.name}.{p.name}", type=p.type,
                                                    value=value))
    return out
