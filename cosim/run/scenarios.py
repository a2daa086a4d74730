"""The paper's scenarios as system definitions over the built FMUs (docs/scenarios.md)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import ParameterError
from ..core.gains import GainSet, controller_parameters, start_values
from ..core.parameters import AXES, CONTROLLER_STEP, REFERENCES
from .metrics import metric_settings
from .start_values import group_by_instance
from .system import InputEvent, InstanceSpec, SystemSpec

__all__ = ["SCENARIOS", "CONTROLLERS", "scenario", "controller_fmu", "gain_start_values",
           "CustomController", "find_fmus", "fmus_missing", "FMU_SEARCH", "INSTANCES",
           "STEP_SIZE"]

#: The scenarios, name -> what it runs (the command line's choices and help).
SCENARIOS = {
    "paper-steps": "Fig. 4: ground steps of 0.01 m / 0.01 rad at t = 1..6 s (--rise-time)",
    "positioning": "reference steps of 0.01 m / 0.01 rad at t = 1..6 s, still ground",
    "sine": "ground sine (--freq, --axis, --amplitude)",
    "vc": "floor vibration of a VC class (--vc-class, --vc-seed)",
    "table": "recorded ground motion from a CSV (--file)",
}
#: The controllers, name -> (controller FMU, gain set loaded as start values or None for
#: the FMU's baked gains, description). ``None`` as the FMU: no controller.
CONTROLLERS = {
    "noninteracting": ("NoninteractingController", None,
                       "the LMI noninteracting gains, ground feedforward on"),
    "its": ("ItsController", None, "the LMI ITS gains, feedforward off"),
    "paper-noninteracting": ("ItsController", "paper-noninteracting",
                             "the printed gains (32), through start values, feedforward off"),
    "paper-its": ("ItsController", "paper-its",
                  "the printed ITS gains (35), through start values, feedforward off"),
    "none": (None, None, "no controller: the plant and the source only"),
}
#: Size of the paper's ground steps and of the positioning steps [m or rad].
STEP_SIZE = 0.01
#: The instances of a scenario, the prefixes of its start values.
INSTANCES = ("plant", "controller", "ground")
#: The project's FMUs (model identifiers): the plant, the source and the controllers.
PROJECT_FMUS = ("AvisPlant", "GroundVibration",
                *dict.fromkeys(v[0] for v in CONTROLLERS.values() if v[0] is not None))
#: Where the FMUs are looked for when no folder is named, in this order: the first
#: folder that holds all of :data:`PROJECT_FMUS` (``$AVIS_FMUS`` is taken as named).
FMU_SEARCH = ("build/fmus", "demo-output/fmus")


@dataclass(frozen=True)
class CustomController:
    """A controller FMU from outside the registry, wired to the plant and the source.

    ``connections`` are :attr:`SystemSpec.connections` overrides for the controller's
    inputs and the plant's force inputs (gains included, for mapped units or a modal
    controller); ``references`` maps our reference signals (``r_x`` ...) to the
    controller's variable and scale, for the positioning steps.

    Parameters
    ----------
    fmu : str
        The controller FMU.
    connections : dict
        ``SystemSpec.connections`` of the controller's wiring.
    references : dict
        Our reference signal -> (controller variable, scale).
    label : str
        How results name it (default: the file name).
    """

    fmu: str
    connections: dict = field(default_factory=dict)
    references: dict = field(default_factory=dict)
    label: str = ""


def fmus_missing(folder, identifiers=PROJECT_FMUS) -> list[str]:
    """The FMU files of ``identifiers`` that ``folder`` lacks (empty: complete).

    Parameters
    ----------
    folder : str or Path
        A folder of FMUs.
    identifiers : iterable of str
        Model identifiers (default: every FMU of the project).
    """
    return [f"{i}.fmu" for i in identifiers if not (Path(folder) / f"{i}.fmu").is_file()]


def find_fmus(fmu_dir=None) -> Path | None:
    """The folder of the FMUs: ``fmu_dir`` when given, else ``$AVIS_FMUS`` when set, else
    the first complete folder of :data:`FMU_SEARCH` (relative to the current folder),
    else ``None`` (nothing built yet; :func:`cosim.apps.fmus.ensure_fmus` builds them).

    Parameters
    ----------
    fmu_dir : str or Path, optional
        A folder named by the caller.
    """
    if fmu_dir is not None:
        return Path(fmu_dir)
    if os.environ.get("AVIS_FMUS"):
        return Path(os.environ["AVIS_FMUS"])
    for folder in FMU_SEARCH:
        if not fmus_missing(folder):
            return Path(folder)
    return None


def _number(value, default: float) -> float:
    """``value`` as a float, or ``default`` when it is unset or not a number (the master
    refuses such a start value with its own message)."""
    try:
        return default if value is None else float(value)
    except (TypeError, ValueError):
        return default


def gain_start_values(g: GainSet, feedforward: bool) -> dict:
    """Start values that load gain set ``g`` into a controller FMU (its parameters of
    :func:`cosim.core.gains.controller_parameters`, the matrices by element).

    Parameters
    ----------
    g : GainSet
        The gains.
    feedforward : bool
        Ground feedforward on or off.
    """
    return start_values(controller_parameters(g, feedforward))


def controller_fmu(controller: str, fmu_dir, presets: dict | None = None):
    """``(fmu path, start values)`` of the controller instance, or ``None`` for ``none``.

    Parameters
    ----------
    controller : str
        A key of :data:`CONTROLLERS`.
    fmu_dir : str or Path
        Folder of the FMUs (and of their gains.json).
    presets : dict, optional
        Gain sets by name, to use instead of gains.json or the printed gains.
    """
    fmu_dir = Path(fmu_dir)
    if controller not in CONTROLLERS:
        raise ParameterError(f"controller must be one of {list(CONTROLLERS)}, "
                             f"got {controller!r}")
    identifier, gain_set, _ = CONTROLLERS[controller]
    if identifier is None:
        return None
    if gain_set is None:
        return fmu_dir / f"{identifier}.fmu", {}
    g = (presets or {}).get(gain_set)
    if g is None and (fmu_dir / "gains.json").exists():
        # the FMU folder carries the gains it was built from, certificates included
        from ..core.gains import load_gains
        g = load_gains(fmu_dir / "gains.json").get(gain_set)
    if g is None:
        from ..core.presets import PRESETS
        g = PRESETS[gain_set]()
    return fmu_dir / f"{identifier}.fmu", gain_start_values(g, feedforward=False)


def scenario(name: str, fmu_dir=None, controller="noninteracting",
             step: float = CONTROLLER_STEP,
             stop: float | None = None, rise_time: float = 0.0, freq: float = 5.0,
             amplitude: float = 1e-4, axis: str = "z", vc_class: str = "VC-A",
             file: str | None = None, seed: int = 0, record=None,
             output_interval: float | None = None, plant_start: dict | None = None,
             controller_start: dict | None = None,
             ground_start: dict | None = None, start: dict | None = None) -> SystemSpec:
    """Build the :class:`SystemSpec` of a scenario.

    ``paper-steps``: Fig. 4, ground steps of 0.01 m / 0.01 rad at t = 1..6 s
    (``rise_time`` 0: ideal). ``positioning``: reference steps of the same
    size and times, still ground. ``sine``: ground sine of ``amplitude``
    along ``axis`` at ``freq`` Hz. ``vc``: floor vibration of ``vc_class``.
    ``table``: recorded motion from ``file``. The spec's ``metrics`` holds how a
    run of it is judged (:func:`cosim.run.metrics.run_metrics`).

    Parameters
    ----------
    name : str
        A key of :data:`SCENARIOS`.
    fmu_dir : str or Path
        Folder of the FMUs.
    controller : str
        A key of :data:`CONTROLLERS`.
    step : float
        Communication step [s].
    stop : float, optional
        Stop time [s] (default per scenario).
    rise_time : float
        ``paper-steps``: raised-cosine rise of the ground steps [s].
    freq, amplitude : float
        ``sine``: frequency [Hz] and amplitude [m or rad].
    axis : str
        ``sine``: the excited axis.
    vc_class : str
        ``vc``: the floor's class.
    file : str, optional
        ``table``: the motion file.
    seed : int
        ``vc``: seed of the floor vibration.
    record : list of str, optional
        Outputs to record (default all).
    output_interval : float, optional
        Recording interval [s], a multiple of ``step``.
    plant_start, controller_start, ground_start : dict, optional
        Start values of the instances.
    start : dict, optional
        Start values named ``instance.variable``.
    """
    if name not in SCENARIOS:
        raise ParameterError(f"scenario must be one of {list(SCENARIOS)}, got {name!r}")
    if axis not in AXES:
        raise ParameterError(f"axis must be one of {list(AXES)}, got {axis!r}")
    custom = controller if isinstance(controller, CustomController) else None
    if custom is None and controller not in CONTROLLERS:
        raise ParameterError(f"controller must be one of {list(CONTROLLERS)} or a "
                             f"CustomController, got {controller!r}")
    fmu_dir = _fmu_folder(fmu_dir, custom, controller)
    named = group_by_instance(dict(start or {}), INSTANCES)
    plant_start = {**(plant_start or {}), **named["plant"]}
    controller_start = {**(controller_start or {}), **named["controller"]}
    ground_start = {**(ground_start or {}), **named["ground"]}
    if controller_start and controller == "none":
        raise ParameterError(f"controller start values {sorted(controller_start)} given, "
                             "but controller 'none' has no controller")
    src: dict = {}
    events = []
    if name == "paper-steps":
        src = {"mode": "steps", "rise_time": rise_time}
        stop = 7.0 if stop is None else stop
    elif name == "positioning":
        src = {"mode": "steps", **{f"step_amplitude[{i + 1}]": 0.0 for i in range(6)}}
        events = _reference_steps(controller)
        stop = 7.0 if stop is None else stop
    elif name == "sine":
        i = AXES.index(axis) + 1
        src = {"mode": "sine", f"amplitude[{i}]": amplitude, f"frequency[{i}]": freq}
        stop = 3.0 if stop is None else stop
    elif name == "vc":
        src = {"mode": "vc", "vc_class": vc_class, "seed": seed}
        stop = 10.0 if stop is None else stop
    elif name == "table":
        if not file and "table_file" not in ground_start:
            raise ParameterError("the table scenario needs a file (--file motion.csv)")
        src = {"mode": "table", "table_file": str(Path(file).resolve()) if file else ""}
        stop = 10.0 if stop is None else stop
    src.update(ground_start)
    if src.get("mode") == "table":
        from ..core.ground import Table
        Table(src.get("table_file", ""))     # read now: an unreadable table fails here
    instances = [InstanceSpec("ground", str(fmu_dir / "GroundVibration.fmu"), src),
                 InstanceSpec("plant", str(fmu_dir / "AvisPlant.fmu"), dict(plant_start))]
    connections = {}
    if custom is not None:
        instances.append(InstanceSpec("controller", str(custom.fmu), dict(controller_start)))
        connections = dict(custom.connections)
    else:
        ctrl = controller_fmu(controller, fmu_dir)
        if ctrl is not None:
            instances.append(InstanceSpec("controller", str(ctrl[0]),
                                          {**ctrl[1], **controller_start}))
    # judged against what the ground source is set to, start values included
    i = AXES.index(axis) + 1
    metrics = metric_settings(
        name, amplitude=_number(src.get(f"amplitude[{i}]"), amplitude), axis=axis,
        step_size=STEP_SIZE if name == "positioning"        # the reference steps
        else _number(src.get("step_amplitude[1]"), STEP_SIZE), window=[1.0, 2.0],
        freq=_number(src.get(f"frequency[{i}]"), freq), settle=1.0)
    return SystemSpec(instances, step=step, stop=stop, events=events, record=record,
                      output_interval=output_interval, metrics=metrics,
                      connections=connections)


def _fmu_folder(fmu_dir, custom, controller) -> Path:
    """The folder of the scenario's FMUs, checked to hold the ones it needs."""
    folder = find_fmus(fmu_dir)
    if folder is None:
        raise ParameterError(
            f"no folder of the project's FMUs found (looked in $AVIS_FMUS, "
            f"{', '.join(FMU_SEARCH)}); name one (fmu_dir=...), or build them with "
            "`cosim build` or cosim.ensure_fmus(), which cosim.scenario() calls")
    need = PROJECT_FMUS[:2]               # the source and the plant, and the controller's
    if custom is None and CONTROLLERS[controller][0] is not None:
        need += (CONTROLLERS[controller][0],)
    missing = fmus_missing(folder, need)
    if missing:
        raise ParameterError(f"the FMU folder {str(folder)!r} lacks {', '.join(missing)}; "
                             "expected the folder `cosim build` or the demo writes")
    return folder


def _reference_steps(controller) -> list[InputEvent]:
    """The positioning steps, r_x at 1 s ... r_phi_z at 6 s, to the controller's own
    reference inputs and units."""
    if controller == "none":
        raise ParameterError("the positioning scenario needs a controller "
                             "(--controller none has no reference input)")
    refs = (controller.references if isinstance(controller, CustomController)
            else {r: (r, 1.0) for r in REFERENCES})
    if not refs:
        raise ParameterError(f"the positioning scenario needs reference inputs; "
                             f"{Path(controller.fmu).name} reads none of "
                             f"{', '.join(REFERENCES)}")
    return [InputEvent(float(i + 1), f"controller.{refs[r][0]}", STEP_SIZE * refs[r][1])
            for i, r in enumerate(REFERENCES) if r in refs]
