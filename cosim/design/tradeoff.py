"""The design trade-off: isolation, positioning, effort and sampled-loop margins per gain set."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.gains import GainSet
from ..core.ground import Steps
from ..core.model import AvisModel
from ..core.monolithic import sampled_loop
from ..core.parameters import AXES
from .analysis import transmissibility
from .closedloop import open_loop
from .defaults import CONTROLLER_DELAY, REFERENCE_STEP
from .positioning import reference_steps
from .sampled import delay_margin_steps, gain_margin, spectral_radius
from .sampled_response import sampled_freqresp, sampled_system

__all__ = ["TRADEOFF_FREQS_HZ", "TradeoffRow", "tradeoff_row", "passive_row", "step_table",
           "route_table", "tradeoff_markdown", "peak_force", "positioning_figures"]

#: Frequencies of the transmissibility columns [Hz].
TRADEOFF_FREQS_HZ = (1.0, 2.0, 5.0, 10.0, 50.0)
#: Ground steps of the effort columns: 0.01 m along x, y and z, ideal and with a 20 ms rise.
STEP_SIZE = 0.01
RISE = 0.02


@dataclass
class TradeoffRow:
    """One gain set (or the passive table) at one controller step and delay.

    Parameters
    ----------
    name : str
        Gain set.
    T_dB : numpy.ndarray
        Sampled-loop transmissibility ``|q_b,i -> y_i|`` at :data:`TRADEOFF_FREQS_HZ`,
        shape (nf, 6) [dB]; NaN when the loop is unstable (it has no steady state).
    bandwidth_hz, settling_s : float or None
        Positioning ``r -> Y`` of the sampled loop: smallest -3 dB bandwidth [Hz] and
        largest 2 % settling time [s] over the axes.
    peak_force_ideal, peak_force_rise : float or None
        Peak actuator force for an ideal and a 20 ms ground step [N].
    reference_force : float or None
        Peak actuator force over the bench's positioning steps
        (:func:`~cosim.design.positioning.reference_steps`, 1 mm or 1 mrad) [N].
    delay_margin_steps : int or None
        Delay margin of the sampled loop [steps].
    gain_margin : (float, float) or None
        Uniform actuator-gain range that keeps it stable.
    max_step : float or None
        The certificate's ``max_step`` [s].
    spectral_radius : float or None
        Of the sampled loop at the step.
    objective : float or None
        ``hinf_sampled`` of the certificate.
    """

    name: str
    T_dB: np.ndarray
    bandwidth_hz: float | None
    settling_s: float | None
    peak_force_ideal: float | None
    peak_force_rise: float | None
    delay_margin_steps: int | None
    gain_margin: tuple | None
    max_step: float | None
    spectral_radius: float | None
    objective: float | None
    reference_force: float | None = None


def _diag_db(H):
    return 20 * np.log10(np.abs(np.diagonal(H, axis1=1, axis2=2)))


def peak_force(model: AvisModel, g: GainSet, h: float, rise: float, duration: float = 0.3,
               delay: int = CONTROLLER_DELAY) -> float:
    """Largest actuator force [N] for 0.01 m ground steps along x, y or z, one at a time.

    Run by the monolithic loop of the FMUs' cores (:func:`~cosim.core.monolithic.
    sampled_loop`): the plant FMU's exact steps and the controller FMU's law, with
    ``delay - 1`` steps of communication delay on top of its own step.

    Parameters
    ----------
    model : AvisModel
        The table.
    g : GainSet
        The set.
    h : float
        Controller step [s].
    rise : float
        Raised-cosine rise time of the step [s] (0: ideal).
    duration : float
        Length of each run [s].
    delay : int
        Steps from a sample to its force.
    """
    n = int(round(duration / h))
    peak = 0.0
    for axis in range(3):
        amp = [0.0] * 6
        amp[axis] = STEP_SIZE
        sig = Steps(time=(0.01,) * 6, amplitude=amp, rise_time=rise)
        _, _, _, f = sampled_loop(model, g, sig, h, n, delay=delay - 1)
        peak = max(peak, float(np.abs(f).max()))
    return peak


def positioning_figures(sys, duration: float = 2.0) -> tuple[float, float]:
    """``(bandwidth_hz, settling_s)`` of the sampled ``r -> Y``, worst over the axes.

    Bandwidth: the lowest frequency at which ``|r_i -> y_i|`` falls below -3 dB (log
    grid of 400 points to the Nyquist frequency, interpolated in log-log). Settling:
    the last sample of the unit step response of ``y_i`` outside 2 % of 1, within
    ``duration``.

    Parameters
    ----------
    sys : SampledSystem
        The loop.
    duration : float
        Length of the step responses [s].
    """
    f = np.geomspace(0.01, 0.5 / sys.h, 400)
    mag = np.abs(np.diagonal(sampled_freqresp(sys, f, "r"), axis1=1, axis2=2))
    bw = []
    for i in range(6):
        below = np.flatnonzero(mag[:, i] < 2 ** -0.5)
        if below.size == 0 or below[0] == 0:
            bw.append(float(f[-1] if below.size == 0 else f[0]))
            continue
        k = below[0]
        x = np.log([mag[k - 1, i], mag[k, i]])
        t = (np.log(2 ** -0.5) - x[0]) / (x[1] - x[0])
        bw.append(float(np.exp(np.log(f[k - 1]) + t * np.log(f[k] / f[k - 1]))))
    n = int(round(duration / sys.h))
    x = np.zeros((sys.A.shape[0], 6))
    last = np.zeros(6)
    for k in range(1, n + 1):
        x = sys.A @ x + sys.Br
        y = np.diagonal(sys.Cy @ x)
        last[np.abs(y - 1.0) > 0.02] = k * sys.h
    return min(bw), float(last.max())


def tradeoff_row(model: AvisModel, g: GainSet, h: float, delay: int = CONTROLLER_DELAY,
                 duration: float = 0.3) -> TradeoffRow:
    """Every column for gain set ``g`` at controller step ``h`` with ``delay`` steps.

    The figures are recomputed at ``h`` (so the row holds for steps other than the
    design's), from the sampled loop as co-simulated.

    Parameters
    ----------
    model : AvisModel
        The table.
    g : GainSet
        The set.
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to its force.
    duration : float
        Length of the step responses [s].
    """
    sys = sampled_system(model, g, h, delay)
    rho = spectral_radius(model, g, h, delay)
    if rho >= 1.0:             # no steady state: no transmissibility, no margins
        return TradeoffRow(g.name, np.full((len(TRADEOFF_FREQS_HZ), 6), np.nan), None, None,
                           None, None, None, None, g.certificate.get("max_step"), rho, None)
    T = _diag_db(sampled_freqresp(sys, TRADEOFF_FREQS_HZ, "ground"))
    bw, ts = positioning_figures(sys)
    return TradeoffRow(
        g.name, T, bw, ts, peak_force(model, g, h, 0.0, duration, delay),
        peak_force(model, g, h, RISE, duration, delay), delay_margin_steps(model, g, h, delay),
        gain_margin(model, g, h, delay), g.certificate.get("max_step"), rho,
        g.certificate.get("hinf_sampled"), reference_steps(model, g, h, delay).worst_force)


def passive_row(model: AvisModel) -> TradeoffRow:
    """The passive table: transmissibility only (continuous; nothing is sampled).

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    f = np.array(TRADEOFF_FREQS_HZ)
    return TradeoffRow("passive", _diag_db(transmissibility(open_loop(model), f)),
                       None, None, None, None, None, None, None, None, None)


def step_table(model: AvisModel, sets, steps=(2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4),
               delay: int = CONTROLLER_DELAY) -> list[dict]:
    """Per gain set and step: spectral radius, delay margin and gain margin of the loop
    with ``delay`` steps, for the choice of the controller step.

    Parameters
    ----------
    model : AvisModel
        The table.
    sets : iterable of GainSet
        The sets.
    steps : sequence of float
        Controller steps [s].
    delay : int
        Steps from a sample to its force.
    """
    rows = []
    for g in sets:
        for h in steps:
            rho = spectral_radius(model, g, h, delay)
            stable = rho < 1.0
            rows.append({"name": g.name, "h": h, "spectral_radius": rho,
                         "delay_margin_steps": delay_margin_steps(model, g, h, delay)
                         if stable else None,
                         "gain_margin": gain_margin(model, g, h, delay) if stable else None})
    return rows


def route_table(model: AvisModel, sets, h: float) -> list[dict]:
    """Two ways to live with the controller's computation delay, at step ``h``.

    ``plain``: the gains act on the sample of ``t_k`` one step late (what the FMU
    does). ``predictor``: the controller first predicts ``X_k+1`` with the nominal
    discretised plant and the command it already sent; for the nominal plant that
    restores the loop without delay exactly. For each: the delay margin and the
    gain margin.

    Parameters
    ----------
    model : AvisModel
        The table.
    sets : iterable of GainSet
        The sets.
    h : float
        Controller step [s].
    """
    rows = []
    for g in sets:
        row = {"name": g.name, "no_delay": spectral_radius(model, g, h, 0)}
        for route, pred in (("plain", False), ("predictor", True)):
            row[route] = spectral_radius(model, g, h, predictor=pred)
            stable = row[route] < 1.0
            row[route + "_delay_margin"] = delay_margin_steps(model, g, h, predictor=pred) \
                if stable else None
            row[route + "_gain_margin"] = gain_margin(model, g, h, predictor=pred) \
                if stable else None
        rows.append(row)
    return rows


def _f(x, fmt):
    return "n/a" if x is None else format(x, fmt)


def _gm(x):
    return "n/a" if x is None or not np.all(np.isfinite(x)) else f"{x[0]:.3g}..{x[1]:.3g}"


def tradeoff_markdown(rows: list[TradeoffRow], steps: list[dict], routes: list[dict],
                      h: float, delay: int = CONTROLLER_DELAY) -> list[str]:
    """The trade-off section of ``design.md`` (Markdown lines).

    Parameters
    ----------
    rows : list of TradeoffRow
        The rows.
    steps : list of dict
        :func:`step_table`.
    routes : list of dict
        :func:`route_table`.
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to its force.
    """
    freqs = ", ".join(f"{f:g}" for f in TRADEOFF_FREQS_HZ)
    out = ["## Trade-off", "",
           f"At the controller step h = {h:g} s with {delay} step(s) of delay, from the "
           "sampled loop as co-simulated. Transmissibility |q_b,i -> y_i| in dB at "
           f"{freqs} Hz, per axis (each set with its own feedforward; the passive table "
           "is continuous). Positioning r -> Y: the smallest -3 dB bandwidth and the "
           "largest 2 % settling time over the six axes. Peak force: the largest "
           "actuator force for a 0.01 m ground step along x, y or z, ideal and with a "
           f"20 ms rise; reference steps: over the bench's positioning steps of "
           f"{REFERENCE_STEP:g} m or rad, one axis after the other. Margins: extra delay "
           "[steps], uniform actuator-gain range, "
           "max_step (targets held). Objective: hinf_sampled, the H-infinity norm of "
           "the sampled design channel (pose and high-passed effort per ground step).", ""]
    head = "| gain set | " + " | ".join(f"{a} @ {freqs}" for a in AXES) + \
        " | r->Y bandwidth [Hz] | settling [s] | peak force ideal / 20 ms [N] | " \
        "peak force, reference steps [N] | delay margin | gain margin | max_step [ms] | " \
        "spectral radius | objective |"
    out += [head, "|" + "---|" * (len(AXES) + 10)]
    for r in rows:
        cells = [" / ".join(f"{v:.1f}" for v in r.T_dB[:, i]) if np.all(np.isfinite(
            r.T_dB[:, i])) else "unstable" for i in range(6)]
        force = "n/a" if r.peak_force_ideal is None else \
            f"{r.peak_force_ideal:.0f} / {r.peak_force_rise:.0f}"
        out.append(f"| {r.name} | " + " | ".join(cells) +
                   f" | {_f(r.bandwidth_hz, '.1f')} | {_f(r.settling_s, '.3f')} | {force} | "
                   f"{_f(r.reference_force, '.0f')} | {_f(r.delay_margin_steps, 'd')} | "
                   f"{_gm(r.gain_margin)} | "
                   f"{_f(None if r.max_step is None else 1e3 * r.max_step, '.3f')} | "
                   f"{_f(r.spectral_radius, '.5f')} | {_f(r.objective, '.5g')} |")
    out += ["", "### Controller step", "",
            f"Each set's loop with {delay} step(s) of delay at other steps: spectral "
            "radius, delay margin [steps] and gain margin (n/a: unstable).", "",
            "| gain set | h [ms] | spectral radius | delay margin | gain margin |",
            "|---|---|---|---|---|"]
    for s in steps:
        stable = "" if s["spectral_radius"] < 1 else " (unstable)"
        out.append(f"| {s['name']} | {1e3 * s['h']:g} | {s['spectral_radius']:.5f}{stable} | "
                   f"{_f(s['delay_margin_steps'], 'd')} | {_gm(s['gain_margin'])} |")
    out += ["", "### Living with the computation delay", "",
            f"At h = {h:g} s. Plain: the one-step delay the controller FMU has. Predictor: "
            "a one-step prediction with the nominal discretised plant inside the "
            "controller, which for the nominal plant restores the loop without delay. "
            "Spectral radius, delay margin [steps] and gain margin of each.", "",
            "| gain set | no delay | plain | plain delay margin | plain gain margin | "
            "predictor | predictor delay margin | predictor gain margin |",
            "|---|---|---|---|---|---|---|---|"]
    for r in routes:
        out.append(f"| {r['name']} | {r['no_delay']:.5f} | {r['plain']:.5f} | "
                   f"{_f(r['plain_delay_margin'], 'd')} | {_gm(r['plain_gain_margin'])} | "
                   f"{r['predictor']:.5f} | {_f(r['predictor_delay_margin'], 'd')} | "
                   f"{_gm(r['predictor_gain_margin'])} |")
    return out + [""]
