"""Gain sets (F, G, Kff) with their certificates, and their JSON form."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ParameterError

__all__ = ["GainSet", "GAIN_SET_NAMES", "load_gains", "read_gains", "save_gains", "check_shape",
           "controller_parameters", "element_names", "start_values"]

#: Names of the gain sets in ``gains.json``, in the order they are written.
GAIN_SET_NAMES = ("noninteracting", "its", "paper-noninteracting", "paper-its")


def check_shape(name: str, value, shape) -> np.ndarray:
    """Return ``value`` as a finite float array of ``shape`` or raise ParameterError.

    Parameters
    ----------
    name : str
        The matrix's name, for the message.
    value : array_like
        The matrix.
    shape : tuple of int
        The shape it must have.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a numeric array of shape {shape}, "
                             f"got {type(value).__name__}") from None
    if arr.shape != tuple(shape):
        raise ParameterError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        label = ",".join(str(i + 1) for i in idx)
        raise ParameterError(f"{name}[{label}] must be finite, got {arr[idx]}")
    return arr


@dataclass
class GainSet:
    """Controller ``U = -F X + G v + Kff [q_b; dq_b]``, ``dv/dt = r - Y``.

    Rows of ``F``, ``G`` and ``Kff`` are ``U = [f_x f_y f_z tau_x tau_y tau_z]``;
    columns of ``F`` are ``X = [q; dq]``, of ``G`` the integrator states in the
    order of ``Y``, of ``Kff`` the ground motion ``[q_b; dq_b]``.

    Parameters
    ----------
    name : str
        Name of the set (``noninteracting``, ``its``, ...).
    F, G, Kff : numpy.ndarray
        State feedback (6x12), integral gain (6x6), ground feedforward (6x12).
    description : str
        What the set is, in words.
    gamma_bound : float or None
        Certified bounded-real-lemma bound, for LMI designs.
    certificate : dict
        The independent checks of :func:`cosim.design.synthesis.certify`.
    """

    name: str
    F: np.ndarray
    G: np.ndarray
    Kff: np.ndarray
    description: str = ""
    gamma_bound: float | None = None
    certificate: dict = field(default_factory=dict)

    def __post_init__(self):
        self.F = check_shape(f"{self.name}.F", self.F, (6, 12))
        self.G = check_shape(f"{self.name}.G", self.G, (6, 6))
        self.Kff = check_shape(f"{self.name}.Kff", self.Kff, (6, 12))

    @property
    def feedforward(self) -> bool:
        return bool(np.any(self.Kff != 0))

    def to_dict(self, parameters: dict | None = None) -> dict:
        out = {"description": self.description,
               "F": self.F.tolist(), "G": self.G.tolist(), "Kff": self.Kff.tolist(),
               "ground_feedforward": self.feedforward,
               "gamma_bound": self.gamma_bound}
        out.update(self.certificate)
        if parameters is not None:
            out["model"] = parameters
        return out

    @classmethod
    def from_dict(cls, name: str, data: dict) -> GainSet:
        missing = [k for k in ("F", "G", "Kff") if k not in data]
        if missing:
            raise ParameterError(f"gain set {name!r} lacks {missing}")
        cert = {k: v for k, v in data.items()
                if k not in ("F", "G", "Kff", "description", "gamma_bound", "model",
                             "ground_feedforward")}
        return cls(name, data["F"], data["G"], data["Kff"], data.get("description", ""),
                   data.get("gamma_bound"), cert)


def save_gains(path, gain_sets, parameters: dict) -> Path:
    """Write ``gains.json``: an object keyed by gain-set name.

    Every entry carries the model parameters it was designed or certified for
    under ``"model"``.

    Parameters
    ----------
    path : str or Path
        Where to write gains.json.
    gain_sets : iterable of GainSet
        The sets to write.
    parameters : dict
        The model parameters they were designed for (stored with each entry).
    """
    path = Path(path)
    data = {g.name: g.to_dict(parameters) for g in gain_sets}
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path


def load_gains(path) -> dict[str, GainSet]:
    """Read ``gains.json`` into ``{name: GainSet}``.

    Parameters
    ----------
    path : str or Path
        A gains.json file.
    """
    return read_gains(path)[0]


def read_gains(path) -> tuple[dict[str, GainSet], dict | None]:
    """Read ``gains.json`` once: ``({name: GainSet}, model)``, with ``model`` the model
    parameters stored with its first entry (None if it has none).

    Parameters
    ----------
    path : str or Path
        A gains.json file.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ParameterError(f"cannot read gains file {str(path)!r}: {exc}") from exc
    except (UnicodeDecodeError, ValueError) as exc:
        at = getattr(exc, "start", getattr(exc, "pos", "?"))
        raise ParameterError(f"cannot read gains file {str(path)!r}: not JSON text "
                             f"({type(exc).__name__} at byte {at}); expected the gains.json "
                             "of `cosim design`") from None
    if not isinstance(data, dict):
        raise ParameterError(f"gains file {str(path)!r} must hold a JSON object keyed by "
                             f"gain-set name, got {type(data).__name__}")
    bad = [name for name, entry in data.items() if not isinstance(entry, dict)]
    if bad:
        raise ParameterError(f"gains file {str(path)!r}: the entries {bad} are not objects "
                             "with F, G and Kff")
    sets = {name: GainSet.from_dict(name, entry) for name, entry in data.items()}
    return sets, next(iter(data.values()), {}).get("model")


def controller_parameters(g: GainSet, feedforward: bool) -> dict:
    """The controller FMU's parameters that load gain set ``g``: ``F``, ``G``, ``Kff``
    (arrays), ``ground_feedforward`` and ``max_step``, the step limit certified for these
    gains (0, no limit, when it is unknown). Baked into a controller FMU by the build and
    given as start values by the scenarios (:func:`start_values`).

    Parameters
    ----------
    g : GainSet
        The gains.
    feedforward : bool
        Ground feedforward on or off.
    """
    return {"F": g.F, "G": g.G, "Kff": g.Kff, "ground_feedforward": bool(feedforward),
            "max_step": float(g.certificate.get("max_step", 0.0))}


def element_names(name: str, shape) -> list[str]:
    """The FMI names of a matrix's elements, row by row: ``F[1,1]``, ``F[1,2]``, ...

    Parameters
    ----------
    name : str
        The matrix.
    shape : tuple of int
        Its rows and columns.
    """
    return [f"{name}[{i + 1},{j + 1}]" for i in range(shape[0]) for j in range(shape[1])]


def start_values(parameters: dict) -> dict:
    """``parameters`` as FMI start values: a matrix by its elements (:func:`element_names`,
    floats), anything else as it is.

    Parameters
    ----------
    parameters : dict
        Names to values, matrices among them (:func:`controller_parameters`).
    """
    out = {}
    for key, value in parameters.items():
        if isinstance(value, np.ndarray) and value.ndim == 2:
            out.update(zip(element_names(key, value.shape), map(float, value.ravel()),
                           strict=True))
        else:
            out[key] = value
    return out
