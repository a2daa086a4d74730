"""6-DoF active vibration isolation table: model, noninteracting LMI control, FMI co-simulation."""

from .core.lazy import lazy_attributes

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
    # the notebook route (docs/api.md): a scenario, a run, a table
    "scenario": "apps.simulate", "simulate": "run.master", "run_scenario": "apps.simulate",
    "ensure_fmus": "apps.fmus", "SweepSpec": "apps.sweep", "run_sweep": "apps.sweep",
}

__all__ = sorted(_LAZY)

__version__ = "0.1.0"


#: The layers, as subpackages (also reached as attributes: ``cosim.core.plant``).
SUBPACKAGES = ("core", "design", "fmu", "run", "apps")


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, SUBPACKAGES)
