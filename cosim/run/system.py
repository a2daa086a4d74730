"""Declarative description of a co-simulated system: instances, parameters, connections, timing."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.errors import CosimError, ParameterError
from ..core.parameters import CONTROLLER_STEP

__all__ = ["InstanceSpec", "SystemSpec", "InputEvent", "Connection", "connections",
           "step_order", "feedthrough", "MasterError", "DivergedError"]


@dataclass
class InstanceSpec:
    """One FMU instance: ``name``, FMU file and start values (set in initialisation mode).

    Parameters
    ----------
    name : str
        Instance name.
    fmu : str
        The FMU file.
    start_values : dict
        Set in initialisation mode.
    """

    name: str
    fmu: str
    start_values: dict = field(default_factory=dict)


@dataclass
class InputEvent:
    """At ``time``, the master sets input ``target`` (``"instance.variable"``) to ``value``.

    Parameters
    ----------
    time : float
        When [s].
    target : str
        ``instance.variable``, a Real input.
    value : float
        The value set.
    """

    time: float
    target: str
    value: float


@dataclass
class SystemSpec:
    """A system: instances, connections, step and stop time.

    Inputs connect to the output of the same name in another instance
    (docs/fmus.md). ``connections`` maps ``"dst.var"`` to ``"src.var"`` to add or
    override a connection, or to ``None`` to leave an input unconnected.
    ``record`` lists ``"instance.variable"`` outputs to record (``None``: every
    output of every instance) every ``output_interval`` (a multiple of
    ``step``; ``None``: every step). ``metrics`` holds the settings that
    :func:`cosim.run.metrics.run_metrics` judges a run by.

    Parameters
    ----------
    instances : list of InstanceSpec
        The instances.
    step, stop, start : float
        Communication step, stop and start time [s].
    connections : dict
        Overrides of the by-name wiring (see above).
    record : list of str, optional
        Outputs to record (default all).
    output_interval : float, optional
        Recording interval [s].
    events : list of InputEvent
        Inputs set at given times.
    algorithm : str
        ``gauss-seidel`` or ``jacobi``.
    delays : dict
        Communication delay of each instance's inputs [steps].
    metrics : dict
        How a run is judged (:func:`cosim.run.metrics.metric_settings`).
    """

    instances: list[InstanceSpec]
    step: float = CONTROLLER_STEP
    stop: float = 1.0
    start: float = 0.0
    connections: dict = field(default_factory=dict)
    record: list | None = None
    output_interval: float | None = None
    events: list[InputEvent] = field(default_factory=list)
    algorithm: str = "gauss-seidel"
    delays: dict = field(default_factory=dict)
    #: How to judge a run of this system (:func:`cosim.run.metrics.metric_settings`); the
    #: scenarios fill it in, the master does not read it.
    metrics: dict = field(default_factory=dict)

    def __post_init__(self):
        self.instances = [i if isinstance(i, InstanceSpec) else InstanceSpec(**i)
                          for i in self.instances]
        self.events = [e if isinstance(e, InputEvent) else InputEvent(**e) for e in self.events]
        names = [i.name for i in self.instances]
        if len(set(names)) != len(names):
            raise ParameterError(f"instance names must be unique, got {names}")
        for n in names:
            if "." in n or not n:
                raise ParameterError(f"instance name {n!r} must be non-empty and hold no '.'")
        if not (self.step > 0 and self.stop > self.start):
            raise ParameterError(f"need step > 0 and stop > start, got step={self.step!r}, "
                                 f"start={self.start!r}, stop={self.stop!r}")
        for name, n in self.delays.items():
            if name not in names or int(n) != n or n < 0:
                raise ParameterError(f"delays[{name!r}] = {n!r}: expected an instance name "
                                     "and a whole number of steps >= 0")
        if self.algorithm not in ("gauss-seidel", "jacobi"):
            raise ParameterError(f"algorithm must be 'gauss-seidel' or 'jacobi', got "
                                 f"{self.algorithm!r}")

    @property
    def n_steps(self) -> int:
        """Number of macro steps; the grid is ``start + k*step``, ``k = 0..n_steps``."""
        n = (self.stop - self.start) / self.step
        k = round(n)
        if abs(n - k) > 1e-9 * max(1.0, n):
            raise ParameterError(f"stop - start = {self.stop - self.start!r} is not a whole "
                                 f"number of steps of {self.step!r}")
        return int(k)

    @property
    def output_every(self) -> int:
        if self.output_interval is None:
            return 1
        r = self.output_interval / self.step
        k = round(r)
        if k < 1 or abs(r - k) > 1e-9 * r:
            raise ParameterError(f"output_interval = {self.output_interval!r} must be a whole "
                                 f"multiple of step = {self.step!r}")
        return int(k)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_json(cls, text_or_path) -> SystemSpec:
        p = Path(str(text_or_path))
        text = p.read_text() if p.exists() else str(text_or_path)
        return cls(**json.loads(text))


# --- wiring: which output feeds which input, and in what order to step -----------
class MasterError(CosimError, RuntimeError):
    """A co-simulation failed; names where and when, and carries the results so far.

    Attributes ``instance``, ``function``, ``time``, ``step`` and ``status``
    locate the failing call (``None`` where not applicable); ``result`` holds
    the recorded rows up to the failure.

    Parameters
    ----------
    message : str
        What happened.
    instance, function : str, optional
        The failing instance and FMI function.
    time : float, optional
        Where [s].
    step : int, optional
        At which step.
    status : int, optional
        The fmi2Status returned.
    result : Result, optional
        The rows recorded up to the failure (in memory).
    written : Written, optional
        The rows streamed to a file up to the failure: the partial sibling
        ``<stem>.partial<suffix>`` of the run's output.
    """

    def __init__(self, message, instance=None, function=None, time=None, step=None,
                 status=None, result=None, written=None):
        super().__init__(message)
        self.instance, self.function, self.time = instance, function, time
        self.step, self.status, self.result = step, status, result
        self.written = written


class DivergedError(MasterError):
    """The recorded pose left its bound (or turned non-finite): the run stopped there.

    ``column`` and ``value`` name the variable; ``time`` and ``step`` say when; the
    rows up to and including that one come in ``result`` or ``written``.

    Parameters
    ----------
    message : str
        What happened.
    column : str
        The diverged variable.
    value : float
        Its value.
    **kw
        As :class:`MasterError`.
    """

    def __init__(self, message, column=None, value=None, **kw):
        super().__init__(message, **kw)
        self.column, self.value = column, value


def _outputs(md):
    return [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def _inputs(md):
    return [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]


class Connection(NamedTuple):
    """One term of an input: ``dst.dst_var`` takes ``gain`` times ``src.src_var``
    (``gain`` ``None``: a plain copy).

    Parameters
    ----------
    src, src_var : str
        Source instance and output.
    dst, dst_var : str
        Destination instance and input.
    gain : float or None
        The term's gain (``None``: a plain copy).
    """

    src: str
    src_var: str
    dst: str
    dst_var: str
    gain: float | None


def connections(spec: SystemSpec, mds: dict) -> list[Connection]:
    """A :class:`Connection` for every connected input (several for a combination).

    An input connects to the output of the same name in another instance;
    ``spec.connections`` overrides: ``"dst.var": "src.var"``, ``None`` (left
    unconnected), or ``{"src.var": gain, ...}``, a linear combination of outputs
    (a unit or sign conversion, a coordinate transformation). ``gain`` is ``None``
    for a plain copy. Two candidate sources for one input is an error: say which
    one to use.

    Parameters
    ----------
    spec : SystemSpec
        The system.
    mds : dict
        Model descriptions by instance name.
    """
    outs = {}
    for inst in spec.instances:
        for v in _outputs(mds[inst.name]):
            outs.setdefault(v.name, []).append(inst.name)
    result = []
    for key in spec.connections:
        dst, _, var = key.partition(".")
        if dst not in mds or var not in {v.name for v in _inputs(mds[dst])}:
            raise MasterError(f"connection override {key!r}: no Real input {var!r} in "
                              f"instance {dst!r}")

    def source(key, src):
        s_inst, _, s_var = src.partition(".")
        if s_inst not in mds or s_var not in {o.name for o in _outputs(mds[s_inst])}:
            raise MasterError(f"connection {key!r} <- {src!r}: no Real output "
                              f"{s_var!r} in instance {s_inst!r}")
        return s_inst, s_var

    for inst in spec.instances:
        for v in _inputs(mds[inst.name]):
            key = f"{inst.name}.{v.name}"
            if key in spec.connections:
                src = spec.connections[key]
                if src is None:
                    continue
                if isinstance(src, dict):
                    if not src:
                        raise MasterError(f"connection {key!r}: an empty combination")
                    for name, gain in src.items():
                        gain = float(gain)
                        if not np.isfinite(gain):
                            raise MasterError(f"connection {key!r} <- {name!r}: gain "
                                              f"{gain!r} is not finite")
                        result.append(Connection(*source(key, name), inst.name, v.name,
                                                 gain))
                    continue
                result.append(Connection(*source(key, src), inst.name, v.name, None))
                continue
            cands = [s for s in outs.get(v.name, []) if s != inst.name]
            if len(cands) > 1:
                raise MasterError(f"input {key!r} matches outputs of {cands}; add "
                                  f"connections={{{key!r}: '<instance>.{v.name}'}} to choose")
            if cands:
                result.append(Connection(cands[0], v.name, inst.name, v.name, None))
    return result


def feedthrough(md) -> set[str]:
    """Inputs on which some output depends (no ``dependencies`` attribute: all inputs).

    Parameters
    ----------
    md : fmpy.model_description.ModelDescription
        The FMU's model description.
    """
    ins = {v.name for v in _inputs(md)}
    dep = set()
    for u in md.outputs:
        if u.dependencies is None:
            return ins
        dep |= {d.name for d in u.dependencies if d.name in ins}
    return dep


def step_order(spec: SystemSpec, mds: dict, conns) -> list[str]:
    """Instances in an order where each one's outputs are read after its feedthrough inputs.

    Raises :class:`MasterError` for an algebraic loop.

    Parameters
    ----------
    spec : SystemSpec
        The system.
    mds : dict
        Model descriptions by instance name.
    conns : list of Connection
        The wiring.
    """
    names = [i.name for i in spec.instances]
    ft = {n: feedthrough(mds[n]) for n in names}
    edges = {n: set() for n in names}
    for src, _, dst, dvar, _ in conns:
        if dvar in ft[dst] and src != dst:
            edges[src].add(dst)
    indeg = {n: 0 for n in names}
    for s in names:
        for d in edges[s]:
            indeg[d] += 1
    order, ready = [], [n for n in names if indeg[n] == 0]
    while ready:
        n = ready.pop(0)
        order.append(n)
        for d in sorted(edges[n], key=names.index):
            indeg[d] -= 1
            if indeg[d] == 0:
                ready.append(d)
        ready.sort(key=names.index)
    if len(order) != len(names):
        loop = [n for n in names if n not in order]
        raise MasterError(f"algebraic loop through instances {loop}: their outputs depend on "
                          "each other's inputs at the same time; break it with a "
                          "connection override or use algorithm='jacobi'")
    return order
