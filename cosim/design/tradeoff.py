"""The design trade-off: isolation, positioning, effort and sampled-loop margins per gain set."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..core.gains import GainSet
from ..core.ground import Steps
from ..core.model import AvisModel
from ..core.monolithic import sampled_loop
from ..core.parameters import AXES
from .analysis import transmissibility
from .closedloop import closed_loop, open_loop
from .sampled import (
    delay_margin_steps,
    gain_margin,
    spectral_radius,
)

__all__ = ["TRADEOFF_FREQS_HZ", "TradeoffRow", "tradeoff_row", "passive_row", "step_table",
           "route_table", "tradeoff_markdown"]

#: Frequencies of the transmissibility columns [Hz].
TRADEOFF_FREQS_HZ = (1.0, 2.0, 5.0, 10.0, 50.0)
#: Ground steps of the effort columns: 0.01 m along x, y and z, ideal and with a 20 ms rise.
STEP_SIZE = 0.01
RISE = 0.02


@dataclass
class TradeoffRow:
    """One gain set (or the passive table) at one controller step.

    Parameters
    ----------
    name : str
        Gain set.
    T_dB : numpy.ndarray
        Transmissibility at the table's frequencies [dB].
    bandwidth_hz, settling_s : float or None
        Positioning bandwidth [Hz] and settling time [s].
    peak_force_ideal, peak_force_rise : float or None
        Peak actuator force for an ideal and a 20 ms ground step [N].
    delay_margin_steps : int or None
        Delay margin of the sampled loop [steps].
    gain_margin : (float, float) or None
        Uniform actuator-gain range that keeps it stable.
    max_step : float or None
        Largest stable controller step [s].
    spectral_radius : float or None
        Of the sampled loop at the step.
    objective : float or None
        H-infinity norm of the performance channel.
    """

    name: str
    T_dB: np.ndarray                 # (len(freqs), 6): |q_b,i -> y_i| in dB
    bandwidth_hz: float | None       # r -> Y, smallest -3 dB bandwidth over the axes
    settling_s: float | None         # r -> Y, largest 2 % settling time over the axes
    peak_force_ideal: float | None   # N, largest |f_i| for 0.01 m steps along x, y, z
    peak_force_rise: float | None    # the same with a 20 ms raised-cosine rise
    delay_margin_steps: int | None
    gain_margin: tuple | None
    max_step: float | None
    spectral_radius: float | None
    objective: float | None          # hinf of the performance channel


def _diag_db(H):
    return 20 * np.log10(np.abs(np.diagonal(H, axis1=1, axis2=2)))


def _peak_force(model, g, h, rise, n):
    peak = 0.0
    for axis in range(3):
        amp = [0.0] * 6
        amp[axis] = STEP_SIZE
        sig = Steps(time=(0.01,) * 6, amplitude=amp, rise_time=rise)
        _, _, _, f = sampled_loop(model, g, sig, h, n)
        peak = max(peak, float(np.abs(f).max()))
    return peak


def tradeoff_row(model: AvisModel, g: GainSet, h: float, duration: float = 0.3) -> TradeoffRow:
    """Every column for gain set ``g`` at controller step ``h`` (certificate figures
    recomputed at ``h``, so the row holds for steps other than the design's).

    Parameters
    ----------
    model : AvisModel
        The table.
    g : GainSet
        The set.
    h : float
        Controller step [s].
    duration : float
        Length of the step responses [s].
    """
    cl = closed_loop(model, g)
    f = np.array(TRADEOFF_FREQS_HZ)
    bw, ts = [], []
    for i in range(6):
        siso = control.ss(cl.A, cl.Br[:, [i]], cl.Cy[[i], :], 0)
        bw.append(float(control.bandwidth(siso)) / (2 * np.pi))
        ts.append(float(control.step_info(siso, SettlingTimeThreshold=0.02)["SettlingTime"]))
    n = int(round(duration / h))
    return TradeoffRow(
        g.name, _diag_db(transmissibility(cl, f)), min(bw), max(ts),
        _peak_force(model, g, h, 0.0, n), _peak_force(model, g, h, RISE, n),
        delay_margin_steps(model, g, h), gain_margin(model, g, h),
        g.certificate.get("max_step"), spectral_radius(model, g, h),
        g.certificate.get("hinf"))


def passive_row(model: AvisModel) -> TradeoffRow:
    """The passive table: transmissibility only.

    Parameters
    ----------
    model : AvisModel
        The table.
    """
    f = np.array(TRADEOFF_FREQS_HZ)
    return TradeoffRow("passive", _diag_db(transmissibility(open_loop(model), f)),
                       None, None, None, None, None, None, None, None, None)


def step_table(model: AvisModel, sets, steps=(1e-3, 5e-4, 2.5e-4, 1.25e-4)) -> list[dict]:
    """Per gain set and step: spectral radius, delay margin and gain margin of the loop
    with the controller's delay, for the choice of the controller step.

    Parameters
    ----------
    model : AvisModel
        The table.
    sets : iterable of GainSet
        The sets.
    steps : sequence of float
        Controller steps [s].
    """
    rows = []
    for g in sets:
        for h in steps:
            rho = spectral_radius(model, g, h)
            stable = rho < 1.0
            rows.append({"name": g.name, "h": h, "spectral_radius": rho,
                         "delay_margin_steps": delay_margin_steps(model, g, h) if stable
                         else None,
                         "gain_margin": gain_margin(model, g, h) if stable else None})
    return rows


def route_table(model: AvisModel, sets, h: float) -> list[dict]:
    """Two ways to live with the controller's computation delay, at step ``h``.

    ``plain``: the gains act on the sample of ``t_k`` one step late (what the FMU
    does). ``predictor``: the controller first predicts ``X_k+1`` with the nominal
    discretised plant and the command it already sent; for the nominal plant that
    restores the loop without delay exactly. For each: the delay margin and the
    gain margin. (The spectral radius tells them apart little: it is the slow
    integrator pole near ``exp(-20 h)`` in both.)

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
            row[route + "_delay_margin"] = delay_margin_steps(model, g, h, predictor=pred)
            row[route + "_gain_margin"] = gain_margin(model, g, h, predictor=pred)
        rows.append(row)
    return rows


def _f(x, fmt):
    return "n/a" if x is None else format(x, fmt)


def tradeoff_markdown(rows: list[TradeoffRow], steps: list[dict], routes: list[dict],
                      h: float) -> list[str]:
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
    """
    freqs = ", ".join(f"{f:g}" for f in TRADEOFF_FREQS_HZ)
    out = ["## Trade-off", "",
           f"At the controller step h = {h:g} s, with the controller's one step of "
           "computation delay. Transmissibility |q_b,i -> y_i| of the continuous loop in dB "
           f"at {freqs} Hz, per axis (the noninteracting set with its ground feedforward). "
           "Positioning r -> Y: the smallest -3 dB bandwidth and the largest 2 % settling "
           "time over the six axes. Peak force: the largest actuator force for a 0.01 m "
           "ground step along x, y or z, ideal and with a 20 ms rise, from the sampled "
           "loop. Margins: extra delay [steps], uniform actuator-gain range, largest "
           "stable step. Objective: the H-infinity norm of the design channel (pose and "
           "high-passed effort per equivalent ground displacement).", ""]
    head = "| gain set | " + " | ".join(f"{a} @ {freqs}" for a in AXES) + \
        " | r->Y bandwidth [Hz] | settling [s] | peak force ideal / 20 ms [N] | " \
        "delay margin | gain margin | max_step [ms] | spectral radius | objective |"
    out += [head, "|" + "---|" * (len(AXES) + 9)]
    for r in rows:
        cells = [" / ".join(f"{v:.1f}" for v in r.T_dB[:, i]) for i in range(6)]
        gm = "n/a" if r.gain_margin is None else \
            f"{r.gain_margin[0]:.3g}..{r.gain_margin[1]:.3g}"
        force = "n/a" if r.peak_force_ideal is None else \
            f"{r.peak_force_ideal:.0f} / {r.peak_force_rise:.0f}"
        out.append(f"| {r.name} | " + " | ".join(cells) +
                   f" | {_f(r.bandwidth_hz, '.1f')} | {_f(r.settling_s, '.3f')} | {force} | "
                   f"{_f(r.delay_margin_steps, 'd')} | {gm} | "
                   f"{_f(None if r.max_step is None else 1e3 * r.max_step, '.3f')} | "
                   f"{_f(r.spectral_radius, '.5f')} | {_f(r.objective, '.5g')} |")
    out += ["", "### Controller step", "",
            "The loop with the controller's delay at other steps: spectral radius, delay "
            "margin [steps] and gain margin (n/a: unstable).", "",
            "| gain set | h [ms] | spectral radius | delay margin | gain margin |",
            "|---|---|---|---|---|"]
    for s in steps:
        gm = "n/a" if s["gain_margin"] is None else \
            f"{s['gain_margin'][0]:.3g}..{s['gain_margin'][1]:.3g}"
        out.append(f"| {s['name']} | {1e3 * s['h']:g} | {s['spectral_radius']:.5f} | "
                   f"{_f(s['delay_margin_steps'], 'd')} | {gm} |")
    out += ["", "### Living with the computation delay", "",
            f"At h = {h:g} s. Plain: the one-step delay the controller FMU has. Predictor: "
            "a one-step prediction with the nominal discretised plant inside the "
            "controller, which for the nominal plant restores the loop without delay. "
            "Spectral radius, delay margin [steps] and gain margin of each.", "",
            "| gain set | no delay | plain | plain delay margin | plain gain margin | "
            "predictor | predictor delay margin | predictor gain margin |",
            "|---|---|---|---|---|---|---|---|"]

    def gm(x):
        return f"{x[0]:.3g}..{x[1]:.3g}"

    for r in routes:
        out.append(f"| {r['name']} | {r['no_delay']:.5f} | {r['plain']:.5f} | "
                   f"{r['plain_delay_margin']} | {gm(r['plain_gain_margin'])} | "
                   f"{r['predictor']:.5f} | {r['predictor_delay_margin']} | "
                   f"{gm(r['predictor_gain_margin'])} |")
    return out + [""]
