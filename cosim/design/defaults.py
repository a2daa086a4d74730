"""Design defaults shared by the LMI design, the command line and the reports (numpy-free)."""

from ..core.parameters import CONTROLLER_STEP

__all__ = ["CONTROLLER_STEP", "EFFORT_WEIGHT", "EFFORT_CORNER_HZ", "DELAY_MARGIN_TARGET",
           "GAIN_MARGIN_TARGET", "ALPHA", "OMEGA_MAX", "ZETA_MIN"]

#: Default pole region: decay rate ``Re s <= -ALPHA`` [rad/s], disc ``|s| <= OMEGA_MAX``
#: [rad/s] and damping ratio ``>= ZETA_MIN`` of every closed-loop pole.
ALPHA = 15.0
OMEGA_MAX = 800.0
ZETA_MIN = 0.7

#: Default effort weight ``rho`` of the performance channel.
EFFORT_WEIGHT = 0.002
#: Default corner of the effort high-pass [Hz]: the bottom of the VC band.
EFFORT_CORNER_HZ = 1.0
#: Margins every LMI design must have at its controller step, with the controller's
#: own delay: extra communication delay [steps], and uniform actuator-gain range.
DELAY_MARGIN_TARGET = 1
GAIN_MARGIN_TARGET = (0.5, 2.0)
