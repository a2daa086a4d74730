"""Declarative description of a co-simulated system: instances, parameters, connections, timing."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..core.errors import ParameterError
from ..core.parameters import CONTROLLER_STEP

__all__ = ["InstanceSpec", "SystemSpec", "InputEvent"]


@dataclass
class InstanceSpec:
    """One FMU instance: ``name``, FMU file and start values (set in initialisation mode)."""

    name: str
    fmu: str
    start_values: dict = field(default_factory=dict)


@dataclass
class InputEvent:
    """At ``time``, the master sets input ``target`` (``"instance.variable"``) to ``value``."""

    time: float
    target: str
    value: float


@dataclass
class SystemSpec:
    """A system: instances, connections, step and stop time.

    Inputs connect to the output of the same name in another instance
    (README "The FMUs"). ``connections`` maps ``"dst.var"`` to ``"src.var"`` to add or
    override a connection, or to ``None`` to leave an input unconnected.
    ``record`` lists ``"instance.variable"`` outputs to record (``None``: every
    output of every instance) every ``output_interval`` (a multiple of
    ``step``; ``None``: every step). ``metrics`` holds the settings that
    :func:`cosim.run.metrics.run_metrics` judges a run by.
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
