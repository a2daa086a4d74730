"""The noninteracting gain set designed at the controller step: chains searched, assembled."""

from __future__ import annotations

import numpy as np

from ..core.errors import DesignError
from ..core.gains import GainSet
from ..core.model import AvisModel
from ..core.parameters import AXES
from .defaults import (
    DELAY_MARGIN_TARGET,
    FAST_POLE_RADIUS,
    GAIN_MARGIN_TARGET,
    REFERENCE_FORCE_ROOM,
)
from .discrete import Chain
from .discrete_search import search_chain
from .margins import meets_targets
from .noninteracting import ground_feedforward
from .positioning import reference_budgets, reference_steps
from .sampled_response import sampled_poles, sampled_system
from .spec import DEFAULT_SPEC, DesignSpec

__all__ = ["axis_chains", "noninteracting_gains", "design_noninteracting_discrete",
           "REGION_MARGINS", "BUDGET_ATTEMPTS", "BUDGET_ROOM"]

#: ``(margin, slack)``: the search asks each chain for a damping ``margin`` above
#: ``zeta_min``, a decay ``(1 + margin) alpha``, damping from poles down to
#: ``(1 - 2 margin)`` times the fast-pole radius, and a decay at the margins ``slack``
#: [rad/s] above ``margin_decay``: the full loop's poles move a little from the chains'
#: (the coupled axes' cross terms are cancelled one step late; the loop with one more
#: step of delay moves most) and must meet what the certificate checks. Tried in order,
#: until the full loop does.
REGION_MARGINS = ((0.005, 1.2), (0.01, 2.4), (0.03, 4.8), (0.08, 7.2))
#: Times a chain's reference-force budget may be lowered by the excess the assembled
#: loop shows in the bench's sequence of steps (the forces that hold the earlier axes
#: and cancel the cross terms come on top of the chain's own), and the extra amount
#: taken off each time, as a fraction of the limit, so that the next search lands inside.
BUDGET_ATTEMPTS = 3
BUDGET_ROOM = 1e-3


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
    forward-Euler integrator) by :func:`~cosim.design.discrete_search.search_chain`:
    the best mean isolation over ``spec.isolation_band_hz`` under the pole region
    (decay ``alpha``, damping ``zeta_min`` of every sampled pole), the margin
    targets kept with ``spec.margin_decay``, the effort limit and the positioning
    requirements: a reference step of ``spec.reference_step`` asks at most
    ``spec.reference_force_limit`` of an actuator (its peak generalised force times
    the largest entry of its column of ``Ba⁺``) and settles within
    ``spec.reference_settling_time``. Axes with the same mass, stiffness and damping
    share one search (x, y and z with Table 1), with the tightest of their force
    budgets, so that they isolate alike. The assembled loop then runs the bench's
    sequence of steps (:func:`~cosim.design.positioning.reference_steps`: the
    earlier axes held, the cross terms cancelled one step late); where an actuator
    exceeds the limit, that chain's budget is lowered by the excess and it is
    searched again (:data:`BUDGET_ATTEMPTS` times at most). The chains are asked for
    the margins at ``spec.cover_step`` too, and for slightly more
    (:data:`REGION_MARGINS`): the smallest margin with which the assembled loop's
    sampled poles are inside the region and its margins meet the targets
    (:func:`~cosim.design.margins.meets_targets`) at the step and at every one of
    ``spec.cover_steps``; if none does, the last design is returned and its
    certificate says what it misses.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The step, its delay, the pole region, the effort limit, the band and the
        positioning requirements.
    """
    h, N, r = spec.controller_step, spec.delay_steps, spec.region
    chains = axis_chains(model)
    limit = spec.reference_force_limit * (1 - REFERENCE_FORCE_ROOM)      # the design's aim
    spread = np.abs(np.asarray(model.Ba_pinv)).max(axis=0)     # actuator N per unit U_i
    # per axis, the peak of its own force per unit step that keeps the actuators in
    budget = reference_budgets(model, limit, spec.reference_step) if np.isfinite(limit) \
        else np.full(6, np.inf)
    found: dict[tuple, object] = {}
    for margin, slack in REGION_MARGINS:
        for _ in range(BUDGET_ATTEMPTS + 1):
            rows, figures = [], {}
            for i, (axis, chain) in enumerate(zip(AXES, chains, strict=True)):
                per_unit = min(budget[j] for j, c in enumerate(chains) if c == chain)
                key = (chain, margin, per_unit)
                if key not in found:
                    found[key] = _search(chain, axis, h, N, spec, margin, slack, per_unit)
                d = found[key]
                rows.append(d.gains)
                figures[axis] = {"Fq": float(d.gains[0]), "Fv": float(d.gains[1]),
                                 "G": float(d.gains[2]), "mean_isolation_dB": d.objective_db,
                                 "step_peak_force_ratio": d.effort,
                                 "reference_force_budget": float(per_unit),
                                 "reference_peak_force_alone_N": d.reference_peak * spread[i]
                                 * spec.reference_step,
                                 "reference_settling_time": d.reference_settling}
            F, G, Kff = noninteracting_gains(model, rows)
            probe = GainSet("probe", F, G, Kff)
            steps = reference_steps(model, probe, h, N, spec.reference_step) \
                if np.isfinite(limit) else None
            if steps is None:
                break
            excess = steps.peak_force - limit
            if not np.any(excess > 0):
                break
            # a little more than the excess off the axes that exceed, so that they land in
            budget = np.where(excess > 0, budget - (excess + BUDGET_ROOM * limit)
                              / (spread * spec.reference_step), budget)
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


def _search(chain, axis, h, N, spec, margin, slack, per_unit):
    """One chain's search with the region asked with ``(margin, slack)`` and the
    reference force ``per_unit`` [per unit step]; a DesignError names the requirements."""
    r = spec.region
    try:
        return search_chain(
            chain, h, N, alpha=r.alpha * (1 + margin),
            zeta_min=min(r.zeta_min + margin, 0.999),
            margin_decay=spec.margin_decay + slack, effort_limit=spec.effort_limit,
            reference_limit=per_unit, settling_time=spec.reference_settling_time,
            band_hz=spec.isolation_band_hz, name=axis,
            fast_radius=FAST_POLE_RADIUS * (1 - 2 * margin), also_at=spec.cover_steps[-1:])
    except DesignError:
        raise DesignError(
            f"noninteracting chain {axis}: no gains meet the requirements at "
            f"h = {h:g} s with {N} step(s) of delay (decay >= {r.alpha:g} rad/s, "
            f"damping >= {r.zeta_min:g}, delay margin {DELAY_MARGIN_TARGET} step "
            f"and gain margin {GAIN_MARGIN_TARGET[0]:g}..{GAIN_MARGIN_TARGET[1]:g}"
            f" up to {spec.cover_step:g} s, effort <= {spec.effort_limit:g}, a "
            f"reference step of {spec.reference_step:g} within "
            f"{spec.reference_force_limit:g} N per actuator and "
            f"{spec.reference_settling_time:g} s); relax the pole region, raise the "
            "effort limit or the reference force limit, lower max_step_target or "
            "shorten the step") from None
