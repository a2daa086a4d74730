"""Batch co-simulation: parameter grids, Monte-Carlo draws and gain sets, serial or on dask.

The definition lives in :mod:`cosim.apps.sweep_spec`, the driver and the worker in
:mod:`cosim.apps.sweep_run`; this module gathers them.
"""

from .sweep_run import run_chunk, run_sweep
from .sweep_spec import (
    RunSpec,
    SweepSpec,
    definition,
    expand_runs,
    from_definition,
    parse_sample,
    parse_vary,
    robustness_study,
)

__all__ = ["SweepSpec", "RunSpec", "expand_runs", "run_sweep", "parse_vary", "parse_sample",
           "robustness_study", "run_chunk", "definition", "from_definition"]
