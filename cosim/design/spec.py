"""What a design optimises and must satisfy: the specification shared by every design."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..core.errors import ParameterError
from .defaults import (
    CONTROLLER_DELAY,
    CONTROLLER_STEP,
    EFFORT_CORNER_HZ,
    EFFORT_LIMIT,
    EFFORT_WEIGHT,
    ISOLATION_BAND_HZ,
    MARGIN_DECAY,
    MAX_STEP_TARGET,
    REFERENCE_FORCE_LIMIT,
    REFERENCE_SETTLING_TIME,
    REFERENCE_STEP,
)
from .lmi import PoleRegion, SolverOptions

__all__ = ["DesignSpec", "DEFAULT_SPEC"]


@dataclass(frozen=True)
class DesignSpec:
    """What the designs optimise and must satisfy.

    Parameters
    ----------
    region : PoleRegion
        Closed-loop pole region: decay rate and damping of every pole of the
        sampled loop (discrete design) or of the continuous loop (ITS LMI, which also
        keeps its poles in the disc ``omega_max``).
    effort_weight : float
        ``rho`` in ``z = [Y; rho W(s) diag(K)^-1 U]``, the performance channel of the
        ITS LMI and of the ``hinf`` figures.
    solver : SolverOptions
        cvxpy solver, tolerance and strictness margin of the synthesis LMIs.
    controller_step : float
        Sample time ``h`` [s] of the controller FMU: the discrete design is made for
        it and every set is certified at it.
    certify_solver : SolverOptions
        Solver of the analysis LMI behind ``gamma_bound``; Clarabel by default
        whatever the synthesis used, since the 1 % test needs its accuracy.
    effort_corner_hz : float
        Corner [Hz] of the high-pass ``W(s) = s / (s + a)``, ``a = 2 pi f``, on
        the effort: the static force that integral action must supply against a
        constant disturbance is the same for every design, so it is not weighed.
    delay_steps : int
        Steps ``N`` from a sample to the force it gives, in the loop designed and
        certified: 1 is the controller FMU's own computation delay; more adds a
        communication delay the design must live with.
    effort_limit : float
        Discrete design: largest generalised force of an axis after an ideal step of
        its own ground coordinate, in units of the static spring force of the step.
    isolation_band_hz : (float, float)
        Discrete design: band over which the mean transmissibility (dB) is minimised.
    margin_decay : float
        Decay rate [rad/s] the sampled loop must keep at its margins (one more step
        of delay; actuator gains 0.5 and 2), so that they hold with room.
    max_step_target : float
        The designs must meet the margin targets at every step up to
        :attr:`cover_step` ``= max(controller_step, max_step_target)`` [s], so that
        the certificate's ``max_step`` reaches it.
    reference_step : float
        Size of the positioning step [m or rad] the reference requirements are stated
        for (the bench's ``[settling] step``).
    reference_force_limit : float
        Discrete design: largest actuator force [N] (``Ba⁺`` times the generalised
        forces, as the controller FMU maps them) during a reference step of
        ``reference_step`` on any axis, the other axes held at theirs, as the
        bench's positioning steps come; ``inf``: no limit. Only its ratio to
        ``reference_step`` matters.
    reference_settling_time : float
        Discrete design: longest 2 % settling time of such a step [s]; ``inf``: none.
    """

    region: PoleRegion = field(default_factory=PoleRegion)
    effort_weight: float = EFFORT_WEIGHT
    solver: SolverOptions = field(default_factory=SolverOptions)
    controller_step: float = CONTROLLER_STEP
    certify_solver: SolverOptions = field(default_factory=SolverOptions)
    effort_corner_hz: float = EFFORT_CORNER_HZ
    delay_steps: int = CONTROLLER_DELAY
    effort_limit: float = EFFORT_LIMIT
    isolation_band_hz: tuple = ISOLATION_BAND_HZ
    margin_decay: float = MARGIN_DECAY
    max_step_target: float = MAX_STEP_TARGET
    reference_step: float = REFERENCE_STEP
    reference_force_limit: float = REFERENCE_FORCE_LIMIT
    reference_settling_time: float = REFERENCE_SETTLING_TIME

    def __post_init__(self):
        for name in ("effort_weight", "controller_step", "effort_corner_hz", "effort_limit",
                     "max_step_target", "reference_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be positive, got {v!r}")
        for name in ("reference_force_limit", "reference_settling_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0):
                raise ParameterError(f"{name} must be positive (inf: no limit), got {v!r}")
        if not (isinstance(self.margin_decay, (int, float)) and np.isfinite(self.margin_decay)
                and 0 <= self.margin_decay < self.region.alpha):
            raise ParameterError(f"margin_decay must be in [0, alpha = {self.region.alpha:g}) "
                                 f"[rad/s], got {self.margin_decay!r}")
        if isinstance(self.delay_steps, bool) or int(self.delay_steps) != self.delay_steps \
                or self.delay_steps < 1:
            raise ParameterError(f"delay_steps must be an integer >= 1 (the controller FMU "
                                 f"has one step of computation delay), got "
                                 f"{self.delay_steps!r}")
        object.__setattr__(self, "delay_steps", int(self.delay_steps))
        band = tuple(float(x) for x in self.isolation_band_hz)
        if len(band) != 2 or not (0 < band[0] < band[1] and np.isfinite(band[1])):
            raise ParameterError(f"isolation_band_hz must be (low, high) with 0 < low < high "
                                 f"[Hz], got {self.isolation_band_hz!r}")
        object.__setattr__(self, "isolation_band_hz", band)

    @property
    def cover_step(self) -> float:
        """The step [s] up to which the margin targets must hold."""
        return max(self.controller_step, self.max_step_target)

    @property
    def cover_steps(self) -> tuple:
        """Steps [s] above the controller step at which the designs check the targets: up
        to :attr:`cover_step` a factor 2^(1/4) apart at most (empty if it is the step)."""
        h, top = self.controller_step, self.cover_step
        if top <= h * (1 + 1e-12):
            return ()
        n = int(np.ceil(4 * np.log2(top / h)))
        return tuple(float(x) for x in np.geomspace(h, top, n + 1)[1:])

    @property
    def effort_corner(self) -> float:
        """``a`` of the effort weight ``W(s) = s / (s + a)`` [rad/s]."""
        return 2 * np.pi * self.effort_corner_hz

    @property
    def omega_s(self) -> float:
        """Time scale of the unit-free LMI coordinates [rad/s]."""
        return float(np.sqrt(self.region.alpha * self.region.omega_max))

    def replace(self, **changes) -> DesignSpec:
        """A copy with some fields changed (validated again)."""
        import dataclasses
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


#: The default specification (a frozen value, shared as the default argument).
DEFAULT_SPEC = DesignSpec()
