"""Export a system to SSP 1.0 that every importer runs as our master does: no helper needed."""

from __future__ import annotations

import io
import json
import math
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET
from xml.etree.ElementTree import Element, SubElement, tostring

from ..core.errors import ParameterError
from ..core.ground import GROUND_NAMES
from .fmi import extracted
from .system import SystemSpec, connections

__all__ = ["export_ssp", "fmpy_parameter_set", "SspExportError", "NS", "REFERENCE_SOURCE"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}

#: Name of the component that plays a system's input events (reference steps) in an SSP.
REFERENCE_SOURCE = "reference"
_BAKED = "resources/baked.json"
_SOURCE_ID = "GroundVibration"


class SspExportError(ParameterError):
    """The system holds something an SSP 1.0 file cannot carry to every importer."""


@dataclass
class _Component:
    name: str
    fmu: Path                                   # the FMU the copy is made from
    start: dict = field(default_factory=dict)   # start values it must carry
    source: str = ""                            # its path inside the SSP


def _q(prefix, tag):
    return f"{prefix}:{tag}"


def _typed(vtype: str, value):
    """``value`` as baked.json holds it for an FMU variable of ``vtype``."""
    return {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}.get(
        vtype, str)(value)


def _xml_value(vtype: str, value) -> str:
    v = _typed(vtype, value)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def _refuse_what_ssp_cannot_carry(spec: SystemSpec, conns) -> None:
    if spec.delays:
        raise SspExportError(f"the system delays inputs ({spec.delays}): SSP 1.0 has no "
                             "communication delay, so an importer would run it without; "
                             "export it without --delay")
    fan_in: dict = {}
    for c in conns:
        fan_in[(c.dst, c.dst_var)] = fan_in.get((c.dst, c.dst_var), 0) + 1
    for (d, dv), n in fan_in.items():
        if n > 1:
            raise SspExportError(f"connection {d}.{dv} combines {n} outputs; SSP 1.0 "
                                 "connections have one source each, so this system cannot "
                                 "be exported")
    for c in conns:
        if c.gain is not None and c.gain != 1.0:
            raise SspExportError(
                f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var} has gain {c.gain:g} "
                "(a mapping's scale): fmpy's simulate_ssp ignores SSP's linear "
                "transformations and would connect it unscaled; give the controller the "
                "interface's units, or run it with this project's master")


def _reference_component(spec: SystemSpec, mds: dict):
    """The input events as a ground-source component in steps mode: each event target
    (one step from 0, at most one per target) is fed by one pose output of the source."""
    if not spec.events:
        return None, []
    by_target: dict = {}
    for e in spec.events:
        by_target.setdefault(e.target, []).append(e)
    sources = [i for i in spec.instances if mds[i.name].coSimulation.modelIdentifier
               == _SOURCE_ID]
    if len(by_target) > 6 or not sources or any(len(v) > 1 for v in by_target.values()):
        raise SspExportError(
            "the system's input events cannot be played by a source in the SSP: it takes at "
            "most one step per input on at most six inputs, and a GroundVibration FMU in the "
            f"system; got {len(spec.events)} events on {sorted(by_target)}")
    start = {"mode": "steps", "rise_time": 0.0,
             **{f"step_amplitude[{i + 1}]": 0.0 for i in range(6)}}
    wires = []
    for i, (target, (e,)) in enumerate(sorted(by_target.items())):
        inst, _, var = target.partition(".")
        held = dict(next(s for s in spec.instances if s.name == inst).start_values).get(var, 0.0)
        if held != 0.0:
            raise SspExportError(f"event target {target} starts at {held!r}: the SSP's "
                                 "reference source steps from 0")
        start[f"step_time[{i + 1}]"] = float(e.time)
        start[f"step_amplitude[{i + 1}]"] = float(e.value)
        wires.append((GROUND_NAMES[i], inst, var))
    return _Component(REFERENCE_SOURCE, Path(sources[0].fmu), start), wires


def _copy_with_start(comp: _Component, md) -> bytes:
    """The FMU's bytes with ``comp.start`` as its start values: in the model description
    and, for the project's FMUs, in ``resources/baked.json``, which the slave applies when
    it is instantiated (importers that ignore parameter bindings run the same system)."""
    types = {v.name: v.type for v in md.modelVariables}
    out = io.BytesIO()
    with zipfile.ZipFile(comp.fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = _patched_description(data, comp.start, types)
            elif item.filename == _BAKED:
                baked = json.loads(data)
                baked["start"] = {k: _typed(types[k], v) for k, v in comp.start.items()}
                data = json.dumps(baked, indent=1).encode()
            z.writestr(item, data)
    return out.getvalue()


def _patched_description(xml: bytes, start: dict, types: dict) -> bytes:
    root = ET.fromstring(xml)
    for sv in root.iter("ScalarVariable"):
        name = sv.get("name")
        if name in start:
            for child in sv:
                if child.tag in ("Real", "Integer", "Boolean", "String", "Enumeration"):
                    child.set("start", _xml_value(types[name], start[name]))
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root)


def _values_after_init(fmu_path: Path, md, names) -> dict:
    """Instantiate and initialise the FMU with no set call, and read ``names`` back."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    unzip = extract(str(fmu_path))
    try:
        byname = {v.name: v for v in md.modelVariables}
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName="ssp_check",
                          modelIdentifier=md.coSimulation.modelIdentifier)
        slave.instantiate()
        try:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            got = {}
            for n in names:
                v = byname[n]
                vr = [v.valueReference]
                got[n] = (slave.getReal(vr)[0] if v.type == "Real" else
                          slave.getInteger(vr)[0] if v.type in ("Integer", "Enumeration") else
                          bool(slave.getBoolean(vr)[0]) if v.type == "Boolean" else
                          slave.getString(vr)[0].decode())
            slave.terminate()
        finally:
            slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return got


_CHECK_SCRIPT = """
import json, sys
from fmpy import read_model_description
from cosim.run.ssp import _values_after_init
path, names = sys.argv[1], json.loads(sys.argv[2])
print(json.dumps(_values_after_init(path, read_model_description(path), names)))
"""


def _check_carried(comp: _Component, data: bytes, md, own: bool) -> None:
    """Refuse the export unless the FMU copy reports every start value with no set call.

    A foreign FMU is tried in a process of its own: its binary's load and exit code
    must not touch the caller's process."""
    with tempfile.TemporaryDirectory(prefix="avis-ssp-") as tmp:
        path = Path(tmp) / comp.fmu.name
        path.write_bytes(data)
        try:
            if own:
                got = _values_after_init(path, md, list(comp.start))
            else:
                import subprocess
                import sys
                r = subprocess.run([sys.executable, "-c", _CHECK_SCRIPT, str(path),
                                    json.dumps(list(comp.start))], capture_output=True,
                                   text=True, timeout=300)
                if r.returncode != 0:
                    raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip()
                                       else f"exit code {r.returncode}")
                got = json.loads(r.stdout.strip().splitlines()[-1])
        except Exception as exc:   # noqa: BLE001 - any failure: the copy cannot be used
            raise SspExportError(f"component {comp.name!r}: the FMU copy with its start "
                                 f"values baked in does not initialise: {exc}") from exc
    types = {v.name: v.type for v in md.modelVariables}
    wrong = [(n, want, got[n]) for n, want in comp.start.items()
             if _typed(types[n], want) != got[n]]
    if wrong:
        n, want, have = wrong[0]
        raise SspExportError(
            f"component {comp.name!r} ({comp.fmu.name}) does not carry its start values: "
            f"{n} should start at {want!r} but the FMU starts it at {have!r} "
            f"({len(wrong)} such values). fmpy's simulate_ssp ignores SSP parameter "
            "bindings, so the SSP would run another system; bake these values into the FMU, "
            "or run the system with this project's master")


def _table_into_resources(comp: _Component) -> None:
    """A table file goes into the copy's resources, named relative to them."""
    table = comp.start.get("table_file")
    if table:
        comp.start["table_file"] = Path(table).name


def export_ssp(spec: SystemSpec, path, name: str = "avis") -> Path:
    """Write ``path`` (.ssp) that fmpy's ``simulate_ssp``, libcosim and ecos run as this
    project's master runs ``spec``, given only the file and the step.

    Every component is a copy of its FMU that starts at the instance's start values by
    itself (the model description's start attributes and, for this project's FMUs,
    ``resources/baked.json``), since fmpy's ``simulate_ssp`` applies no parameter
    bindings; each copy is instantiated once here to check that it does. The start values
    are written as inline parameter bindings too. Input events (the positioning
    scenario's reference steps) become a ground-source component in steps mode, named
    :data:`REFERENCE_SOURCE`, wired to their targets. A table file goes into the ground
    copy's resources. The step goes into the DefaultExperiment as the Open Simulation
    Platform's ``FixedStepAlgorithm`` annotation, which libcosim reads (SSP 1.0 has no
    field for it). What no SSP 1.0 file can carry to every importer (a delay, a scaled
    or combined connection, events a source cannot play, start values a foreign FMU does
    not take) raises :class:`SspExportError` and writes nothing.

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
    _refuse_what_ssp_cannot_carry(spec, conns)
    comps = [_Component(i.name, Path(i.fmu), dict(i.start_values)) for i in spec.instances]
    ref, wires = _reference_component(spec, mds)
    if ref is not None:
        comps.append(ref)
        mds[ref.name] = extracted(ref.fmu)[0]
    payload: dict[str, bytes | Path] = {}
    for comp in comps:
        known = {v.name for v in mds[comp.name].modelVariables}
        unknown = sorted(set(comp.start) - known)
        if unknown:
            raise SspExportError(f"component {comp.name!r}: start values for {unknown}, which "
                                 f"{comp.fmu.name} does not have")
        table = comp.start.get("table_file")
        _table_into_resources(comp)
        comp.source = f"resources/{comp.name}_{comp.fmu.name}" if comp.start else \
            f"resources/{comp.fmu.name}"
        if not comp.start:
            payload[comp.source] = comp.fmu
            continue
        with zipfile.ZipFile(comp.fmu) as z:
            own = _BAKED in z.namelist()
        data = _copy_with_start(comp, mds[comp.name])
        if table:
            data = _with_resource(data, Path(table))
        _check_carried(comp, data, mds[comp.name], own)
        payload[comp.source] = data

    root = Element("ssd:SystemStructureDescription",
                   {"xmlns:ssd": NS["ssd"], "xmlns:ssc": NS["ssc"], "xmlns:ssv": NS["ssv"],
                    "xmlns:osp": NS["osp"], "version": "1.0", "name": name})
    system = SubElement(root, "ssd:System", {"name": name})
    elements = SubElement(system, "ssd:Elements")
    wired = {(inst, var) for _, inst, var in wires}
    fed = wired | {(c.dst, c.dst_var) for c in conns}
    for comp in comps:
        _component_element(elements, comp, mds[comp.name],
                           {var for inst, var in fed if inst == comp.name})
    cs = SubElement(system, "ssd:Connections")
    for c in conns:
        if (c.dst, c.dst_var) not in wired:
            SubElement(cs, "ssd:Connection", {"startElement": c.src, "startConnector": c.src_var,
                                              "endElement": c.dst, "endConnector": c.dst_var})
    for out, inst, var in wires:
        SubElement(cs, "ssd:Connection", {"startElement": REFERENCE_SOURCE,
                                          "startConnector": out, "endElement": inst,
                                          "endConnector": var})
    de = SubElement(root, "ssd:DefaultExperiment",
                    {"startTime": repr(float(spec.start)), "stopTime": repr(float(spec.stop))})
    ann = SubElement(SubElement(de, "ssd:Annotations"), "ssc:Annotation",
                     {"type": "com.opensimulationplatform"})
    SubElement(SubElement(ann, "osp:Algorithm"), "osp:FixedStepAlgorithm",
               {"baseStepSize": repr(float(spec.step))})
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", xml)
            for source, data in payload.items():
                if isinstance(data, Path):
                    z.write(data, source)
                else:
                    z.writestr(source, data)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _with_resource(fmu_bytes: bytes, file: Path) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(fmu_bytes)) as src, \
            zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for item in src.infolist():
            z.writestr(item, src.read(item.filename))
        z.write(file, f"resources/{file.name}")
    return out.getvalue()


def _component_element(elements, comp: _Component, md, connected: set) -> None:
    node = SubElement(elements, "ssd:Component",
                      {"name": comp.name, "type": "application/x-fmu-sharedlibrary",
                       "source": comp.source})
    cons = SubElement(node, "ssd:Connectors")
    for v in md.modelVariables:
        # an input without a connection is left out: fmpy's simulate_ssp wires every input
        # connector it finds, and one with no connection takes the previous one's source
        if v.causality == "output" or v.name in comp.start or (
                v.causality == "input" and v.name in connected):
            kind = v.causality if v.causality in ("input", "output") else "parameter"
            c = SubElement(cons, "ssd:Connector", {"name": v.name, "kind": kind})
            attrs = {"unit": v.unit} if (v.type == "Real" and v.unit) else {}
            SubElement(c, f"ssc:{v.type}", attrs)
    if not comp.start:
        return
    pb = SubElement(SubElement(node, "ssd:ParameterBindings"), "ssd:ParameterBinding")
    pv = SubElement(pb, "ssd:ParameterValues")
    ps = SubElement(pv, "ssv:ParameterSet", {"version": "1.0", "name": "start"})
    params = SubElement(ps, "ssv:Parameters")
    byname = {v.name: v for v in md.modelVariables}
    for pname, value in comp.start.items():
        p = SubElement(params, "ssv:Parameter", {"name": pname})
        vtype = byname[pname].type
        attrs = {"value": _xml_value(vtype, value)}
        if vtype == "Real" and not math.isfinite(float(value)):
            raise SspExportError(f"start value {comp.name}.{pname} = {value!r} is not finite")
        SubElement(p, _q("ssv", vtype), attrs)


# fmpy's ParameterSet takes Booleans as 0.0 / 1.0
_FMPY_VALUE = {"Real": float, "Integer": int, "Boolean": lambda v: 1.0 if v == "true" else 0.0}


def fmpy_parameter_set(ssp_path):
    """The components' inline parameter bindings as one fmpy ParameterSet.

    Not needed for an SSP written by :func:`export_ssp`, whose components start at these
    values by themselves; kept for SSPs from elsewhere. ``fmpy.ssp.simulation.simulate_ssp``
    applies only a ``parameter_set`` argument with names ``component.variable``; String
    values are left out, as it cannot set them.

    Parameters
    ----------
    ssp_path : str or Path
        An .ssp file.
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
                    value = _FMPY_VALUE.get(p.type, str)(p.value)
                    out.parameters.append(Parameter(name=f"{comp.name}.{p.name}", type=p.type,
                                                    value=value))
    return out
