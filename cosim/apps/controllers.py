"""Naming a controller: one of the project's by name, or any controller FMU, checked first."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..core.parameters import REFERENCES, AvisParameters
from ..run.scenarios import CONTROLLERS, CustomController, controller_fmu
from .paths import UsageError

__all__ = ["ForeignController", "resolve_controller", "controller_label", "bench_controller",
           "CONTROLLER_HELP"]

#: The help text of ``--controller``, shared by simulate, sweep and bench.
CONTROLLER_HELP = ("a controller of the project, " + "; ".join(
    f"{k}: {v[2]}" for k, v in CONTROLLERS.items()) + "; or the path of a controller FMU "
    "of your own (FMI 2.0 co-simulation), connected as the bench connects it "
    "(docs/interface.md; --map, --interface)")


@dataclass(frozen=True)
class ForeignController:
    """A controller FMU of the user's own, whose interface fits (checked on creation by
    :func:`resolve_controller`): how it connects, for any plant.

    Parameters
    ----------
    fmu : str
        The FMU file (absolute).
    interface : Interface
        How it connects (:func:`cosim.apps.bench.resolve_interface`).
    """

    fmu: str
    interface: object

    @property
    def label(self) -> str:
        return self.fmu

    def custom(self, plant_start: dict | None = None) -> CustomController:
        """The :class:`~cosim.run.scenarios.CustomController` of a run whose plant has
        ``plant_start`` (its geometry decides R⁺ and Ba⁺ of a modal controller), with
        the mapping's gains.

        Parameters
        ----------
        plant_start : dict, optional
            The plant's start values, ``{"m": 300, ...}``.
        """
        from ..core.model import AvisModel
        from .bench_interface import harness_connections
        fields = {}
        for k, v in (plant_start or {}).items():      # the geometry, as the bench takes it
            if k in AvisParameters.__dataclass_fields__:
                try:
                    fields[k] = float(v)
                except (TypeError, ValueError):
                    pass                  # refused with its name when the start values are
        conns = harness_connections(self.interface, AvisModel(AvisParameters(**fields)))
        refs = {r: self.interface.inputs[r] for r in REFERENCES if r in self.interface.inputs}
        return CustomController(self.fmu, conns, refs, Path(self.fmu).name)


def resolve_controller(text, mapping=None, interface: str = "auto"):
    """The controller ``text`` names: a key of :data:`~cosim.run.scenarios.CONTROLLERS`
    (returned as is), or a controller FMU, whose interface is checked here, before
    anything is built or run, with the bench's check and messages.

    Parameters
    ----------
    text : str or Path or ForeignController
        A controller name or an FMU file.
    mapping : str or Path or dict, optional
        A mapping file (``--map``) of the FMU's names and units.
    interface : str
        ``auto``, ``sensors`` or ``modal``.
    """
    if isinstance(text, ForeignController):
        return text
    text = str(text)
    if text in CONTROLLERS:
        if mapping is not None or interface != "auto":
            raise UsageError(f"--map and --interface apply to a controller FMU of your own; "
                             f"{text!r} is one of the project's controllers")
        return text
    path = Path(text).expanduser()
    if path.suffix.lower() != ".fmu" and not path.is_file():
        raise UsageError(f"--controller {text!r} is neither one of the project's "
                         f"controllers ({', '.join(CONTROLLERS)}) nor an FMU file")
    if not path.is_file():
        raise UsageError(f"--controller {text!r}: no such FMU file")
    from .bench import BenchError, resolve_interface
    try:
        iface = resolve_interface(path, mapping, interface)
    except BenchError as exc:      # the bench's words (run_bench says the same)
        raise BenchError(f"{path.name} does not fit the interface (docs/interface.md, or "
                         f"`cosim bench --print-interface`): {exc}") from None
    return ForeignController(str(path.resolve()), iface)


def controller_label(controller) -> str:
    """How tables and messages name a controller: its name, or its FMU's path.

    Parameters
    ----------
    controller : str or ForeignController
        A resolved controller.
    """
    return controller.label if isinstance(controller, ForeignController) else str(controller)


def bench_controller(controller, fmu_dir) -> tuple[Path, dict]:
    """The FMU the bench tests, and the start values it needs (``controller.*``): a
    controller FMU as it is, or the project's controller of that name from ``fmu_dir``
    (a printed gain set goes in as start values).

    Parameters
    ----------
    controller : str or ForeignController
        A resolved controller.
    fmu_dir : str or Path
        Folder of the project's FMUs.
    """
    if isinstance(controller, ForeignController):
        return Path(controller.fmu), {}
    found = controller_fmu(controller, fmu_dir)
    if found is None:
        raise UsageError("the bench needs a controller; 'none' has none")
    fmu, start = found
    return fmu, {f"controller.{k}": v for k, v in start.items()}
