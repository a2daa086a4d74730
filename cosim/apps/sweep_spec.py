"""What a sweep runs: its definition, parameter grids, Monte-Carlo draws and gain sets."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import ParameterError
from ..run.scenarios import INSTANCES

__all__ = ["SweepSpec", "RunSpec", "expand_runs", "parse_vary", "parse_sample",
           "robustness_study", "definition", "from_definition"]


@dataclass(frozen=True)
class RunSpec:
    """One run: its index, controller and start values ``{"plant.m": 300.0, ...}``.

    Parameters
    ----------
    run_id : int
        The run's index.
    controller : str
        Its controller.
    params : tuple
        Sorted ``(instance.variable, value)`` pairs.
    """

    run_id: int
    controller: str
    params: tuple            # sorted ((name, value), ...)

    @property
    def key(self) -> str:
        """Identity of the run for ``--resume``: controller and parameter values."""
        return json.dumps({"controller": self.controller, **dict(self.params)},
                          sort_keys=True)


@dataclass
class SweepSpec:
    """What to sweep.

    ``vary`` is a grid (every combination): ``{"plant.m": [250, 288, 350]}``;
    ``sample`` draws ``runs`` random points with generator seed ``seed``:
    ``{"plant.m": ("uniform", 250, 350)}`` (``uniform``, ``normal``
    mean:std). Each grid point is combined with each draw and each
    controller. ``scenario_kwargs`` go to :func:`cosim.run.scenarios.scenario`;
    ``start`` holds start values every run shares, ``{"plant.force_limit": 200}``.
    Every name reads ``instance.variable``. A controller is one of the project's by
    name or a controller FMU's path, connected through ``mapping`` (a mapping file)
    and ``interface`` as the bench connects it.

    Parameters
    ----------
    scenario : str
        The scenario of every run.
    controllers : list of str
        The controllers, each combined with every point.
    vary : dict
        Grid values per start value.
    sample : dict
        Distributions per start value.
    runs : int
        Number of random draws.
    seed : int
        Seed of the draws.
    scenario_kwargs : dict
        Options of :func:`cosim.run.scenarios.scenario`.
    start : dict
        Start values every run shares.
    mapping : str, optional
        Mapping file of the controller FMUs' names and units.
    interface : str
        ``auto``, ``sensors`` or ``modal`` (controller FMUs).
    study : str, optional
        The built-in study the sweep started from (informational).
    """

    scenario: str = "paper-steps"
    controllers: list = field(default_factory=lambda: ["noninteracting"])
    vary: dict = field(default_factory=dict)
    sample: dict = field(default_factory=dict)
    runs: int = 1
    seed: int = 0
    scenario_kwargs: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)
    mapping: str | None = None
    interface: str = "auto"
    study: str | None = None

    def __post_init__(self):
        for name in list(self.vary) + list(self.sample) + list(self.start):
            inst, _, var = name.partition(".")
            if inst not in INSTANCES or not var:
                raise ParameterError(f"sweep parameter {name!r} must read instance.variable "
                                     f"with instance one of {list(INSTANCES)}")
        for name, dist in self.sample.items():
            if dist[0] not in ("uniform", "normal") or len(dist) != 3:
                raise ParameterError(f"sample {name!r}: expected ('uniform', lo, hi) or "
                                     f"('normal', mean, std), got {dist!r}")
            kind, a, b = dist
            if not (np.isfinite(a) and np.isfinite(b)):
                raise ParameterError(f"sample {name!r}: {kind}:{a:g}:{b:g} must be finite")
            if kind == "normal" and not b > 0:
                raise ParameterError(f"sample {name!r}: normal:{a:g}:{b:g} needs a positive "
                                     "standard deviation")
            if kind == "uniform" and not b > a:
                raise ParameterError(f"sample {name!r}: uniform:{a:g}:{b:g} needs lo < hi")
        if self.runs < 1:
            raise ParameterError(f"runs must be >= 1, got {self.runs!r}")


def parse_vary(items) -> dict:
    """``["plant.m=250,288,350"]`` -> ``{"plant.m": [250.0, 288.0, 350.0]}``.

    Parameters
    ----------
    items : iterable of str
        ``INST.VAR=V1,V2,...`` items.
    """
    out = {}
    for item in items or []:
        name, sep, values = item.partition("=")
        try:
            out[name] = [float(v) for v in values.split(",")]
        except ValueError:
            sep = ""
        if not sep or not out.get(name):
            raise ParameterError(f"--vary {item!r}: expected instance.variable=v1,v2,...")
    return out


def parse_sample(items) -> dict:
    """``["plant.m=uniform:250:350"]`` -> ``{"plant.m": ("uniform", 250.0, 350.0)}``.

    Parameters
    ----------
    items : iterable of str
        ``INST.VAR=DIST:A:B`` items.
    """
    out = {}
    for item in items or []:
        name, sep, spec = item.partition("=")
        parts = spec.split(":")
        try:
            if not sep or len(parts) != 3:
                raise ValueError
            out[name] = (parts[0], float(parts[1]), float(parts[2]))
        except ValueError:
            raise ParameterError(f"--sample {item!r}: expected instance.variable="
                                 "uniform:lo:hi or normal:mean:std") from None
    return out


def expand_runs(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the sweep, in a fixed order (the run ids).

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    """
    grid_names = sorted(spec.vary)
    grid = list(itertools.product(*[spec.vary[n] for n in grid_names])) or [()]
    rng = np.random.default_rng(spec.seed)
    draws = []
    names = sorted(spec.sample)
    n_draws = spec.runs if spec.sample else 1
    for _ in range(n_draws):
        d = {}
        for n in names:
            kind, a, b = spec.sample[n]
            d[n] = float(rng.uniform(a, b) if kind == "uniform" else rng.normal(a, b))
        draws.append(d)
    runs = []
    for ctrl in spec.controllers:
        for point in grid:
            for d in draws:
                params = dict(zip(grid_names, map(float, point), strict=True))
                params.update(d)
                runs.append(RunSpec(len(runs), ctrl, tuple(sorted(params.items()))))
    return runs


#: Fields of sweep.json that older versions did not write, with the value they meant.
_DEFINITION_DEFAULTS = {"start": {}, "mapping": None, "interface": "auto", "study": None}


def definition(sweep: SweepSpec) -> dict:
    """The sweep as plain JSON, what ``sweep.json`` holds (and a resumed sweep must equal).

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    """
    return json.loads(json.dumps({
        "scenario": sweep.scenario, "controllers": list(sweep.controllers),
        "vary": sweep.vary, "sample": sweep.sample, "runs": sweep.runs, "seed": sweep.seed,
        "scenario_kwargs": sweep.scenario_kwargs, "start": sweep.start,
        "mapping": sweep.mapping, "interface": sweep.interface, "study": sweep.study}))


def from_definition(doc: dict) -> SweepSpec:
    """The :class:`SweepSpec` of a stored definition (``sweep.json``).

    Parameters
    ----------
    doc : dict
        A :func:`definition`.
    """
    doc = {**_DEFINITION_DEFAULTS, **doc}
    return SweepSpec(doc["scenario"], list(doc["controllers"]), vary=dict(doc["vary"]),
                     sample={k: tuple(v) for k, v in doc["sample"].items()},
                     runs=int(doc["runs"]), seed=int(doc["seed"]),
                     scenario_kwargs=dict(doc["scenario_kwargs"]), start=dict(doc["start"]),
                     mapping=doc["mapping"], interface=doc["interface"], study=doc["study"])


def robustness_study(runs: int = 32, seed: int = 0, spread: float = 0.3,
                     com: float = 0.03) -> SweepSpec:
    """The built-in example: payload mass and inertia ±``spread``, centre of mass offset
    up to ``com`` m along x and y, noninteracting against ITS (nominal controllers).

    Parameters
    ----------
    runs : int
        Number of draws.
    seed : int
        Seed of the draws.
    spread : float
        Relative spread of the mass and inertias.
    com : float
        Largest centre-of-mass offset [m].
    """
    from ..core.parameters import AvisParameters
    p = AvisParameters()
    sample = {"plant.m": ("uniform", p.m * (1 - spread), p.m * (1 + spread))}
    for n in ("Jxx", "Jyy", "Jzz"):
        v = getattr(p, n)
        sample[f"plant.{n}"] = ("uniform", v * (1 - spread), v * (1 + spread))
    sample["plant.com_offset[1]"] = ("uniform", -com, com)
    sample["plant.com_offset[2]"] = ("uniform", -com, com)
    return SweepSpec("paper-steps", ["noninteracting", "its"], sample=sample, runs=runs,
                     seed=seed, scenario_kwargs={"stop": 2.0, "rise_time": 0.02},
                     study="robustness")
