"""Continuous-time LMI designs: the ITS baseline (Eq. 33-34), the first noninteracting LMI."""

from __future__ import annotations

import numpy as np

from ..core.gains import GainSet
from ..core.model import AvisModel
from ..core.parameters import AXES
from .closedloop import ground_disturbance, time_scaled
from .lmi import PoleRegion, hinf_state_feedback
from .noninteracting import decoupling_structure, ground_feedforward
from .spec import DEFAULT_SPEC, DesignSpec

__all__ = ["coupling_groups", "design_its", "design_noninteracting_continuous", "Z_SCALE",
           "channel_scaling"]

#: The performance output enters the LMIs in units of ``rho / Z_SCALE``, which puts
#: the optimal ``gamma`` near 1: Clarabel reports 'optimal_inaccurate' on the
#: unscaled problem (gamma ~ 3e-3) for some groups, and a 1 % looser optimum on others.
Z_SCALE = 0.05


def _state_scaling(n_axes: int, omega_s: float) -> np.ndarray:
    """``diag(1 (q), 1/omega_s (dq), omega_s (v))``: positions, rates, integrals."""
    return np.diag(np.concatenate([np.ones(n_axes), np.full(n_axes, 1 / omega_s),
                                   np.full(n_axes, omega_s)]))


def channel_scaling(omega_s: float) -> np.ndarray:
    """:func:`_state_scaling` for ``[X; v]`` plus the effort filters (scaled like ``v``).

    Parameters
    ----------
    omega_s : float
        Time scale [rad/s].
    """
    return np.diag(np.concatenate([np.diag(_state_scaling(6, omega_s)), np.full(6, omega_s)]))


def coupling_groups(model: AvisModel) -> list[np.ndarray]:
    """Axes linked by off-diagonal stiffness or damping (connected components).

    With the default geometry: ``{x, phi_y}``, ``{y, phi_x}``, ``{z}``, ``{phi_z}``.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    link = (np.abs(np.asarray(model.K)) + np.abs(np.asarray(model.D))) > 0
    groups, seen = [], set()
    for start in range(6):
        if start in seen:
            continue
        stack, comp = [start], set()
        while stack:
            i = stack.pop()
            if i not in comp:
                comp.add(i)
                stack.extend(np.flatnonzero(link[i]).tolist())
        seen |= comp
        groups.append(np.array(sorted(comp)))
    return groups


def design_noninteracting_continuous(model: AvisModel, spec: DesignSpec = DEFAULT_SPEC
                                     ) -> GainSet:
    """The first release's noninteracting design: a continuous-time LMI per coupling group.

    After ``F = Δ^-1 (A* + F̄ S_a)`` each output obeys ``ddy_i = u_i + kappa_i e_i``
    with ``u_i = -f_i0 y_i - f_i1 dy_i + g_i v_i``, ``kappa_i = K_ii / M_ii``: six
    ``(y_i, dy_i, v_i)`` chains. One LMI per coupling group, with ``Q`` and ``Z``
    block-diagonal per axis, minimises the L2 gain from ``d = diag(K) e`` (no damper
    path, no cross-stiffness) to ``[Y; rho W(s) diag(K)^-1 U]`` in the group's worst
    case, under the s-plane pole region. Designed for the continuous loop and only
    checked at the controller step afterwards; kept as the reference the discrete
    design (:func:`cosim.design.discrete_design.design_noninteracting_discrete`) is
    compared with.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The pole region, the objective's weights and the solvers.
    """
    st = decoupling_structure(model.A, model.B, model.C)
    ws, rho, a = spec.omega_s, spec.effort_weight, spec.effort_corner
    K, D, Md = np.array(model.K), np.array(model.D), np.diag(model.M)
    kappa = np.diag(K) / Md
    chain = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    rows, gbar = [None] * 6, np.zeros(6)
    gammas = {}
    for grp in coupling_groups(model):
        na = len(grp)
        nx = 3 * na
        pos, vel = 3 * np.arange(na), 3 * np.arange(na) + 1
        # effort U_i / K_ii = (K[i,grp] q + D[i,grp] dq + M_i u_i) / K_ii = Ce xi + De u
        Ce = np.zeros((na, nx))
        for r, i in enumerate(grp):
            Ce[r, pos] = K[i, grp] / K[i, i]
            Ce[r, vel] = D[i, grp] / K[i, i]
        De = np.diag(Md[grp] / np.diag(K)[grp])
        # state (xi, zeta): the chains, then the effort filter zeta' = -a zeta + U/K
        A = np.block([[np.kron(np.eye(na), chain), np.zeros((nx, na))], [Ce, -a * np.eye(na)]])
        Bchain = np.kron(np.eye(na), [[0.0], [1.0], [0.0]])       # into dy of each axis
        Bu = np.vstack([Bchain, De])
        Bw = np.vstack([Bchain * kappa[grp], np.zeros((na, na))])
        Cz = np.zeros((2 * na, nx + na))
        Cz[np.arange(na), pos] = 1.0
        Cz[na:, :nx] = rho * Ce                         # rho W(s) U/K = rho (U/K - a zeta)
        Cz[na:, nx:] = -rho * a * np.eye(na)
        Dz = np.vstack([np.zeros((na, na)), rho * De])
        T = np.diag(np.concatenate([np.tile([1.0, 1.0 / ws, ws], na), np.full(na, ws)]))
        Su = ws ** 2
        Ah, Bwh, Czh = time_scaled(A, Bw, Cz, T, ws)
        blocks = [np.arange(3 * r, 3 * r + 3) for r in range(na)]
        sz = Z_SCALE / rho          # z in units of rho: gamma of order 1 for the solver
        res = hinf_state_feedback(
            Ah, T @ Bu * Su / ws, Bwh, Czh * sz, Dz * Su * sz, spec.region.scaled(ws),
            spec.solver, q_blocks=blocks + [np.arange(nx, nx + na)],
            z_blocks=[(np.array([r]), b) for r, b in enumerate(blocks)],
            what=f"noninteracting LMI, axes {[AXES[i] for i in grp]}", n_region=nx)
        Kx = (Su * res.K @ T)[:, :nx]                 # u = Kx xi, xi = (y, dy, v) per axis
        for r, i in enumerate(grp):
            k = Kx[r, 3 * r:3 * r + 3]
            rows[i] = [-k[0], -k[1]]
            gbar[i] = k[2]
        gammas["+".join(AXES[i] for i in grp)] = res.gamma / sz
    F = st.F_from_Fbar(st.Fbar_from_blocks(rows))
    G = st.G_from_Gbar(np.diag(gbar))
    gs = GainSet("noninteracting", F, G, ground_feedforward(model),
                 "continuous-time LMI noninteracting design (Eq. 18, 26), Q and Z "
                 "block-diagonal per axis; ground feedforward on")
    gs.certificate["gamma_synthesis"] = float(max(gammas.values()))
    gs.certificate["gamma_synthesis_per_group"] = {k: float(v) for k, v in gammas.items()}
    return gs


def its_lmi(model: AvisModel, spec: DesignSpec, region: PoleRegion,
            include_reference: bool = False) -> GainSet:
    """LMI (34) on the coupled system, one problem per coupling group, in ``region``.

    Minimises the bound ``gamma`` on the L2 gain of
    :func:`~cosim.design.closedloop.performance_channel` (the ground through the
    springs and the dampers, cross terms included, to the pose and the high-passed
    effort), with full ``Q`` and ``Z`` within each group: the plant, the weights and
    the region are block-diagonal over the groups, so this loses nothing against the
    single 24-state problem.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The objective's weights and the solvers.
    region : PoleRegion
        The pole region.
    include_reference : bool
        Add ``r`` to the disturbance, as the paper does.
    """
    rho, a = spec.effort_weight, spec.effort_corner
    ws = float(np.sqrt(region.alpha * region.omega_max))
    A, B, C = (np.array(x) for x in (model.A, model.B, model.C))
    Kdi = np.diag(1.0 / np.diag(model.K))
    Z6, I6 = np.zeros((6, 6)), np.eye(6)
    # state [X; v; zeta]: plant, integrators, effort filter zeta' = -a zeta + diag(K)^-1 U
    At = np.block([[A, np.zeros((12, 12))], [-C, Z6, Z6], [np.zeros((6, 18)), -a * I6]])
    Bt = np.vstack([B, Z6, Kdi])
    Bw = np.vstack([ground_disturbance(model), np.zeros((12, 12))])   # w = [e; de/corner]
    if include_reference:
        Bw = np.hstack([Bw, np.vstack([np.zeros((12, 6)), I6, Z6])])
    Cz = np.block([[C, np.zeros((6, 12))], [np.zeros((6, 18)), -rho * a * I6]])
    Dz = np.vstack([Z6, rho * Kdi])
    T = channel_scaling(ws)
    Su = np.array(model.M) * ws ** 2                  # U = M ws^2 u_hat
    Ah, Bwh, Czh = time_scaled(At, Bw, Cz, T, ws)
    Buh = T @ Bt @ Su / ws
    sz = Z_SCALE / rho              # z in units of rho: gamma of order 1 for the solver
    Czh, Dzh = Czh * sz, Dz @ Su * sz
    Kt = np.zeros((6, 18))                            # U = Kt [X; v] = -F X + G v
    gammas = {}
    for grp in coupling_groups(model):
        na = len(grp)
        x = np.concatenate([grp, 6 + grp, 12 + grp])  # the group's plant and integrator states
        xs = np.concatenate([x, 18 + grp])            # ... and its effort filters
        w = np.concatenate([grp, 6 + grp])            # its ground pose and rate
        if include_reference:
            w = np.concatenate([w, 12 + grp])
        z = np.concatenate([grp, 6 + grp])
        res = hinf_state_feedback(
            Ah[np.ix_(xs, xs)], Buh[np.ix_(xs, grp)], Bwh[np.ix_(xs, w)], Czh[np.ix_(z, xs)],
            Dzh[np.ix_(z, grp)], region.scaled(ws), spec.solver,
            what=f"ITS LMI (34), axes {[AXES[i] for i in grp]}",
            q_blocks=[np.arange(3 * na), np.arange(3 * na, 4 * na)],
            z_blocks=[(np.arange(na), np.arange(3 * na))], n_region=3 * na)
        Kg = Su[np.ix_(grp, grp)] @ res.K @ T[np.ix_(xs, xs)]
        Kt[np.ix_(grp, x)] = Kg[:, :3 * na]
        gammas["+".join(AXES[i] for i in grp)] = res.gamma / sz
    gs = GainSet("its", -Kt[:, :12], Kt[:, 12:], np.zeros((6, 12)),
                 "LMI integral-type servo (Eq. 33-34), full Q and Z per coupled group, "
                 "no feedforward")
    gs.certificate["gamma_synthesis"] = float(max(gammas.values()))
    gs.certificate["gamma_synthesis_per_group"] = {k: float(v) for k, v in gammas.items()}
    gs.certificate["design_region"] = {"alpha": region.alpha, "omega_max": region.omega_max,
                                       "zeta_min": region.zeta_min}
    return gs


#: Guess of the widest disc a continuous design keeps at step ``h`` with ``N`` steps of
#: delay, ``omega h (N + 1/2) = DISC_GUESS`` (fitted at 1 ms: the ITS passes with a
#: disc of 259 rad/s); the search starts there and checks every iterate.
DISC_GUESS = 0.39


def design_its(model: AvisModel, spec: DesignSpec = DEFAULT_SPEC,
               include_reference: bool = False, steps: int = 2) -> GainSet:
    """ITS gains from LMI (34), with the disc of the pole region fitted to the controller step.

    The ITS is the paper's continuous-time baseline (:func:`its_lmi`). A
    continuous design is only as good as its sampled loop, so the disc
    ``|s| <= omega_max`` is narrowed until the loop as co-simulated, at
    ``spec.controller_step`` and up to ``spec.cover_step`` with ``spec.delay_steps``
    of delay, meets the margin targets with room
    (:func:`~cosim.design.margins.meets_targets`). The disc
    tried first is ``spec.region``'s, or the narrower :data:`DISC_GUESS` one;
    then a bisection on ``log omega_max`` (``steps`` iterations) towards the given
    disc if it passed, towards ``2 alpha`` if it did not. Every iterate is designed
    and checked; the widest that passes is returned, or if none does the design with
    the given region (its certificate then says what it misses).

    ``include_reference=True`` adds ``r`` to the disturbance as the paper does
    (no disc fitting); integral action then fixes ``T_rY(0) = I``, so ``gamma >= 1``.
    It is there to show that fact, not for use.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The pole region, the objective's weights, the solvers, the step and its delay.
    include_reference : bool
        Add the reference to the disturbance, as the paper does (see above).
    steps : int
        Bisection steps on the disc.
    """
    from .margins import meets_targets

    region = spec.region
    if include_reference:
        return its_lmi(model, spec, region, include_reference)
    h, N, decay = spec.controller_step, spec.delay_steps, spec.margin_decay

    def attempt(omega):
        g = its_lmi(model, spec, PoleRegion(region.alpha, float(omega), region.zeta_min))
        return g, all(meets_targets(model, g, step, N, decay)
                      for step in (h,) + spec.cover_steps)

    w0 = min(region.omega_max,
             max(2.2 * region.alpha, DISC_GUESS / (spec.cover_step * (N + 0.5))))
    g, ok = attempt(w0)
    if ok and w0 == region.omega_max:
        return g
    fallback = g if w0 == region.omega_max else None
    best = g if ok else None
    lo, hi = (np.log(w0), np.log(region.omega_max)) if ok else \
        (np.log(2 * region.alpha), np.log(w0))
    for _ in range(int(steps)):
        mid = 0.5 * (lo + hi)
        g, ok = attempt(np.exp(mid))
        if ok:
            best, lo = g, mid
        else:
            hi = mid
    if best is not None:
        return best
    return fallback if fallback is not None else its_lmi(model, spec, region)
