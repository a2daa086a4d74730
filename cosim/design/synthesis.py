"""Offline LMI design of the noninteracting and ITS controllers, and their certification."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import control
import numpy as np

from ..core.errors import CertificationError, DesignError, ParameterError
from ..core.gains import GainSet
from ..core.model import AvisModel
from ..core.parameters import AXES
from ..core.presets import paper_its, paper_noninteracting
from .closedloop import closed_loop, performance_channel, time_scaled, worst_decoupling
from .defaults import (
    CONTROLLER_STEP,
    DELAY_MARGIN_TARGET,
    EFFORT_CORNER_HZ,
    EFFORT_WEIGHT,
    GAIN_MARGIN_TARGET,
)
from .lmi import PoleRegion, SolverOptions, hinf_analysis, hinf_state_feedback
from .noninteracting import decoupling_structure, ground_feedforward
from .sampled import CONTROLLER_DELAY, sampled_margins

__all__ = ["DesignSpec", "design_noninteracting", "design_its", "certify", "design_all",
           "DECOUPLING_BAND_HZ"]

#: Band over which decoupling figures are evaluated [Hz].
DECOUPLING_BAND_HZ = (0.01, 1000.0)

#: The performance output enters the LMIs in units of ``rho / Z_SCALE``, which puts
#: the optimal ``gamma`` near 1: Clarabel reports 'optimal_inaccurate' on the
#: unscaled problem (gamma ~ 3e-3) for some groups, and a 1 % looser optimum on others.
Z_SCALE = 0.05


@dataclass(frozen=True)
class DesignSpec:
    """What the LMI designs optimise and must satisfy.

    Parameters
    ----------
    region : PoleRegion
        Closed-loop pole region (decay rate, disc, damping sector).
    effort_weight : float
        ``rho`` in ``z = [Y; rho W(s) diag(K)^-1 U]``.
    solver : SolverOptions
        cvxpy solver, tolerance and strictness margin of the synthesis LMIs.
    certify_solver : SolverOptions
        Solver of the analysis LMI behind ``gamma_bound``; Clarabel by default
        whatever the synthesis used, since the 1 % test needs its accuracy.
    controller_step : float
        Sample time [s] of the controller FMU, at which the sampled loop with the
        controller's one step of computation delay is certified.
    effort_corner_hz : float
        Corner [Hz] of the high-pass ``W(s) = s / (s + a)``, ``a = 2 pi f``, on
        the effort: the static force that integral action must supply against a
        constant disturbance is the same for every design, so it is not weighed.
    """

    region: PoleRegion = field(default_factory=PoleRegion)
    effort_weight: float = EFFORT_WEIGHT
    solver: SolverOptions = field(default_factory=SolverOptions)
    controller_step: float = CONTROLLER_STEP
    certify_solver: SolverOptions = field(default_factory=SolverOptions)
    effort_corner_hz: float = EFFORT_CORNER_HZ

    def __post_init__(self):
        if not (np.isfinite(self.effort_weight) and self.effort_weight > 0):
            raise ParameterError(
                f"effort_weight must be positive, got {self.effort_weight!r}")
        if not (np.isfinite(self.controller_step) and self.controller_step > 0):
            raise ParameterError(
                f"controller_step must be positive, got {self.controller_step!r}")
        if not (np.isfinite(self.effort_corner_hz) and self.effort_corner_hz > 0):
            raise ParameterError(
                f"effort_corner_hz must be positive, got {self.effort_corner_hz!r}")

    @property
    def effort_corner(self) -> float:
        """``a`` of the effort weight ``W(s) = s / (s + a)`` [rad/s]."""
        return 2 * np.pi * self.effort_corner_hz

    @property
    def omega_s(self) -> float:
        """Time scale of the unit-free LMI coordinates [rad/s]."""
        return float(np.sqrt(self.region.alpha * self.region.omega_max))

    def to_dict(self) -> dict:
        return asdict(self)


def _state_scaling(n_axes: int, omega_s: float) -> np.ndarray:
    """``diag(1 (q), 1/omega_s (dq), omega_s (v))``: positions, rates, integrals."""
    return np.diag(np.concatenate([np.ones(n_axes), np.full(n_axes, 1 / omega_s),
                                   np.full(n_axes, omega_s)]))


def _channel_scaling(omega_s: float) -> np.ndarray:
    """:func:`_state_scaling` for ``[X; v]`` plus the effort filters (scaled like ``v``)."""
    return np.diag(np.concatenate([np.diag(_state_scaling(6, omega_s)), np.full(6, omega_s)]))


def coupling_groups(model: AvisModel) -> list[np.ndarray]:
    """Axes linked by off-diagonal stiffness or damping (connected components).

    With the default geometry: ``{x, phi_y}``, ``{y, phi_x}``, ``{z}``, ``{phi_z}``.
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


def design_noninteracting(model: AvisModel, spec: DesignSpec = DesignSpec()) -> GainSet:
    """Noninteracting gains: Eq. (18), (26) with ``F̄``, ``Ḡ`` from a structured LMI.

    After ``F = Δ^-1 (A* + F̄ S_a)`` each output obeys
    ``ddy_i = u_i + kappa_i e_i`` with ``u_i = -f_i0 y_i - f_i1 dy_i + g_i v_i``
    and ``kappa_i = K_ii / M_ii``: six ``(y_i, dy_i, v_i)`` chains. The LMI has
    ``Q`` and ``Z`` block-diagonal per axis (3x3 and 1x3 blocks, README "Theory"), so
    the gains are diagonal and decoupling is exact by construction. The effort
    output ``rho diag(K)^-1 U`` with ``U = K q + D dq + M u`` links the axes
    that the springs couple, so the LMI splits into independent groups
    (:func:`coupling_groups`); each group is solved for its own smallest
    ``gamma``, which also minimises the overall ``gamma = max``.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The pole region, the objective's weights, the solvers and the controller step.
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
                 "LMI noninteracting design (Eq. 18, 26), LMI with Q and Z "
                 "block-diagonal per axis; ground feedforward on")
    gs.certificate["gamma_synthesis"] = float(max(gammas.values()))
    gs.certificate["gamma_synthesis_per_group"] = {k: float(v) for k, v in gammas.items()}
    return gs


def design_its(model: AvisModel, spec: DesignSpec = DesignSpec(),
               include_reference: bool = False) -> GainSet:
    """ITS gains from LMI (34): full ``Q`` and ``Z`` on the coupled system, same weights and region.

    The plant, the weights and the pole region are block-diagonal over the
    coupling groups (:func:`coupling_groups`), so the LMI with a full 18x18
    ``Q`` and 6x18 ``Z`` splits into one LMI per group, with ``Q`` and ``Z``
    full within the group, at no loss: the diagonal blocks of any feasible
    ``(Q, Z)`` are feasible for the groups. Each group is solved for its own
    smallest ``gamma`` (as the noninteracting design), in a fraction of the
    time of the single problem.

    ``include_reference=True`` adds ``r`` to the disturbance ``d`` as the paper
    does; integral action then fixes ``T_rY(0) = I``, so ``gamma >= 1``.
    It is there to show that fact, not for use.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The pole region, the objective's weights, the solvers and the controller step.
    include_reference : bool
        Add the reference to the disturbance, as the paper does (see above).
    """
    ws, rho, a = spec.omega_s, spec.effort_weight, spec.effort_corner
    A, B, C = (np.array(x) for x in (model.A, model.B, model.C))
    Kd = np.diag(np.diag(model.K))
    Kdi = np.diag(1.0 / np.diag(model.K))
    Z6, I6 = np.zeros((6, 6)), np.eye(6)
    # state [X; v; zeta]: plant, integrators, effort filter zeta' = -a zeta + diag(K)^-1 U
    At = np.block([[A, np.zeros((12, 12))], [-C, Z6, Z6], [np.zeros((6, 18)), -a * I6]])
    Bt = np.vstack([B, Z6, Kdi])
    Bw = np.vstack([B @ Kd, Z6, Z6])
    if include_reference:
        Bw = np.hstack([Bw, np.vstack([np.zeros((12, 6)), I6, Z6])])
    Cz = np.block([[C, np.zeros((6, 12))], [np.zeros((6, 18)), -rho * a * I6]])
    Dz = np.vstack([Z6, rho * Kdi])
    T = _channel_scaling(ws)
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
        w = np.concatenate([grp, 6 + grp]) if include_reference else grp
        z = np.concatenate([grp, 6 + grp])
        res = hinf_state_feedback(
            Ah[np.ix_(xs, xs)], Buh[np.ix_(xs, grp)], Bwh[np.ix_(xs, w)], Czh[np.ix_(z, xs)],
            Dzh[np.ix_(z, grp)], spec.region.scaled(ws), spec.solver,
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
    return gs


#: Relative tolerance of "the LMI bound is not below the norm": both are computed to
#: about 1e-9 (solver tolerance, ab13dd's tol=1e-10), so 1e-7 is well above round-off.
BOUND_RTOL = 1e-7


def certify(model: AvisModel, gains: GainSet, spec: DesignSpec = DesignSpec(),
            lmi_design: bool = True, strict: bool = True) -> GainSet:
    """Re-check a gain set independently and store the figures in ``gains.certificate``.

    * closed-loop poles (eigenvalues of the 18-state loop) and pole-region test;
    * ``hinf``: H-infinity norm of :func:`performance_channel` by python-control
      (SLICOT ``ab13dd``), independent of any LMI;
    * for LMI designs, ``gamma_bound`` from the bounded-real-lemma analysis LMI
      on the rebuilt closed loop, which must not be below ``hinf``; a bound more
      than 1 % above it, or an analysis the solver cannot finish, is reported in
      ``notes`` (the norm stays the certified figure), not failed;
    * spectral radius of the sampled-data loop at ``spec.controller_step``;
    * decoupling: worst off-diagonal/diagonal magnitude over 0.01-1000 Hz, for
      ``r -> Y`` and ``q_b -> Y`` with and without feedforward, refined at each
      peak (:func:`cosim.design.closedloop.worst_decoupling`).

    With ``strict`` a failed check raises :class:`CertificationError`.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    spec : DesignSpec
        The pole region, the objective's weights, the solvers and the controller step.
    lmi_design : bool
        An LMI design (its analysis bound is checked, its pole region enforced).
    strict : bool
        Raise :class:`CertificationError` for a wrong or unstable result.
    """
    cl = closed_loop(model, gains)
    poles = np.linalg.eigvals(cl.A)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    stable = bool(np.all(poles.real < 0))
    in_region = bool(np.all(spec.region.contains(poles)))
    Ap, Bw, Cz = performance_channel(model, gains, spec.effort_weight, spec.effort_corner)
    hinf = float(control.norm(control.ss(Ap, Bw, Cz, 0), p="inf", tol=1e-10,
                                method="slycot")) \
        if stable else float("inf")
    sm = sampled_margins(model, gains, spec.controller_step) if stable else None
    cl_nf = closed_loop(model, gains, feedforward=False)
    band = DECOUPLING_BAND_HZ
    dec_r = worst_decoupling(cl.A, cl.Br, cl.Cy, band=band)[0]
    dec_g = worst_decoupling(*cl.ground_ss(), band=band)[0]
    dec_gn = worst_decoupling(*cl_nf.ground_ss(), band=band)[0]
    cert = gains.certificate
    cert.update({
        "hinf": hinf,
        "poles": [[float(p.real), float(p.imag)] for p in poles],
        "stable": stable,
        "in_pole_region": in_region,
        "pole_region_margins": spec.region.margins(poles),
        "controller_step": spec.controller_step,
        "controller_delay_steps": CONTROLLER_DELAY,
        **({} if sm is None else sm.to_dict()),
        "decoupling_r_to_Y": dec_r,
        "decoupling_ground_to_Y_feedforward": dec_g,
        "decoupling_ground_to_Y_no_feedforward": dec_gn,
    })
    problems = []       # a wrong or unstable result: raised when strict
    misses = []         # a target the set does not meet: reported, never raised
    if not stable:
        problems.append("closed loop unstable")
    if sm is not None and sm.spectral_radius >= 1.0:
        problems.append(f"sampled loop unstable at h = {spec.controller_step:g} s with the "
                        f"controller's delay (spectral radius {sm.spectral_radius:.6f})")
    elif sm is not None:
        if sm.delay_margin_steps < DELAY_MARGIN_TARGET:
            misses.append(f"delay margin {sm.delay_margin_steps} steps at h = "
                          f"{spec.controller_step:g} s, below the target of "
                          f"{DELAY_MARGIN_TARGET}")
        lo, hi = sm.gain_margin
        if not (lo <= GAIN_MARGIN_TARGET[0] and hi >= GAIN_MARGIN_TARGET[1]):
            misses.append(f"gain margin ({lo:.3g}, {hi:.3g}) does not cover the target "
                          f"{GAIN_MARGIN_TARGET}")
    if stable and not in_region:
        (problems if lmi_design else misses).append(
            "poles outside the region (worst margins: " + ", ".join(
                f"{k} {v:.3g}" for k, v in cert["pole_region_margins"].items()) + ")")
    notes = []          # about the analysis, not the gain set: never a failed check
    if lmi_design and stable:
        # The bounded-real-lemma bound cross-checks the norm. It is an upper bound by
        # construction, so only a bound below the norm is wrong; a loose bound, or an
        # analysis the solver cannot finish (fast pole regions scale it badly), leaves
        # the norm computed by ab13dd as the certified figure.
        T = _channel_scaling(spec.omega_s)
        try:
            gb = hinf_analysis(*time_scaled(Ap, Bw, Cz, T, spec.omega_s),
                               options=spec.certify_solver,
                               what=f"{gains.name}: bounded-real-lemma analysis")
        except DesignError as exc:
            gb = None
            notes.append(f"no LMI bound: {exc}; the certified figure is the norm "
                         f"{hinf:.9g} (ab13dd)")
        if gb is not None:
            gains.gamma_bound = gb
            cert["gamma_bound_rel_gap"] = (gb - hinf) / hinf
            if gb < hinf * (1 - BOUND_RTOL):
                problems.append(f"LMI bound {gb:.9g} below the true norm {hinf:.9g}")
            elif gb > 1.01 * hinf:
                notes.append(f"LMI bound {gb:.9g} is {100 * (gb / hinf - 1):.2g} % above the "
                             f"norm {hinf:.9g}: a valid but loose bound; the norm is the "
                             "certified figure")
    if problems and strict:
        raise CertificationError(f"gain set {gains.name!r} failed certification: "
                                 + "; ".join(problems))
    cert["failed_checks"] = problems + misses
    cert["notes"] = notes
    cert["certified"] = not (problems or misses)
    return gains


def design_all(model: AvisModel | None = None, spec: DesignSpec = DesignSpec()):
    """Design and certify the four gain sets.

    Returns ``(gain_sets, timings)``; ``timings`` holds the wall time [s] of
    each LMI design, of the certification of all four sets, and their
    ``"total"``.

    Parameters
    ----------
    model : AvisModel, optional
        The table (default: Table 1).
    spec : DesignSpec
        The pole region, the objective's weights, the solvers and the controller step.
    """
    model = AvisModel() if model is None else model
    timings = {}
    t0 = time.perf_counter()
    ni = design_noninteracting(model, spec)
    t1 = time.perf_counter()
    its = design_its(model, spec)
    t2 = time.perf_counter()
    sets = [certify(model, ni, spec), certify(model, its, spec),
            certify(model, paper_noninteracting(), spec, lmi_design=False, strict=False),
            certify(model, paper_its(), spec, lmi_design=False, strict=False)]
    t3 = time.perf_counter()
    timings.update({"noninteracting": t1 - t0, "its": t2 - t1, "certification": t3 - t2,
                    "total": t3 - t0})
    return sets, timings
