"""6-DoF active vibration isolation table: model, noninteracting LMI control, FMI co-simulation."""

from importlib import import_module

# Top-level names load their module on first use (PEP 562): a co-simulation, a dask
# worker or an FMU host imports cosim.master without the LMI stack (cvxpy, slycot).
_LAZY = {
    "ClosedLoop": "closedloop", "closed_loop": "closedloop", "open_loop": "closedloop",
    "performance_channel": "closedloop",
    "DesignSpec": "design", "certify": "design", "design_all": "design",
    "design_its": "design", "design_noninteracting": "design",
    "PlantDiscretizer": "discretize", "PlantStepper": "discretize",
    "CertificationError": "errors", "CosimError": "errors", "DesignError": "errors",
    "ParameterError": "errors",
    "GAIN_SET_NAMES": "gains", "GainSet": "gains", "load_gains": "gains",
    "save_gains": "gains",
    "PoleRegion": "lmi", "SolverOptions": "lmi",
    "AvisModel": "model",
    "decoupling_structure": "noninteracting", "ground_feedforward": "noninteracting",
    "relative_degrees": "noninteracting",
    "AXES": "parameters", "AvisParameters": "parameters",
    "paper_its": "presets", "paper_noninteracting": "presets",
}

__all__ = sorted(_LAZY)

__version__ = "0.1.0"


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value                 # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
