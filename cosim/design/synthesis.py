"""The designs behind gains.json: the noninteracting set, the ITS baseline, their certification."""

from __future__ import annotations

import time

from ..core.model import AvisModel
from ..core.presets import paper_its, paper_noninteracting
from .certify import BOUND_RTOL, DECOUPLING_BAND_HZ, certify
from .continuous import coupling_groups, design_its, design_noninteracting_continuous
from .discrete_design import design_noninteracting_discrete
from .spec import DEFAULT_SPEC, DesignSpec

__all__ = ["DesignSpec", "design_noninteracting", "design_noninteracting_continuous",
           "design_its", "certify", "design_all", "coupling_groups", "DECOUPLING_BAND_HZ",
           "BOUND_RTOL"]


def design_noninteracting(model: AvisModel, spec: DesignSpec = DEFAULT_SPEC):
    """The noninteracting set: designed on the sampled loop at the controller's step.

    :func:`~cosim.design.discrete_design.design_noninteracting_discrete`; the
    first release's continuous-time LMI is
    :func:`~cosim.design.continuous.design_noninteracting_continuous`.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The step, its delay, the pole region, the effort limit and the band.
    """
    return design_noninteracting_discrete(model, spec)


def design_all(model: AvisModel | None = None, spec: DesignSpec = DEFAULT_SPEC):
    """Design and certify the four gain sets.

    Returns ``(gain_sets, timings)``; ``timings`` holds the wall time [s] of
    each design, of the certification of all four sets, and their ``"total"``.

    Parameters
    ----------
    model : AvisModel, optional
        The table (default: Table 1).
    spec : DesignSpec
        The step, its delay, the pole region, the weights and limits, the solvers.
    """
    model = AvisModel() if model is None else model
    t0 = time.perf_counter()
    ni = design_noninteracting(model, spec)
    t1 = time.perf_counter()
    its = design_its(model, spec)
    t2 = time.perf_counter()
    sets = [certify(model, ni, spec), certify(model, its, spec),
            certify(model, paper_noninteracting(), spec, lmi_design=False, strict=False),
            certify(model, paper_its(), spec, lmi_design=False, strict=False)]
    t3 = time.perf_counter()
    timings = {"noninteracting": t1 - t0, "its": t2 - t1, "certification": t3 - t2,
               "total": t3 - t0}
    return sets, timings
