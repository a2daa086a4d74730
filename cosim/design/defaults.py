"""Design defaults shared by the LMI design, the command line and the reports (numpy-free)."""

from ..core.parameters import CONTROLLER_STEP

__all__ = ["CONTROLLER_STEP", "CONTROLLER_DELAY", "EFFORT_WEIGHT", "EFFORT_CORNER_HZ",
           "EFFORT_LIMIT", "ISOLATION_BAND_HZ", "MARGIN_DECAY", "MAX_STEP_TARGET",
           "DELAY_MARGIN_TARGET",
           "GAIN_MARGIN_TARGET", "GAIN_PROBES", "FAST_POLE_RADIUS", "ALPHA", "OMEGA_MAX",
           "ZETA_MIN", "REFERENCE_STEP", "REFERENCE_FORCE_LIMIT", "REFERENCE_SETTLING_TIME",
           "REFERENCE_SETTLING_BAND", "REFERENCE_SPACING", "REFERENCE_FORCE_ROOM"]

#: Steps of computation delay of the controller FMU: its forces over
#: ``[t_k, t_k+1)`` come from its inputs at ``t_k-1``. The default delay a design
#: is made and certified for.
CONTROLLER_DELAY = 1

#: Default pole region: decay rate ``Re s <= -ALPHA`` [rad/s] and damping ratio
#: ``>= ZETA_MIN`` of every closed-loop pole (of the sampled loop, as
#: ``s = ln(z) / h``, for the discrete design); the disc ``|s| <= OMEGA_MAX``
#: [rad/s] bounds the continuous-time LMI designs (the ITS) only.
ALPHA = 15.0
OMEGA_MAX = 800.0
ZETA_MIN = 0.7

#: Poles of a sampled loop inside this radius decay at least e-fold per step: they are
#: over within the controller's own delay, so the damping requirement exempts them
#: (their equivalent damping, at up to the Nyquist frequency, means no visible ringing).
#: The decay requirement holds for every pole.
FAST_POLE_RADIUS = 0.36787944117144233

#: Default effort weight ``rho`` of the performance channel.
EFFORT_WEIGHT = 0.002
#: Default corner of the effort high-pass [Hz]: the bottom of the VC band.
EFFORT_CORNER_HZ = 1.0
#: Default effort limit of the discrete design: the peak generalised force of an axis
#: after an ideal step of its own ground coordinate, in units of the static spring
#: force of that step (``K_ii`` times the step).
EFFORT_LIMIT = 8.0
#: Band over which the discrete design averages the isolation (dB) [Hz].
ISOLATION_BAND_HZ = (1.0, 100.0)
#: Decay rate [rad/s] the sampled loop must keep at its margins (one more step of
#: delay, the ends of the gain range): margins with room, not at the edge.
MARGIN_DECAY = 1.0
#: Step [s] up to which a design must also meet its margin targets (when it is longer than
#: the controller step): the controller may be run, or compared, at up to twice the
#: default step (the demo compares 0.5, 0.25 and 0.125 ms).
MAX_STEP_TARGET = 5e-4
#: Margins every design must have at its controller step, with its delay: extra
#: communication delay [steps], and uniform actuator-gain range.
DELAY_MARGIN_TARGET = 1
GAIN_MARGIN_TARGET = (0.5, 2.0)
#: Actuator gains at which a design and the largest-step scan require the target gain
#: range to hold: its ends and their geometric midpoints towards 1 (the certificate's
#: gain margin is then found by its own search).
GAIN_PROBES = (0.5, 0.5 ** 0.5, 2.0 ** 0.5, 2.0)

#: Positioning requirements of the discrete design, the bench's (``[settling] step``,
#: ``[force] limit_N``, ``[settling] max_time_s`` and ``band``; its reference steps come
#: one per axis, 1 s apart): a reference step of ``REFERENCE_STEP`` [m or rad] on any
#: axis asks at most ``REFERENCE_FORCE_LIMIT`` [N] of any actuator (through ``Ba⁺``, as
#: the controller FMU maps its forces) and settles to ``REFERENCE_SETTLING_BAND`` of the
#: step within ``REFERENCE_SETTLING_TIME`` [s]. The loop is linear: only the ratio of the
#: limit to the step matters.
REFERENCE_STEP = 1e-3
REFERENCE_FORCE_LIMIT = 1000.0
REFERENCE_SETTLING_TIME = 0.5
REFERENCE_SETTLING_BAND = 0.02
REFERENCE_SPACING = 1.0
#: Share of the reference force limit the discrete design leaves free in the nominal
#: loop, for what it does not model: the bench's sensor noise adds 0.2 N RMS to the
#: horizontal actuators at 0.25 ms (0.86 N at most over its positioning run, measured),
#: a 25th of the 5 N kept.
REFERENCE_FORCE_ROOM = 0.005
