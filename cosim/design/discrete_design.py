"""The noninteracting gain set designed at the controller step: chains searched, assembled."""

from __future__ import annotations

import numpy as np

from ..core.errors import DesignError
from ..core.gains import GainSet
from ..core.model import AvisModel
from ..core.parameters import AXES
from .defaults import DELAY_MARGIN_TARGET, FAST_POLE_RADIUS, GAIN_MARGIN_TARGET
from .discrete import Chain, search_chain
from .margins import meets_targets
from .noninteracting import ground_feedforward
from .sampled_response import sampled_poles, sampled_system
from .spec import DEFAULT_SPEC, DesignSpec

__all__ = ["axis_chains", "noninteracting_gains", "design_noninteracting_discrete",
           "REGION_MARGINS"]

#: ``(margin, slack)``: the search asks each chain for a damping ``margin`` above
#: ``zeta_min``, a decay ``(1 + margin) alpha``, damping from poles down to
#: ``(1 - 2 margin)`` times the fast-pole radius, and a decay at the margins ``slack``
#: [rad/s] above ``margin_decay``: the full loop's poles move a little from the chains'
#: (the coupled axes' cross terms are cancelled one step late; the loop with one more
#: step of delay moves most) and must meet what the certificate checks. Tried in order,
#: until the full loop does.
REGION_MARGINS = ((0.005, 1.2), (0.01, 2.4), (0.03, 4.8), (0.08, 7.2))


def axis_chains(model: AvisModel) -> list[Chain]:
    """The six decoupled axes ``(M_ii, K_ii, D_ii)`` of the noninteracting law.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    M, K, D = (np.diag(np.asarray(x)) for x in (model.M, model.K, model.D))
    return [Chain(float(M[i]), float(K[i]), float(D[i])) for i in range(6)]


def noninteracting_gains(model: AvisModel, chain_gains) -> tuple:
    """``(F, G, Kff)`` of the noninteracting law from per-axis ``(Fq, Fv, G)``.

    ``U = -F X + G v + Kff [q_b; dq_b]`` with ``F = [diag(Fq) - K_off, diag(Fv) -
    D_off]``, ``G = diag(G)`` and ``Kff = -[K_off, D_off]`` (``K_off = K - diag K``):
    the controller cancels the springs' and dampers' cross terms, from the plate and
    from the ground, and closes each axis's own loop. This is Eq. (18), (26) with
    diagonal ``F̄ = M^-1 [diag(Fq + K_ii), diag(Fv + D_ii)]`` and ``Ḡ = M^-1 G``.

    Parameters
    ----------
    model : AvisModel
        The table.
    chain_gains : array_like, shape (6, 3)
        ``(Fq, Fv, G)`` per axis.
    """
    cg = np.asarray(chain_gains, float)
    K, D = np.array(model.K), np.array(model.D)
    Koff, Doff = K - np.diag(np.diag(K)), D - np.diag(np.diag(D))
    F = np.hstack([np.diag(cg[:, 0]) - Koff, np.diag(cg[:, 1]) - Doff])
    return F, np.diag(cg[:, 2]), ground_feedforward(model)


def design_noninteracting_discrete(model: AvisModel, spec: DesignSpec = DEFAULT_SPEC
                                   ) -> GainSet:
    """Noninteracting gains designed on the sampled loop at ``spec.controller_step``.

    The noninteracting law (:func:`noninteracting_gains`) leaves six independent
    axes; each is designed on its own sampled loop as the FMUs run it (exact
    discretisation with the ground ramped, ``spec.delay_steps`` of delay, the
    forward-Euler integrator) by :func:`~cosim.design.discrete.search_chain`: the
    best mean isolation over ``spec.isolation_band_hz`` under the pole region
    (decay ``alpha``, damping ``zeta_min`` of every sampled pole), the margin
    targets kept with ``spec.margin_decay`` and the effort limit. Axes with the same
    mass, stiffness and damping share one search (x, y and z with Table 1). The
    chains are asked for the margins at ``spec.cover_step`` too, and for slightly more
    (:data:`REGION_MARGINS`): the smallest margin
    with which the assembled loop's sampled poles are inside the region and its
    margins meet the targets (:func:`~cosim.design.margins.meets_targets`) at the step
    and at every one of ``spec.cover_steps``; if none
    does, the last design is returned and its certificate says what it misses.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The step, its delay, the pole region, the effort limit and the band.
    """
    h, N, r = spec.controller_step, spec.delay_steps, spec.region
    for margin, slack in REGION_MARGINS:
        found: dict[Chain, object] = {}
        rows, figures = [], {}
        for axis, chain in zip(AXES, axis_chains(model), strict=True):
            if chain not in found:
                try:
                    found[chain] = search_chain(
                        chain, h, N, alpha=r.alpha * (1 + margin),
                        zeta_min=min(r.zeta_min + margin, 0.999),
                        margin_decay=spec.margin_decay + slack,
                        effort_limit=spec.effort_limit,
                        band_hz=spec.isolation_band_hz, name=axis,
                        fast_radius=FAST_POLE_RADIUS * (1 - 2 * margin),
                        also_at=spec.cover_steps[-1:])
                except DesignError:
                    raise DesignError(
                        f"noninteracting chain {axis}: no gains meet the requirements at "
                        f"h = {h:g} s with {N} step(s) of delay (decay >= {r.alpha:g} rad/s, "
                        f"damping >= {r.zeta_min:g}, delay margin {DELAY_MARGIN_TARGET} step "
                        f"and gain margin {GAIN_MARGIN_TARGET[0]:g}..{GAIN_MARGIN_TARGET[1]:g}"
                        f" up to {spec.cover_step:g} s, effort <= {spec.effort_limit:g}); "
                        "relax the pole region, raise the effort limit, lower "
                        "max_step_target or shorten the step") from None
            d = found[chain]
            rows.append(d.gains)
            figures[axis] = {"Fq": float(d.gains[0]), "Fv": float(d.gains[1]),
                             "G": float(d.gains[2]), "mean_isolation_dB": d.objective_db,
                             "step_peak_force_ratio": d.effort}
        F, G, Kff = noninteracting_gains(model, rows)
        probe = GainSet("probe", F, G, Kff)
        _, decay, damping = sampled_poles(sampled_system(model, probe, h, N))
        if decay >= r.alpha and damping >= r.zeta_min and all(
                meets_targets(model, probe, step, N, spec.margin_decay)
                for step in (h,) + spec.cover_steps):
            break
    gs = GainSet("noninteracting", F, G, Kff,
                 f"noninteracting law (Eq. 18, 26) with each axis designed on the sampled "
                 f"loop at h = {h:g} s with {N} step(s) of delay; ground feedforward on")
    gs.certificate["design_method"] = "discrete"
    gs.certificate["design_chains"] = figures
    gs.certificate["design_region_margin"] = margin
    gs.certificate["gamma_synthesis"] = None
    return gs
