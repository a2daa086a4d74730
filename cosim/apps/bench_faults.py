"""Fault injection: faults as records, each active before the first ground step so that it
meets a step of every axis, run into the ground-step run and tabulated (informational)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.parameters import AvisParameters
from .bench_harness import POSE
from .bench_scenarios import WINDOW, Context, ScenarioResult

__all__ = ["Fault", "FaultResult", "FAULTS", "faults"]


@dataclass(frozen=True)
class Fault:
    """A fault injected into the ground-step run.

    Parameters
    ----------
    label : str
        What it is, for the report.
    onset_s : float
        When it is active from [s] (0: from the start).
    plant : dict
        The plant's start values that inject it.
    delay_steps : int
        A communication delay between plant and controller [steps].
    """

    label: str
    onset_s: float
    plant: dict = field(default_factory=dict)
    delay_steps: int = 0


@dataclass
class FaultResult:
    """How the controller coped with a fault.

    Parameters
    ----------
    fault : Fault
        The fault.
    bounded : bool
        The pose stayed within ``[stability] max_pose`` over the whole run.
    peak, end, cross : float
        Peak pose, pose at the end and cross-axis peak in the x step's window
        [m or rad] (NaN where the run did not get there).
    problem : str
        Why the run stopped or diverged ('' when it did not).
    """

    fault: Fault
    bounded: bool
    peak: float
    end: float
    cross: float
    problem: str = ""


#: Every fault is on before the first ground step (1 s), so each one meets the steps of
#: all six axes.
FAULTS = (
    Fault("sensor z1 stuck from 0.5 s", 0.5, {"sensor_fault[5]": 1, "sensor_fault_time": 0.5}),
    Fault("sensor x1 biased by 10 µm", 0.0, {"sensor_fault[1]": 2,
                                             "sensor_fault_value[1]": 1e-5}),
    Fault("sensor y1 dropped out from 0.5 s", 0.5, {"sensor_fault[3]": 3,
                                                    "sensor_fault_time": 0.5}),
    Fault("sensor s_z2 noisy (1 µm/s)", 0.0, {"sensor_fault[14]": 4,
                                              "sensor_fault_value[14]": 1e-6}),
    Fault("actuator x1 failed", 0.0, {"actuator_gain[1]": 0.0}),
    Fault("actuators saturated at 200 N", 0.0, {"force_limit": 200.0}),
    Fault("communication delay of 2 steps", 0.0, delay_steps=2),
    Fault("communication delay of 8 steps", 0.0, delay_steps=8),
    Fault("payload +30 % at 0.5 s", 0.5, {"payload_mass": 0.3 * AvisParameters().m,
                                          "payload_time": 0.5}),
)


def faults(ctx: Context) -> ScenarioResult:
    """Each fault in its own ground-step run (20 ms rise), not paced.

    Parameters
    ----------
    ctx : Context
        The harness, the requirements and the report folder.
    """
    h, req = ctx.harness, ctx.req
    out = []
    for fault in FAULTS:
        spec = h.system("paper-steps", dict(fault.plant), rise_time=0.02)
        if fault.delay_steps:
            spec.delays = {"controller": fault.delay_steps}
        run = h.run(spec, f"fault {fault.label}", paced=False)
        res = run.result
        nan = float("nan")
        if res is None or len(res.data) == 0:
            out.append(FaultResult(fault, False, nan, nan, nan, run.problem))
            continue
        P = np.column_stack([res[c] for c in POSE])
        with np.errstate(invalid="ignore"):
            peak = float(np.nanmax(np.abs(P))) if np.isfinite(P).any() else float("inf")
        t = res.time
        sel = (t >= WINDOW[0]) & (t < WINDOW[1])
        cross = float(np.abs(P[sel, 1:]).max()) if run.covers(WINDOW[1]) else nan
        end = float(np.abs(P[-1]).max()) if run.ok else nan
        bounded = run.ok and peak <= req["stability"]["max_pose"]
        out.append(FaultResult(fault, bool(bounded), peak, end, cross, run.problem))
    return ScenarioResult([], [], {"faults": out})
