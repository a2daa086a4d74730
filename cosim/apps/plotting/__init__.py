"""Matplotlib figures, one module per kind: design (Bode grids, Fig. 4), runs, bench, trade-off."""

from ._common import STYLES
from .bench import (
           bench_time_response,
           fault_bars,
           interface_layout,
           transmissibility_chart,
           vc_chart,
)
from .design import bode_grid, step_figure
from .runs import robustness_figure, sweep_spread, time_response
from .tradeoff import tradeoff_figure

__all__ = ["STYLES", "bode_grid", "step_figure", "time_response", "robustness_figure",
           "interface_layout", "vc_chart", "transmissibility_chart", "bench_time_response",
           "fault_bars", "sweep_spread", "tradeoff_figure"]
