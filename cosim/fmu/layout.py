"""The memory layout the FMUs' C binary shares with a slave: names, versions, flag slots."""

__all__ = ["TIME_RTOL", "GATEWAY_VARIABLE", "GATEWAY_LAYOUT_VERSION", "FLAG_STALE",
           "FLAG_ERRORS", "FLAG_NATIVE", "FLAG_NATIVE_STEPS", "FAST_INPUT", "FAST_STALES"]

#: A communication point within this of the instance's time (relative to the time or the
#: step, whichever is larger) is the same point: hosts accumulate times in floating point.
TIME_RTOL = 1e-9

#: Name of the String variable (value reference 0) through which the FMU's binary finds
#: the slave's value array.
GATEWAY_VARIABLE = "_gateway_layout"
#: Version of the layout string the C binary reads; it checks the version and the
#: element sizes, and turns its fast path off on a mismatch.
GATEWAY_LAYOUT_VERSION = 2
#: Slots of the flag array shared with the C binary (the same names there): outputs stale,
#: refusals so far, a native step program published (cosim.fmu.native), native steps run.
FLAG_STALE, FLAG_ERRORS, FLAG_NATIVE, FLAG_NATIVE_STEPS = 0, 1, 2, 3
#: Bits of the binary's fast-input mask: the C binary may set the value itself; setting
#: it makes the outputs stale (an output depends on it).
FAST_INPUT, FAST_STALES = 1, 2
