"""The design and figures jobs behind the command line, as plain functions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.gains import GAIN_SET_NAMES, GainSet, load_gains, save_gains
from ..core.model import AvisModel
from ..core.parameters import AvisParameters
from ..design.analysis import ground_step_response, loops, positioning, transmissibility
from ..design.defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
from ..design.synthesis import DECOUPLING_BAND_HZ, DesignSpec, design_all

__all__ = ["run_design", "run_figures", "design_report", "tradeoff_section"]


def _fmt(x, digits=4):
    return "n/a" if x is None else f"{x:.{digits}g}"


def design_report(sets, timings: dict, spec: DesignSpec, model: AvisModel,
                  tradeoff: list[str] | None = None) -> str:
    """Markdown summary of a design run (what ``design.md`` holds).

    Parameters
    ----------
    sets : list of GainSet
        The certified sets.
    timings : dict
        Design and certification times [s].
    spec : DesignSpec
        The design's options.
    model : AvisModel
        The table.
    tradeoff : list of str, optional
        The trade-off section's lines.
    """
    r = spec.region
    lines = [
        "# Controller design report", "",
        f"Design time, both LMI designs and the certification of all four gain sets: "
        f"**{timings['total']:.2f} s** (noninteracting LMI {timings['noninteracting']:.2f} s, "
        f"ITS LMI {timings['its']:.2f} s, certification {timings['certification']:.2f} s).",
        "",
        "## Specification", "",
        f"- pole region: Re s <= -{r.alpha:g} rad/s, |s| <= {r.omega_max:g} rad/s, "
        f"damping >= {r.zeta_min:g}",
        f"- performance: L2 gain from the ground-induced generalised force "
        f"d = diag(K) e to z = [Y; rho W(s) diag(K)^-1 U], rho = {spec.effort_weight:g}, "
        f"W(s) = s / (s + a), a = 2 pi {spec.effort_corner_hz:g} Hz (the static force of "
        "integral action is not weighed)",
        f"- solver: {spec.solver.solver}, tolerance {spec.solver.tol:g}, strictness "
        f"margin {spec.solver.margin:g}; LMIs in time-scaled coordinates "
        f"(omega_s = {spec.omega_s:.4g} rad/s)",
        f"- sampled loop as co-simulated: controller step h = {spec.controller_step:g} s "
        "with one step of computation delay; targets for the LMI designs: delay margin "
        f">= {DELAY_MARGIN_TARGET} step, gain margin covering {GAIN_MARGIN_TARGET[0]:g}.."
        f"{GAIN_MARGIN_TARGET[1]:g}", "",
        "## Certificates", "",
        "`hinf` is the H-infinity norm of the performance channel by SLICOT ab13dd "
        "(python-control), independent of the LMIs. `gamma_bound` is the "
        "bounded-real-lemma LMI bound on the rebuilt closed loop; `gamma_synthesis` "
        "the bound of the synthesis LMI, which shares its Lyapunov matrix with the "
        "pole-region LMIs and is therefore conservative.", "",
        "Decoupling: worst over "
        f"{DECOUPLING_BAND_HZ[0]:g}-{DECOUPLING_BAND_HZ[1]:g} Hz of the largest "
        "off-diagonal magnitude divided by the diagonal of its column.", "",
        "| gain set | gamma_synthesis | gamma_bound | hinf | slowest pole [rad/s] | "
        "fastest pole [rad/s] | in region | rho(sampled) | delay margin | gain margin | "
        "max_step [ms] | r->Y | ground->Y ff | ground->Y no ff | certified |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in sets:
        c = g.certificate
        p = np.array([complex(*x) for x in c["poles"]])
        lines.append(
            f"| {g.name} | {_fmt(c.get('gamma_synthesis'))} | {_fmt(g.gamma_bound, 7)} | "
            f"{_fmt(c['hinf'], 7)} | {-p.real.max():.4g} | {np.abs(p).max():.4g} | "
            f"{'yes' if c['in_pole_region'] else 'no'} | {c['sampled_spectral_radius']:.6f} | "
            f"{c['delay_margin_steps']} | {c['gain_margin'][0]:.3g}..{c['gain_margin'][1]:.3g}"
            f" | {1e3 * c['max_step']:.3f} | "
            f"{c['decoupling_r_to_Y']:.3g} | {c['decoupling_ground_to_Y_feedforward']:.3g} | "
            f"{c['decoupling_ground_to_Y_no_feedforward']:.3g} | "
            f"{'yes' if c['certified'] else 'no: ' + '; '.join(c['failed_checks'])} |")
    noted = [(g.name, n) for g in sets for n in g.certificate.get("notes", [])]
    if noted:
        lines += ["", "Notes on the analysis (not failed checks):", ""]
        lines += [f"- {name}: {n}" for name, n in noted]
    if tradeoff is not None:
        lines += [""] + tradeoff
    lines += ["", "## Gain sets", ""]
    for g in sets:
        lines += [f"- **{g.name}**: {g.description}"]
    lines += ["", "## Model", "", "```json", model.params.to_json(), "```", ""]
    return "\n".join(lines)


def tradeoff_section(model: AvisModel, sets, spec: DesignSpec) -> list[str]:
    """The trade-off tables of ``design.md`` at the design's controller step.

    Parameters
    ----------
    model : AvisModel
        The table.
    sets : list of GainSet
        The certified sets.
    spec : DesignSpec
        The design's options.
    """
    from ..design.tradeoff import (
        passive_row,
        route_table,
        step_table,
        tradeoff_markdown,
        tradeoff_row,
    )
    h = spec.controller_step
    rows = [tradeoff_row(model, g, h) for g in sets] + [passive_row(model)]
    return tradeoff_markdown(rows, step_table(model, sets), route_table(model, sets, h), h)


def run_design(out_dir, spec: DesignSpec = DesignSpec(),
               params: AvisParameters | None = None) -> dict[str, GainSet]:
    """Design and certify every gain set; write ``gains.json`` and ``design.md``.

    Parameters
    ----------
    out_dir : str or Path
        Where gains.json and design.md go.
    spec : DesignSpec
        The design's options.
    params : AvisParameters, optional
        The table (default: Table 1).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = AvisModel(params)
    sets, timings = design_all(model, spec)
    save_gains(out / "gains.json", sets, model.params.to_dict())
    (out / "design.md").write_text(design_report(sets, timings, spec, model,
                                                 tradeoff_section(model, sets, spec)))
    return {g.name: g for g in sets}


def run_figures(out_dir, gains: dict[str, GainSet] | str | Path | None = None,
                params: AvisParameters | None = None, step: float = 1e-4) -> list[Path]:
    """Write Fig. 3, Fig. 5 and the continuous-loop Fig. 4 as PNG files.

    Parameters
    ----------
    out_dir : str or Path
        Where the figures go.
    gains : dict or str or Path, optional
        Gain sets, or a gains.json (default: the design is run first).
    params : AvisParameters, optional
        The table (default: Table 1).
    step : float
        Time step of the step responses [s].
    """
    from .plotting import bode_grid, step_figure  # matplotlib only when plotting

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if gains is None:
        gains = run_design(out, params=params)
    elif not isinstance(gains, dict):
        gains = load_gains(gains)
    model = AvisModel(params)
    missing = [n for n in GAIN_SET_NAMES[:2] if n not in gains]
    if missing:
        raise KeyError(f"gain sets {missing} missing; expected {list(GAIN_SET_NAMES)}")
    cls = loops(model, [gains["its"], gains["noninteracting"]])
    f = np.logspace(-2, 3, 500)
    ground_names = [r"x_b", r"y_b", r"z_b", r"\varphi_{xb}", r"\varphi_{yb}", r"\varphi_{zb}"]
    ref_names = [r"r_x", r"r_y", r"r_z", r"r_{\varphi_x}", r"r_{\varphi_y}", r"r_{\varphi_z}"]
    paths = [bode_grid(f, {k: transmissibility(v, f) for k, v in cls.items()},
                       out / "fig3_transmissibility.png",
                       "Fig. 3: transmissibility, ground pose to top-plate pose "
                       "(noninteracting with ground feedforward)", ground_names),
             bode_grid(f, {k: positioning(v, f) for k, v in cls.items() if k != "uncontrolled"},
                       out / "fig5_positioning.png",
                       "Fig. 5: positioning, reference r to pose Y", ref_names)]
    resp = {}
    for k, v in cls.items():
        t, qb, resp[k] = ground_step_response(v, h=step)
    paths.append(step_figure(
        t, qb, resp, out / "fig4_ground_steps_continuous.png",
        "Fig. 4 (continuous closed loop): ideal ground steps of 0.01 m / 0.01 rad at "
        "t = 1..6 s"))
    return paths
