"""The bench's harness: the systems around the controller under test, and runs that keep
their results, their trajectory and the reason when they fail or diverge."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.parameters import ACTUATORS, AXES, AvisParameters
from ..run.master import Master, MasterError
from ..run.metrics import DIVERGED, divergence
from ..run.scenarios import STEP_SIZE, scenario
from ..run.system import InputEvent, InstanceSpec
from .bench_interface import Interface, harness_connections

__all__ = ["Harness", "RunOutcome", "POSE", "write_trajectory", "record_interval",
           "RECORD_INTERVAL"]

#: The plant's pose outputs, as recorded columns.
POSE = [f"plant.{a}" for a in AXES]
_NOT_FINITE = re.compile(r"setReal: (\S+) = (\S+) is not finite")

#: Recording interval of the long frequency-domain runs [s]: 1 kHz, ten times the highest
#: frequency judged (the step and forces are judged at every step elsewhere).
RECORD_INTERVAL = 1e-3


def record_interval(step: float) -> float:
    """The whole multiple of ``step`` closest to :data:`RECORD_INTERVAL`.

    Parameters
    ----------
    step : float
        Communication step [s].
    """
    return max(1, round(RECORD_INTERVAL / step)) * step


@dataclass
class RunOutcome:
    """One co-simulation run of the bench: what it recorded (up to a failure), and why
    it stopped early or where it left the plausible range.

    Parameters
    ----------
    label : str
        What was run (``paper-steps``, ``sine x 2 Hz``).
    result : Result or None
        The recorded rows (up to the failure, if any).
    failure : str, optional
        Why the run stopped early, in the controller's terms where it is to blame.
    failed_at : float, optional
        When it stopped [s].
    diverged_at : float, optional
        First time the pose left the plausible range (|pose| > 1 m or rad, or
        non-finite) [s].
    trajectory : Path, optional
        The file the run's recorded rows were written to.
    realtime : dict, optional
        The master's pacing statistics (``--realtime`` runs).
    wall_s : float
        Wall time of the run [s].
    """

    label: str
    result: object = None
    failure: str | None = None
    failed_at: float | None = None
    diverged_at: float | None = None
    trajectory: Path | None = None
    realtime: dict | None = None
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        """The run completed and stayed bounded."""
        return self.failure is None and self.diverged_at is None

    @property
    def problem(self) -> str:
        """Why the run's metrics cannot be judged ('' when they can)."""
        stop = (f"stopped at t = {self.failed_at:.6g} s: {self.failure}"
                if self.failure is not None else "")
        if self.diverged_at is not None:
            return f"diverged at t = {self.diverged_at:.6g} s" + (f"; {stop}" if stop else "")
        return stop

    def covers(self, t_end: float) -> bool:
        """Rows recorded, finite and bounded, up to ``t_end`` [s]."""
        if self.result is None or len(self.result.data) == 0:
            return False
        last = float(self.result.time[-1])
        if self.diverged_at is not None:
            last = min(last, self.diverged_at - 1e-12)
        return last >= t_end - 1e-9


@dataclass
class Harness:
    """Builds and runs the bench's systems around the controller under test.

    Parameters
    ----------
    fmu : str or Path
        The controller FMU.
    fmu_dir : str or Path
        Folder of our plant and ground FMUs.
    iface : Interface
        How the controller is connected.
    start : dict
        ``{"plant": {...}, "controller": {...}, "ground": {...}}`` start values.
    step : float
        Communication step [s].
    noise : dict
        The plant's sensor-noise start values of the controlled runs (empty: none).
    out : Path, optional
        Report folder; trajectories go to ``out/trajectories``.
    realtime : bool
        Pace the controlled runs to the wall clock.
    clock : callable, optional
        Clock of the pacing [s].
    on_run : callable, optional
        Called with each :class:`RunOutcome` (progress).
    outcomes : list
        Every run so far.
    """

    fmu: object
    fmu_dir: object
    iface: Interface
    start: dict
    step: float
    noise: dict = field(default_factory=dict)
    out: Path | None = None
    realtime: bool = False
    clock: object = None
    on_run: object = None
    outcomes: list = field(default_factory=list)

    def __post_init__(self):
        from ..core.model import AvisModel
        self.fmu = str(self.fmu)
        # R⁺ and Ba⁺ of the modal variant: the plant's geometry, start values included
        fields = {k: v for k, v in self.start["plant"].items()
                  if k in AvisParameters.__dataclass_fields__}
        self.model = AvisModel(AvisParameters(**fields))
        self.connections = harness_connections(self.iface, self.model)
        self.forces = {a: self.connections[f"plant.{a}"] for a in ACTUATORS}

    # --- systems ----------------------------------------------------------------------
    def system(self, name, fault=None, controlled=True, record=None, **kw):
        """The scenario ``name`` with the controller under test (or none: the passive
        table); the plant's sensor noise is on in controlled runs, where it matters."""
        plant = dict(self.noise) if controlled else {}
        plant.update(self.start["plant"])
        plant.update(fault or {})
        spec = scenario(name, self.fmu_dir,
                        "noninteracting" if name == "positioning" else "none", step=self.step,
                        plant_start=plant, ground_start=self.start["ground"], **kw)
        spec.instances = [i for i in spec.instances if i.name != "controller"]
        spec.events = []
        if controlled:
            spec.instances.append(InstanceSpec("controller", self.fmu,
                                               dict(self.start["controller"])))
            spec.connections = dict(self.connections)
        cols = list(POSE if record is None else record)
        if controlled:
            cols += [c for c in self.force_sources() if c not in cols]
        spec.record = cols
        return spec

    def positioning(self, size: float = STEP_SIZE):
        """The reference steps of ``size`` [m or rad], to the controller's own reference
        inputs and units."""
        spec = self.system("positioning")
        refs = ("r_x", "r_y", "r_z", "r_phi_x", "r_phi_y", "r_phi_z")
        spec.events = [InputEvent(float(i + 1), f"controller.{self.iface.inputs[r][0]}",
                                  size * self.iface.inputs[r][1])
                       for i, r in enumerate(refs) if r in self.iface.inputs]
        return spec

    def input_sources(self) -> list[str]:
        """The plant and ground outputs the controller reads (to replay its inputs)."""
        return sorted({src for terms in self.connections.values() if isinstance(terms, dict)
                       for src in terms if not src.startswith("controller.")}
                      - {f"plant.{a}" for a in ACTUATORS})

    def force_sources(self) -> list[str]:
        return sorted({src for terms in self.forces.values() for src in terms})

    def actuator_forces(self, res) -> np.ndarray:
        """The plant's actuator forces [N] over the run, columns f_x1 ... f_z4."""
        return np.column_stack([sum(g * res[src] for src, g in self.forces[a].items())
                                for a in ACTUATORS])

    # --- runs -------------------------------------------------------------------------
    def run(self, spec, label: str, paced: bool = True) -> RunOutcome:
        """Run ``spec``; a failure is kept as the outcome (with the rows up to it), not
        raised. Controlled runs are paced with ``realtime`` unless ``paced`` is false."""
        out = RunOutcome(label)
        controlled = any(i.name == "controller" for i in spec.instances)
        t0 = time.perf_counter()
        m = Master(spec)
        try:
            out.result = m.run(realtime=self.realtime and controlled and paced,
                               clock=self.clock)
        except MasterError as exc:
            out.result = exc.result
            out.failed_at = exc.time
            out.failure = self.blame(exc)
        out.wall_s = time.perf_counter() - t0
        out.realtime = m.realtime_stats if (self.realtime and controlled and paced) else None
        if out.result is not None and all(c in out.result.columns for c in POSE):
            d = divergence(out.result, DIVERGED)
            if d is not None:
                out.diverged_at = float(out.result.time[d[0]])
        if self.out is not None and out.result is not None:
            out.trajectory = write_trajectory(out.result, self.out / "trajectories", label)
        self.outcomes.append(out)
        if self.on_run is not None:
            self.on_run(out)
        return out

    def blame(self, exc: MasterError) -> str:
        """The failure in the controller's terms: a plant input that refused a
        non-finite value names the controller output(s) that fed it."""
        text = str(exc)
        m = _NOT_FINITE.search(text)
        if exc.instance == "plant" and m is not None:
            terms = self.connections.get(f"plant.{m.group(1)}") or {}
            names = [src.split(".", 1)[1] for src in terms if src.startswith("controller.")]
            if len(names) == 1:
                return f"the controller's output {names[0]} is not finite ({m.group(2)})"
            if names:
                return (f"a controller output feeding plant.{m.group(1)} is not finite "
                        f"({m.group(2)}): one of {', '.join(names)}")
        if exc.instance == "controller":
            return f"the controller failed: {text}"
        return text


def write_trajectory(result, folder: Path, label: str) -> Path:
    """Write a run's rows as Parquet (``time`` and ``instance.variable`` columns, SI
    units, zstd) named after ``label``.

    Parameters
    ----------
    result : Result
        The recorded rows.
    folder : Path
        Where the file goes.
    label : str
        The run's name (turned into a file name).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq
    folder.mkdir(parents=True, exist_ok=True)
    stem = re.sub(r"[^A-Za-z0-9.+-]+", "_", label).strip("_")
    path = folder / f"{stem}.parquet"
    table = pa.table({c: np.ascontiguousarray(result[c]) for c in result.columns})
    pq.write_table(table.replace_schema_metadata({"label": label, "units": "SI (s, m, rad, "
                                                  "m/s, rad/s, N, N.m)"}), path,
                   compression="zstd")
    return path
