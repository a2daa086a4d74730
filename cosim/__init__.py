"""6-DoF active vibration isolation table: model, noninteracting LMI control, FMI co-simulation."""

from .closedloop import ClosedLoop, closed_loop, open_loop, performance_channel
from .design import DesignSpec, certify, design_all, design_its, design_noninteracting
from .discretize import PlantDiscretizer, PlantStepper
from .errors import CertificationError, CosimError, DesignError, ParameterError
from .gains import GAIN_SET_NAMES, GainSet, load_gains, save_gains
from .lmi import PoleRegion, SolverOptions
from .model import AvisModel
from .noninteracting import decoupling_structure, ground_feedforward, relative_degrees
from .parameters import AXES, AvisParameters
from .presets import paper_its, paper_noninteracting

__all__ = [
    "AXES", "AvisModel", "AvisParameters", "CertificationError", "ClosedLoop", "CosimError",
    "DesignError", "DesignSpec", "GAIN_SET_NAMES", "GainSet", "ParameterError",
    "PlantDiscretizer", "PlantStepper", "PoleRegion", "SolverOptions", "certify",
    "closed_loop", "decoupling_structure", "design_all", "design_its",
    "design_noninteracting", "ground_feedforward", "load_gains", "open_loop",
    "paper_its", "paper_noninteracting", "performance_channel", "relative_degrees",
    "save_gains",
]

__version__ = "0.1.0"
