"""The paper's scenarios as system definitions over the built FMUs (README "Co-simulation")."""

from __future__ import annotations

from pathlib import Path

from ..core.errors import ParameterError
from ..core.gains import GainSet
from ..core.parameters import CONTROLLER_STEP, REFERENCES
from .metrics import metric_settings
from .system import InputEvent, InstanceSpec, SystemSpec

__all__ = ["SCENARIOS", "CONTROLLERS", "scenario", "controller_fmu", "gain_start_values"]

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
REF_NAMES = REFERENCES
#: Size of the paper's ground steps and of the positioning steps [m or rad].
STEP_SIZE = 0.01
AXIS_INDEX = {"x": 0, "y": 1, "z": 2, "phi_x": 3, "phi_y": 4, "phi_z": 5}


def _number(value, default: float) -> float:
    """``value`` as a float, or ``default`` when it is unset or not a number (the master
    refuses such a start value with its own message)."""
    try:
        return default if value is None else float(value)
    except (TypeError, ValueError):
        return default


def gain_start_values(g: GainSet, feedforward: bool) -> dict:
    """Start values that load gain set ``g`` into a controller FMU.

    Parameters
    ----------
    g : GainSet
        The gains.
    feedforward : bool
        Ground feedforward on or off.
    """
    out = {f"{k}[{i + 1},{j + 1}]": float(M[i, j])
           for k, M in (("F", g.F), ("G", g.G), ("Kff", g.Kff))
           for i in range(M.shape[0]) for j in range(M.shape[1])}
    out["ground_feedforward"] = bool(feedforward)
    # the step limit certified for these gains; 0 (no limit) when it is unknown
    out["max_step"] = float(g.certificate.get("max_step", 0.0))
    return out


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


def scenario(name: str, fmu_dir, controller: str = "noninteracting",
             step: float = CONTROLLER_STEP,
             stop: float | None = None, rise_time: float = 0.0, freq: float = 5.0,
             amplitude: float = 1e-4, axis: str = "z", vc_class: str = "VC-A",
             file: str | None = None, seed: int = 0, record=None,
             output_interval: float | None = None, plant_start: dict | None = None,
             controller_start: dict | None = None,
             ground_start: dict | None = None) -> SystemSpec:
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
    """
    if name not in SCENARIOS:
        raise ParameterError(f"scenario must be one of {list(SCENARIOS)}, got {name!r}")
    if axis not in AXIS_INDEX:
        raise ParameterError(f"axis must be one of {list(AXIS_INDEX)}, got {axis!r}")
    fmu_dir = Path(fmu_dir)
    src: dict = {}
    events = []
    if name == "paper-steps":
        src = {"mode": "steps", "rise_time": rise_time}
        stop = 7.0 if stop is None else stop
    elif name == "positioning":
        if controller == "none":
            raise ParameterError("the positioning scenario needs a controller "
                                 "(--controller none has no reference input)")
        src = {"mode": "steps", **{f"step_amplitude[{i + 1}]": 0.0 for i in range(6)}}
        events = [InputEvent(float(i + 1), f"controller.{REF_NAMES[i]}", STEP_SIZE)
                  for i in range(6)]
        stop = 7.0 if stop is None else stop
    elif name == "sine":
        i = AXIS_INDEX[axis] + 1
        src = {"mode": "sine", f"amplitude[{i}]": amplitude, f"frequency[{i}]": freq}
        stop = 3.0 if stop is None else stop
    elif name == "vc":
        src = {"mode": "vc", "vc_class": vc_class, "seed": seed}
        stop = 10.0 if stop is None else stop
    elif name == "table":
        if not file:
            raise ParameterError("the table scenario needs a file (--file motion.csv)")
        src = {"mode": "table", "table_file": str(Path(file).resolve())}
        stop = 10.0 if stop is None else stop
    src.update(ground_start or {})
    instances = [InstanceSpec("ground", str(fmu_dir / "GroundVibration.fmu"), src),
                 InstanceSpec("plant", str(fmu_dir / "AvisPlant.fmu"), dict(plant_start or {}))]
    ctrl = controller_fmu(controller, fmu_dir)
    if ctrl is not None:
        start = dict(ctrl[1])
        start.update(controller_start or {})
        instances.append(InstanceSpec("controller", str(ctrl[0]), start))
    # judged against what the ground source is set to, start values included
    i = AXIS_INDEX[axis] + 1
    metrics = metric_settings(
        name, amplitude=_number(src.get(f"amplitude[{i}]"), amplitude), axis=axis,
        step_size=STEP_SIZE if name == "positioning"        # the reference steps
        else _number(src.get("step_amplitude[1]"), STEP_SIZE), window=[1.0, 2.0],
        settle=1.0)
    return SystemSpec(instances, step=step, stop=stop, events=events, record=record,
                      output_interval=output_interval, metrics=metrics)
