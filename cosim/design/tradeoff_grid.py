"""The designer's trade-off: the discrete design at each controller rate and latency."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import DesignError
from ..core.model import AvisModel
from ..core.parameters import AXES
from .defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
from .discrete_design import design_noninteracting_discrete
from .margins import meets_targets
from .positioning import reference_steps
from .sampled import delay_margin_steps, gain_margin
from .sampled_response import sampled_freqresp, sampled_poles, sampled_system
from .spec import DEFAULT_SPEC, DesignSpec
from .tradeoff import RISE, peak_force

__all__ = ["GRID_RATES_HZ", "GRID_DELAYS", "GRID_FREQS_HZ", "GridRow", "tradeoff_grid",
           "grid_markdown", "write_grid_csv"]

#: Controller rates [Hz] and latencies [steps] of the trade-off grid.
GRID_RATES_HZ = (1000.0, 2000.0, 4000.0, 8000.0)
GRID_DELAYS = (1, 2)
#: Frequencies of its isolation columns [Hz].
GRID_FREQS_HZ = (1.0, 2.0, 5.0, 10.0)


@dataclass
class GridRow:
    """The noninteracting set designed for one rate and latency, and its figures.

    Parameters
    ----------
    rate_hz : float
        Controller rate [Hz].
    delay : int
        Latency [steps] from a sample to its force.
    T_dB : numpy.ndarray or None
        Sampled transmissibility ``|q_b,i -> y_i|`` at :data:`GRID_FREQS_HZ`, shape
        (nf, 6) [dB].
    peak_force_ideal, peak_force_rise : float or None
        Peak actuator force for a 0.01 m ground step along x, y or z, ideal and with a
        20 ms rise [N].
    reference_force : float or None
        Peak actuator force over the bench's positioning steps
        (:func:`~cosim.design.positioning.reference_steps`) [N].
    reference_settling : float or None
        Their longest settling time [s].
    delay_margin_steps : int or None
        Extra delay the loop tolerates [steps].
    gain_margin : (float, float) or None
        Uniform actuator-gain range that keeps it stable.
    damping, decay : float or None
        Least equivalent damping and slowest decay [rad/s] of the sampled poles.
    targets_met : bool
        Margins (with the specification's room) and pole region all met.
    error : str or None
        Why there is no design for this rate and latency.
    """

    rate_hz: float
    delay: int
    T_dB: np.ndarray | None = None
    peak_force_ideal: float | None = None
    peak_force_rise: float | None = None
    delay_margin_steps: int | None = None
    gain_margin: tuple | None = None
    damping: float | None = None
    decay: float | None = None
    targets_met: bool = False
    error: str | None = None
    reference_force: float | None = None
    reference_settling: float | None = None


def tradeoff_grid(model: AvisModel, spec: DesignSpec = DEFAULT_SPEC, rates=GRID_RATES_HZ,
                  delays=GRID_DELAYS, duration: float = 0.3) -> list[GridRow]:
    """Design the noninteracting set at every rate and latency and measure each.

    Every other option of ``spec`` (pole region, effort limit, band) is kept, except
    ``max_step_target``: each row is designed for its own step only (a row shows what
    its rate and latency allow). The
    figures are recomputed on the sampled loop, not taken from the search: the
    transmissibility from its frequency response, the peak forces from the
    monolithic loop of the FMUs' cores, the margins from the loop's eigenvalues.

    Parameters
    ----------
    model : AvisModel
        The table.
    spec : DesignSpec
        The specification (its step and delay are replaced).
    rates : sequence of float
        Controller rates [Hz].
    delays : sequence of int
        Latencies [steps].
    duration : float
        Length of the step runs behind the peak forces [s].
    """
    rows = []
    for delay in delays:
        for rate in rates:
            h = 1.0 / rate
            s = spec.replace(controller_step=h, delay_steps=delay, max_step_target=h)
            try:
                g = design_noninteracting_discrete(model, s)
            except DesignError as exc:
                rows.append(GridRow(rate, delay, error=str(exc)))
                continue
            sys = sampled_system(model, g, h, delay)
            _, decay, damping = sampled_poles(sys)
            T = 20 * np.log10(np.abs(np.diagonal(
                sampled_freqresp(sys, GRID_FREQS_HZ, "ground"), axis1=1, axis2=2)))
            dm = delay_margin_steps(model, g, h, delay)
            gm = gain_margin(model, g, h, delay)
            ref = reference_steps(model, g, h, delay, s.reference_step)     # None: unstable
            ok = bool(ref is not None and decay >= spec.region.alpha
                      and damping >= spec.region.zeta_min
                      and meets_targets(model, g, h, delay, spec.margin_decay)
                      and dm >= DELAY_MARGIN_TARGET and gm[0] <= GAIN_MARGIN_TARGET[0]
                      and gm[1] >= GAIN_MARGIN_TARGET[1]
                      and ref.worst_force <= spec.reference_force_limit
                      and ref.worst_settling <= spec.reference_settling_time)
            rows.append(GridRow(rate, delay, T, peak_force(model, g, h, 0.0, duration, delay),
                                peak_force(model, g, h, RISE, duration, delay), dm, gm,
                                damping, decay, ok,
                                reference_force=None if ref is None else ref.worst_force,
                                reference_settling=None if ref is None else ref.worst_settling))
    return rows


def _f(x, fmt, missing="n/a"):
    return missing if x is None else format(x, fmt)


def grid_markdown(rows: list[GridRow], spec: DesignSpec = DEFAULT_SPEC) -> list[str]:
    """The trade-off table (Markdown lines).

    Parameters
    ----------
    rows : list of GridRow
        :func:`tradeoff_grid`.
    spec : DesignSpec
        The specification the rows were designed with.
    """
    freqs = ", ".join(f"{f:g}" for f in GRID_FREQS_HZ)
    out = ["# Trade-off: controller rate and latency", "",
           "The noninteracting set designed on the sampled loop for each controller rate "
           "and latency (steps from a sample to its force; 1 is the controller FMU's own "
           f"delay), with the same specification: effort limit {spec.effort_limit:g}, "
           f"reference steps of {spec.reference_step:g} m or rad within "
           f"{spec.reference_force_limit:g} N per actuator and "
           f"{spec.reference_settling_time:g} s, "
           f"decay >= {spec.region.alpha:g} rad/s, damping >= {spec.region.zeta_min:g}, "
           f"margins kept with {spec.margin_decay:g} rad/s of decay, each for its own step "
           "only (max_step_target = h; the default design also covers 0.5 ms). Isolation: "
           f"the sampled transmissibility |q_b,i -> y_i| in dB at {freqs} Hz per axis. Peak "
           "force: the largest actuator force for a 0.01 m ground step along x, y or z "
           "(ideal / 20 ms rise), from the monolithic loop of the FMUs' cores; over the "
           "bench's positioning steps, one axis after the other, and their longest 2 % "
           "settling time, from the sampled loop. Delay margin: extra steps the loop "
           "tolerates; gain margin: the uniform actuator "
           f"gain range; targets: delay margin >= {DELAY_MARGIN_TARGET}, gain margin "
           f"covering {GAIN_MARGIN_TARGET[0]:g}..{GAIN_MARGIN_TARGET[1]:g}, pole region, "
           "the reference steps' force and settling.",
           "",
           "| rate [kHz] | latency [steps] | " + " | ".join(f"{a} @ {freqs}" for a in AXES) +
           " | peak force ideal / 20 ms [N] | peak force, reference steps [N] | "
           "reference settling [s] | delay margin | gain margin | least damping | "
           "targets met |", "|" + "---|" * (len(AXES) + 9)]
    for r in rows:
        head = f"| {r.rate_hz / 1e3:g} | {r.delay} | "
        if r.error is not None:
            out.append(head + " | ".join(["n/a"] * 6) + f" | n/a | n/a | n/a | n/a | n/a | "
                       f"n/a | no: {r.error} |")
            continue
        cells = [" / ".join(f"{v:.1f}" for v in r.T_dB[:, i]) for i in range(6)]
        out.append(head + " | ".join(cells) +
                   f" | {r.peak_force_ideal:.0f} / {r.peak_force_rise:.0f} | "
                   f"{_f(r.reference_force, '.0f')} | {_f(r.reference_settling, '.3f')} | "
                   f"{r.delay_margin_steps} | {r.gain_margin[0]:.3g}..{r.gain_margin[1]:.3g}"
                   f" | {r.damping:.3f} | {'yes' if r.targets_met else 'no'} |")
    return out + [""]


def write_grid_csv(rows: list[GridRow], path) -> Path:
    """The trade-off table as CSV: one row per rate and latency.

    Parameters
    ----------
    rows : list of GridRow
        :func:`tradeoff_grid`.
    path : str or Path
        The CSV file.
    """
    path = Path(path)
    cols = ["rate_hz", "delay_steps"] + [f"T_{a}_{f:g}Hz_dB" for f in GRID_FREQS_HZ
                                         for a in AXES]
    cols += ["peak_force_ideal_N", "peak_force_rise20ms_N", "peak_force_reference_steps_N",
             "reference_settling_s", "delay_margin_steps",
             "gain_margin_lo", "gain_margin_hi", "least_damping", "slowest_decay_rad_s",
             "targets_met", "error"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            if r.error is not None:
                w.writerow([r.rate_hz, r.delay] + [""] * (len(cols) - 4) + [False, r.error])
                continue
            w.writerow([r.rate_hz, r.delay] + [f"{v:.6g}" for v in r.T_dB.ravel()] +
                       [f"{r.peak_force_ideal:.6g}", f"{r.peak_force_rise:.6g}",
                        _f(r.reference_force, '.6g', ''), _f(r.reference_settling, '.6g', ''),
                        r.delay_margin_steps, f"{r.gain_margin[0]:.6g}",
                        f"{r.gain_margin[1]:.6g}", f"{r.damping:.6g}", f"{r.decay:.6g}",
                        r.targets_met, ""])
    return path
