"""Independent certification of a gain set: poles, norms, sampled-loop margins, decoupling."""

from __future__ import annotations

import control
import numpy as np

from ..core.errors import CertificationError, DesignError
from ..core.gains import GainSet
from ..core.model import AvisModel
from .closedloop import closed_loop, performance_channel, time_scaled, worst_decoupling
from .continuous import channel_scaling
from .defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
from .lmi import hinf_analysis
from .margins import SampledMargins, step_limits
from .positioning import reference_steps
from .sampled import delay_margin_steps, gain_margin
from .sampled_response import (
    SampledSystem,
    lever_arms,
    sampled_poles,
    sampled_system,
    worst_sampled_decoupling,
)
from .spec import DEFAULT_SPEC, DesignSpec

__all__ = ["certify", "DECOUPLING_BAND_HZ", "BOUND_RTOL", "sampled_channel", "NORMALISATION",
           "decoupled_parts"]

#: Band over which the continuous loop's decoupling figures are evaluated [Hz].
DECOUPLING_BAND_HZ = (0.01, 1000.0)
#: Upper end of the band of the sampled-loop "below 100 Hz" decoupling figures [Hz].
DECOUPLING_LIMIT_HZ = 100.0

#: Relative tolerance of "the LMI bound is not below the norm": both are computed to
#: about 1e-9 (solver tolerance, ab13dd's tol=1e-10), so 1e-7 is well above round-off.
BOUND_RTOL = 1e-7
#: What ``max_step`` and ``stability_step`` are, stored with them in gains.json.
MAX_STEP_MEANING = ("the controller FMU refuses a step above max_step: the largest step up "
                    "to which every step keeps a delay margin of 1 step and a gain margin "
                    "covering 0.5..2, still decaying at max_step_margin_decay [rad/s]; "
                    "stability_step is the edge of stability, for information")
#: Largest extra delay [steps] the certificate tries: a loop stable with it has a delay
#: margin of at least this (``delay_margin_capped``); the search grows as its cube.
DELAY_MARGIN_CAP = 10
#: Relative tolerance of the sampled pole-region test (round-off of the eigenvalues).
REGION_RTOL = 1e-6

#: How the decoupling figures are made unit-free (stored with them in gains.json).
NORMALISATION = ("every pose-like input and output in metres: rotations times their lever "
                 "arm, the radius of gyration sqrt(J_ii/m) (decoupling_lever_arms); the "
                 "ratio is then |H_ij| L_i / (|H_jj| L_j), worst over i != j, j and frequency")


def sampled_channel(sys: SampledSystem, model: AvisModel, effort_weight: float,
                    effort_corner: float):
    """Discrete-time channel from ground steps at the samples to ``[Y; rho W diag(K)^-1 U]``.

    The ground pose is held between samples (``v_b = 0``: every change is an ideal
    step, whose damper impulse the plant's step map carries) and ``W`` is the
    high-pass ``s / (s + a)`` discretised exactly for the held force. Build ``sys``
    without the feedforward. Returns ``(A, B, C)`` at step ``sys.h``.

    Parameters
    ----------
    sys : SampledSystem
        The loop (feedforward off).
    model : AvisModel
        The table.
    effort_weight : float
        ``rho``.
    effort_corner : float
        ``a`` [rad/s].
    """
    n = sys.A.shape[0]
    Kdi = np.diag(1.0 / np.diag(model.K))
    p = np.exp(-effort_corner * sys.h)
    A = np.block([[sys.A, np.zeros((n, 6))], [(1 - p) * Kdi @ sys.Cu, p * np.eye(6)]])
    B = np.vstack([sys.Bq, np.zeros((6, 6))])
    C = np.block([[sys.Cy, np.zeros((6, 6))],
                  [effort_weight * Kdi @ sys.Cu, -effort_weight * np.eye(6)]])
    return A, B, C


def _norm(A, B, C, discrete: bool = False) -> float:
    """H-infinity norm by SLICOT ab13dd (continuous); a discrete system goes through the
    bilinear map ``z = (1 + s) / (1 - s)``, which takes the unit circle onto the imaginary
    axis and keeps the norm (ab13dd's discrete mode misses the peak of a system with poles
    at the origin, such as the ground-pose states of the sampled loop)."""
    if discrete:
        n = A.shape[0]
        Mi = np.linalg.inv(A + np.eye(n))
        A, B, C, D = Mi @ (A - np.eye(n)), np.sqrt(2) * Mi @ B, np.sqrt(2) * C @ Mi, \
            -C @ Mi @ B
    else:
        D = np.zeros((C.shape[0], B.shape[1]))
    return float(control.norm(control.ss(A, B, C, D), p="inf", tol=1e-10, method="slycot"))


def _continuous(model, gains, spec, cert, arms):
    """Poles, region, norm and decoupling of the continuous loop; returns stability."""
    cl = closed_loop(model, gains)
    poles = np.linalg.eigvals(cl.A)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    stable = bool(np.all(poles.real < 0))
    Ap, Bw, Cz = performance_channel(model, gains, spec.effort_weight, spec.effort_corner)
    L, Li = np.diag(arms), np.diag(1.0 / arms)
    cl_nf = closed_loop(model, gains, feedforward=False)
    band = DECOUPLING_BAND_HZ

    def dec(loop, ground):
        A, B, C, D = loop.ground_ss() if ground else (loop.A, loop.Br, loop.Cy, None)
        return worst_decoupling(A, B @ Li, L @ C, None if D is None else L @ D @ Li,
                                band=band)[0]

    cert.update({
        "hinf": _norm(Ap, Bw, Cz) if stable else float("inf"),
        "poles": [[float(p.real), float(p.imag)] for p in poles],
        "stable": stable,
        "in_pole_region": bool(np.all(spec.region.contains(poles))),
        "pole_region_margins": spec.region.margins(poles),
        "decoupling_r_to_Y": dec(cl, False),
        "decoupling_ground_to_Y_feedforward": dec(cl, True),
        "decoupling_ground_to_Y_no_feedforward": dec(cl_nf, True),
    })
    return stable, (Ap, Bw, Cz)


def _sampled(model, gains, spec, cert, arms):
    """Margins, poles, norm and decoupling of the loop as co-simulated."""
    h, N = spec.controller_step, spec.delay_steps
    sys = sampled_system(model, gains, h, N)
    sys_nf = sampled_system(model, gains, h, N, feedforward=False)
    z, decay, damping = sampled_poles(sys)
    rho = float(np.max(np.abs(z)))
    max_step, stability_step = step_limits(model, gains, N, spec.margin_decay)
    cert.update({"controller_step": h, "controller_delay_steps": N,
                 "sampled_spectral_radius": rho,
                 "sampled_pole_region": {"decay": decay, "damping": damping},
                 "in_sampled_pole_region": bool(
                     rho < 1 and decay >= spec.region.alpha * (1 - REGION_RTOL)
                     and damping >= spec.region.zeta_min * (1 - REGION_RTOL)),
                 # always there: the controller FMU refuses steps above max_step
                 "max_step": max_step, "stability_step": stability_step,
                 "max_step_margin_decay": float(spec.margin_decay),
                 "max_step_meaning": MAX_STEP_MEANING})
    if rho >= 1.0:
        return None
    dm = delay_margin_steps(model, gains, h, N, max_extra=DELAY_MARGIN_CAP)
    sm = SampledMargins(h, N, rho, dm, gain_margin(model, gains, h, N), max_step,
                        stability_step, float(spec.margin_decay))
    cert.update(sm.to_dict())
    cert["delay_margin_capped"] = dm == DELAY_MARGIN_CAP
    nyq = 0.5 / h
    lim = min(DECOUPLING_LIMIT_HZ, nyq)
    for key, s, channel in (("r_to_Y", sys, "r"), ("ground_to_Y_feedforward", sys, "ground"),
                            ("ground_to_Y_no_feedforward", sys_nf, "ground")):
        worst, f = worst_sampled_decoupling(s, arms, channel, nyq, n=300, peaks=3)
        cert[f"decoupling_{key}_sampled"] = worst
        cert[f"decoupling_{key}_sampled_at_hz"] = f
        cert[f"decoupling_{key}_sampled_below_{DECOUPLING_LIMIT_HZ:g}Hz"] = \
            worst if f <= lim else \
            worst_sampled_decoupling(s, arms, channel, lim, n=300, peaks=3)[0]
    cert["hinf_sampled"] = _norm(*sampled_channel(sys_nf, model, spec.effort_weight,
                                                  spec.effort_corner), discrete=True)
    steps = reference_steps(model, gains, h, N, spec.reference_step)
    cert.update(steps.to_dict())
    cert["reference_force_limit"] = spec.reference_force_limit
    cert["reference_settling_time_limit"] = spec.reference_settling_time
    return sm


def _reference_misses(cert) -> list[str]:
    """The positioning requirements the sampled loop misses, in words."""
    out = []
    step, axes = cert["reference_step"], ("x", "y", "z", "phi_x", "phi_y", "phi_z")
    force = np.array(cert["reference_peak_force_per_axis"])
    if force.max() > cert["reference_force_limit"]:
        i = int(np.argmax(force))
        out.append(f"a reference step of {step:g} on {axes[i]} asks {force[i]:.1f} N of an "
                   f"actuator, above the limit of {cert['reference_force_limit']:g} N")
    ts = np.array(cert["reference_settling_time_per_axis"])
    if ts.max() > cert["reference_settling_time_limit"]:
        i = int(np.argmax(ts))
        out.append(f"a reference step on {axes[i]} settles in {ts[i]:.3g} s, above the limit "
                   f"of {cert['reference_settling_time_limit']:g} s")
    return out


def certify(model: AvisModel, gains: GainSet, spec: DesignSpec = DEFAULT_SPEC,
            lmi_design: bool = True, strict: bool = True) -> GainSet:
    """Re-check a gain set independently and store the figures in ``gains.certificate``.

    Continuous loop: its 18 poles and the s-plane region test; ``hinf``, the
    H-infinity norm of :func:`~cosim.design.closedloop.performance_channel` by
    python-control (SLICOT ``ab13dd``); for an LMI design (``gamma_synthesis``
    set) ``gamma_bound``, the bounded-real-lemma analysis LMI on the rebuilt loop,
    which must not be below ``hinf`` (a bound more than 1 % above it, or an
    analysis the solver cannot finish, is a note).

    The loop as co-simulated (:func:`~cosim.design.sampled_response.sampled_system`,
    at ``spec.controller_step`` with ``spec.delay_steps``): spectral radius, the
    decay and equivalent damping of its poles, ``hinf_sampled`` (ab13dd on
    :func:`sampled_channel`), the margins and ``max_step``
    (:func:`~cosim.design.margins.step_limits`; both are there even when the
    loop is unstable at ``h``, so the FMU never runs a step above them); the bench's
    positioning steps of ``spec.reference_step``
    (:func:`~cosim.design.positioning.reference_steps`): the peak actuator force and
    the settling time per axis, failed checks above ``spec.reference_force_limit`` or
    ``spec.reference_settling_time``.

    Decoupling, unit-normalised (:data:`NORMALISATION`): the continuous loop over
    0.01-1000 Hz, the sampled loop up to the Nyquist frequency and below 100 Hz, for
    ``r -> Y`` and ``q_b -> Y`` with and without feedforward.

    A set designed on the sampled loop (``design_method`` ``"discrete"``) is judged
    by its sampled poles; the others by their continuous poles. With ``strict``, a
    wrong or unstable result raises :class:`CertificationError`: an unstable
    continuous loop, an LMI bound below the norm, and for a set designed on the
    sampled loop an unstable sampled loop or poles outside its region. A target
    missed (margins, region of a set not designed for it, a continuous design
    unstable when sampled) is a failed check, reported.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    spec : DesignSpec
        The pole region, the objective's weights, the solvers, the step and its delay.
    lmi_design : bool
        One of our designs (its region is a design target), not a preset.
    strict : bool
        Raise :class:`CertificationError` for a wrong or unstable result.
    """
    cert = gains.certificate
    arms = lever_arms(model)
    discrete = cert.get("design_method") == "discrete"
    stable, channel = _continuous(model, gains, spec, cert, arms)
    cert["decoupling_lever_arms"] = [float(x) for x in arms]
    cert["decoupling_normalisation"] = NORMALISATION
    sm = _sampled(model, gains, spec, cert, arms)
    problems, misses = [], []
    h, N = spec.controller_step, spec.delay_steps
    if not stable:
        problems.append("closed loop unstable")
    if sm is None:
        (problems if discrete else misses).append(
            f"sampled loop unstable at h = {h:g} s with {N} step(s) of delay (spectral "
            f"radius {cert['sampled_spectral_radius']:.6f})")
    else:
        if sm.delay_margin_steps < DELAY_MARGIN_TARGET:
            misses.append(f"delay margin {sm.delay_margin_steps} steps at h = {h:g} s, "
                          f"below the target of {DELAY_MARGIN_TARGET}")
        lo, hi = sm.gain_margin
        if not (lo <= GAIN_MARGIN_TARGET[0] and hi >= GAIN_MARGIN_TARGET[1]):
            misses.append(f"gain margin ({lo:.3g}, {hi:.3g}) does not cover the target "
                          f"{GAIN_MARGIN_TARGET}")
        if sm.max_step < h:
            misses.append(f"the margin targets do not hold up to h = {h:g} s: max_step "
                          f"{sm.max_step:.4g} s")
        misses += _reference_misses(cert)
    if discrete:
        if sm is not None and not cert["in_sampled_pole_region"]:
            pr = cert["sampled_pole_region"]
            problems.append(f"sampled poles outside the region (slowest decay "
                            f"{pr['decay']:.6g} rad/s, least damping {pr['damping']:.6g})")
    elif stable and not cert["in_pole_region"]:
        (problems if lmi_design else misses).append(
            "poles outside the region (worst margins: " + ", ".join(
                f"{k} {v:.3g}" for k, v in cert["pole_region_margins"].items()) + ")")
    notes = []          # about the analysis, not the gain set: never a failed check
    if lmi_design and stable and cert.get("gamma_synthesis") is not None:
        _bound(gains, spec, channel, problems, notes)
    if problems and strict:
        raise CertificationError(f"gain set {gains.name!r} failed certification: "
                                 + "; ".join(problems))
    cert["failed_checks"] = problems + misses
    cert["notes"] = notes
    cert["certified"] = not (problems or misses)
    return gains


def decoupled_parts(A, B, C) -> list[tuple]:
    """Index sets ``(states, inputs, outputs)`` of the independent parts of ``(A, B, C)``.

    States are linked by a nonzero of ``A``, by an input that drives both, or by an
    output that reads both; each connected set, with the inputs and outputs that touch
    it, is a subsystem, and the H-infinity norm is the largest of theirs. Exact zeros
    only (a gain set designed per coupling group has them).

    Parameters
    ----------
    A, B, C : numpy.ndarray
        The state space.
    """
    n = A.shape[0]
    link = (A != 0) | (A.T != 0)
    for M in (B.T, C):
        for row in M != 0:
            idx = np.flatnonzero(row)
            link[np.ix_(idx, idx)] = True
    label = -np.ones(n, int)
    for start in range(n):
        if label[start] >= 0:
            continue
        stack = [start]
        while stack:
            i = stack.pop()
            if label[i] < 0:
                label[i] = start
                stack.extend(np.flatnonzero(link[i] & (label < 0)).tolist())
    parts = []
    for lab in np.unique(label):
        x = np.flatnonzero(label == lab)
        w = np.flatnonzero((B[x] != 0).any(axis=0))
        z = np.flatnonzero((C[:, x] != 0).any(axis=1))
        if w.size and z.size:
            parts.append((x, w, z))
    return parts


def _bound(gains, spec, channel, problems, notes):
    """The bounded-real-lemma bound cross-checks the norm (an LMI design's claim)."""
    # An upper bound by construction, so only a bound below the norm is wrong; a loose
    # bound, or an analysis the solver cannot finish (fast pole regions scale it badly),
    # leaves the norm computed by ab13dd as the certified figure. The loop of a set
    # designed per coupling group splits into independent parts: one small LMI each.
    hinf = gains.certificate["hinf"]
    ws = spec.omega_s
    A, B, C = time_scaled(*channel, channel_scaling(ws), ws)
    try:
        gb = max(hinf_analysis(A[np.ix_(x, x)], B[np.ix_(x, w)], C[np.ix_(z, x)],
                               options=spec.certify_solver,
                               what=f"{gains.name}: bounded-real-lemma analysis")
                 for x, w, z in decoupled_parts(A, B, C))
    except DesignError as exc:
        notes.append(f"no LMI bound: {exc}; the certified figure is the norm "
                     f"{hinf:.9g} (ab13dd)")
        return
    gains.gamma_bound = gb
    gains.certificate["gamma_bound_rel_gap"] = (gb - hinf) / hinf
    if gb < hinf * (1 - BOUND_RTOL):
        problems.append(f"LMI bound {gb:.9g} below the true norm {hinf:.9g}")
    elif gb > 1.01 * hinf:
        notes.append(f"LMI bound {gb:.9g} is {100 * (gb / hinf - 1):.2g} % above the "
                     f"norm {hinf:.9g}: a valid but loose bound; the norm is the "
                     "certified figure")
