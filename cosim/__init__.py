"""6-DoF active vibration isolation table: model, noninteracting LMI control, FMI co-simulation."""

from importlib import import_module

# Top-level names load their module on first use (PEP 562): a co-simulation, a dask
# worker or an FMU host imports cosim.run.master without the LMI stack (cvxpy, slycot).
_LAZY = {
    "ClosedLoop": "design.closedloop", "closed_loop": "design.closedloop",
    "open_loop": "design.closedloop", "performance_channel": "design.closedloop",
    "DesignSpec": "design.synthesis", "certify": "design.synthesis",
    "design_all": "design.synthesis", "design_its": "design.synthesis",
    "design_noninteracting": "design.synthesis",
    "PlantDiscretizer": "core.discretize", "PlantStepper": "core.discretize",
    "CertificationError": "core.errors", "CosimError": "core.errors", "DesignError": "core.errors",
    "ParameterError": "core.errors",
    "GAIN_SET_NAMES": "core.gains", "GainSet": "core.gains", "load_gains": "core.gains",
    "save_gains": "core.gains",
    "PoleRegion": "design.lmi", "SolverOptions": "design.lmi",
    "AvisModel": "core.model",
    "decoupling_structure": "design.noninteracting", "ground_feedforward": "design.noninteracting",
    "relative_degrees": "design.noninteracting",
    "AXES": "core.parameters", "AvisParameters": "core.parameters",
    "paper_its": "core.presets", "paper_noninteracting": "core.presets",
}

__all__ = sorted(_LAZY)

__version__ = "0.1.0"


#: The layers, as subpackages (also reached as attributes: ``cosim.core.plant``).
SUBPACKAGES = ("core", "design", "fmu", "run", "apps")


def __getattr__(name):
    if name in SUBPACKAGES:
        return import_module(f".{name}", __name__)
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value                 # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(SUBPACKAGES))
