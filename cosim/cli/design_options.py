"""The design options of the command line (``cosim design``, ``cosim demo``): docs/design.md."""

from __future__ import annotations

import argparse

from ..design.defaults import (
    ALPHA,
    CONTROLLER_DELAY,
    CONTROLLER_STEP,
    EFFORT_CORNER_HZ,
    EFFORT_LIMIT,
    EFFORT_WEIGHT,
    MAX_STEP_TARGET,
    OMEGA_MAX,
    REFERENCE_FORCE_LIMIT,
    REFERENCE_SETTLING_TIME,
    REFERENCE_STEP,
    ZETA_MIN,
)
from .argtypes import LIMIT, POSITIVE, POSITIVE_INT

__all__ = ["add_design_options"]


def add_design_options(p: argparse.ArgumentParser) -> None:
    """Add the design options, in their own group, to ``p``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    g = p.add_argument_group("design (docs/design.md)")
    g.add_argument("--alpha", type=float, default=ALPHA,
                   help=f"pole region: minimum decay rate of every pole, Re s <= -alpha "
                        f"[rad/s], of the sampled loop as s = ln(z)/h (default {ALPHA:g})")
    g.add_argument("--omega-max", type=float, default=OMEGA_MAX,
                   help=f"pole region of the ITS LMI (continuous): disc radius, |s| <= "
                        f"omega_max [rad/s], narrowed to the controller step if needed "
                        f"(default {OMEGA_MAX:g})")
    g.add_argument("--zeta-min", type=float, default=ZETA_MIN,
                   help=f"pole region: minimum damping ratio of every pole (of the sampled "
                        f"loop: every pole that does not decay e-fold per step) (default "
                        f"{ZETA_MIN:g})")
    g.add_argument("--effort-limit", type=POSITIVE, default=EFFORT_LIMIT, metavar="RATIO",
                   help="noninteracting design: largest force of an axis after an ideal "
                        "step of its own ground, in units of the step's static spring force "
                        f"(default {EFFORT_LIMIT:g})")
    g.add_argument("--effort-weight", type=float, default=EFFORT_WEIGHT,
                   help="rho, weight on the transient actuator effort W(s) diag(K)^-1 U in "
                        f"the ITS LMI's L2-gain objective and the hinf figures (default "
                        f"{EFFORT_WEIGHT:g})")
    g.add_argument("--effort-corner", type=float, default=EFFORT_CORNER_HZ, metavar="HZ",
                   help="corner of the high-pass W(s) = s/(s+a) on the effort: the static "
                        "force integral action needs is not weighed (default "
                        f"{EFFORT_CORNER_HZ:g} Hz)")
    g.add_argument("--controller-step", type=float, default=CONTROLLER_STEP,
                   help="controller sample time h [s] the noninteracting set is designed "
                        "for and every set is certified at (margins, max_step) (default "
                        f"{CONTROLLER_STEP:g})")
    g.add_argument("--delay-steps", type=POSITIVE_INT, default=CONTROLLER_DELAY, metavar="N",
                   help="steps from a sample to its force in the loop designed and "
                        "certified: 1 is the controller FMU's own computation delay, more "
                        f"adds a communication delay (default {CONTROLLER_DELAY})")
    g.add_argument("--max-step-target", type=POSITIVE, default=MAX_STEP_TARGET, metavar="S",
                   help="the designs also meet their margin targets at every step up to this "
                        "one [s] (if longer than the controller step), so that the FMUs' "
                        f"max_step reaches it (default {MAX_STEP_TARGET:g})")
    g.add_argument("--reference-force-limit", type=LIMIT, default=REFERENCE_FORCE_LIMIT,
                   metavar="N",
                   help="noninteracting design: largest actuator force [N] during a "
                        "positioning step of --reference-step on any axis, the earlier axes "
                        "held at theirs as the bench steps them (inf: no limit; the design "
                        "keeps 0.5 %% of it free for sensor noise) (default "
                        f"{REFERENCE_FORCE_LIMIT:g}, the bench's [force] limit_N)")
    g.add_argument("--reference-step", type=POSITIVE, default=REFERENCE_STEP, metavar="SIZE",
                   help="size of that positioning step [m or rad]; the loop is linear, so "
                        "only the ratio of the force limit to it matters (default "
                        f"{REFERENCE_STEP:g}, the bench's [settling] step)")
    g.add_argument("--reference-settling-time", type=LIMIT, default=REFERENCE_SETTLING_TIME,
                   metavar="S",
                   help="noninteracting design: longest 2 %% settling time of that step [s] "
                        f"(inf: no limit) (default {REFERENCE_SETTLING_TIME:g}, the bench's "
                        "[settling] max_time_s)")
