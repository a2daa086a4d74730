"""The design and figures jobs behind the command line, as plain functions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.gains import GAIN_SET_NAMES, GainSet, load_gains, save_gains
from ..core.model import AvisModel
from ..core.parameters import AvisParameters
from ..design.analysis import ground_step_response, loops, positioning, transmissibility
from ..design.certify import NORMALISATION
from ..design.defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
from ..design.spec import DEFAULT_SPEC
from ..design.synthesis import DECOUPLING_BAND_HZ, DesignSpec, design_all

__all__ = ["run_design", "run_figures", "design_report", "tradeoff_section", "write_tradeoff"]


def _fmt(x, digits=4):
    return "n/a" if x is None else f"{x:.{digits}g}"


def _ms(x):
    return "n/a" if x is None else f"{1e3 * x:.3f}"


def _spec_lines(spec: DesignSpec) -> list[str]:
    r = spec.region
    h, N = spec.controller_step, spec.delay_steps
    return [
        "## Specification", "",
        f"- loop: controller step h = {h:g} s with {N} step(s) from a sample to its force "
        "(1: the controller FMU's own computation delay), exact plant steps with the "
        "ground ramped, forward-Euler integrator",
        f"- noninteracting set, designed on that sampled loop per axis: the mean "
        f"transmissibility over {spec.isolation_band_hz[0]:g}-{spec.isolation_band_hz[1]:g}"
        f" Hz (dB) minimised, under: every sampled pole decays at >= {r.alpha:g} rad/s "
        f"with equivalent damping >= {r.zeta_min:g} (poles that decay e-fold per step "
        f"exempt from the damping); delay margin >= {DELAY_MARGIN_TARGET} step and gain "
        f"margin covering {GAIN_MARGIN_TARGET[0]:g}..{GAIN_MARGIN_TARGET[1]:g}, both "
        f"still decaying at {spec.margin_decay:g} rad/s, at every step up to "
        f"{spec.cover_step:g} s; peak force after an ideal step "
        f"of the axis's own ground <= {spec.effort_limit:g} times its static spring force; "
        f"a reference step of {spec.reference_step:g} m or rad on any axis (the bench's "
        f"sequence: one axis after the other, 1 s apart, the earlier ones held) asks at most "
        f"{spec.reference_force_limit:g} N of an actuator and settles to 2 % within "
        f"{spec.reference_settling_time:g} s (certified on the assembled loop: "
        "reference_peak_force, reference_settling_time)",
        f"- ITS (continuous LMI, Eq. 33-34): L2 gain from the ground w = [e; de / "
        f"(K_ii/D_ii)] (springs and dampers, cross terms included) to z = [Y; rho W(s) "
        f"diag(K)^-1 U], rho = {spec.effort_weight:g}, W(s) = s / (s + a), a = 2 pi "
        f"{spec.effort_corner_hz:g} Hz; pole region Re s <= -{r.alpha:g} rad/s, damping >= "
        f"{r.zeta_min:g}, |s| <= omega_max = {r.omega_max:g} rad/s, narrowed until its "
        f"sampled loop meets the margin targets up to {spec.cover_step:g} s "
        "(design_region in gains.json)",
        f"- solver: {spec.solver.solver}, tolerance {spec.solver.tol:g}, strictness "
        f"margin {spec.solver.margin:g}", ""]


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
    lines = [
        "# Controller design report", "",
        f"Design time, both designs and the certification of all four gain sets: "
        f"**{timings['total']:.2f} s** (noninteracting {timings['noninteracting']:.2f} s, "
        f"ITS {timings['its']:.2f} s, certification {timings['certification']:.2f} s).", ""]
    lines += _spec_lines(spec)
    lines += [
        "## Certificates", "",
        "Every figure is recomputed from the gains, independently of the design: "
        "`hinf` (continuous loop) and `hinf_sampled` (sampled loop, ground steps at the "
        "samples) are H-infinity norms by SLICOT ab13dd; `gamma_bound` is the "
        "bounded-real-lemma LMI bound on the rebuilt continuous loop (LMI designs); "
        "the poles are the eigenvalues of the loops. Region: the sampled poles for the "
        "noninteracting set (designed on the sampled loop), the continuous poles for the "
        "others. max_step: the largest step up to which the margin targets hold with "
        f"{spec.margin_decay:g} rad/s of decay (what the controller FMU enforces); "
        "stability_step: the edge of stability.", "",
        f"Decoupling ({NORMALISATION}): worst off-diagonal over diagonal, for the "
        f"continuous loop over {DECOUPLING_BAND_HZ[0]:g}-{DECOUPLING_BAND_HZ[1]:g} Hz and "
        "for the sampled loop below 100 Hz and up to the Nyquist frequency.", "",
        "| gain set | hinf | hinf_sampled | gamma_bound | rho(sampled) | slowest decay "
        "[rad/s] | least damping | in region | delay margin | gain margin | max_step [ms] "
        "| stability_step [ms] | r->Y cont / <100 Hz / Nyquist | ground->Y ff cont / "
        "<100 Hz | certified |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in sets:
        c = g.certificate
        disc = c.get("design_method") == "discrete"
        region = c["in_sampled_pole_region"] if disc else c["in_pole_region"]
        pr = c.get("sampled_pole_region", {})
        gm = c.get("gain_margin")
        lines.append(
            f"| {g.name} | {_fmt(c['hinf'], 6)} | {_fmt(c.get('hinf_sampled'), 6)} | "
            f"{_fmt(g.gamma_bound, 7)} | {c['sampled_spectral_radius']:.6f} | "
            f"{_fmt(pr.get('decay'))} | {_fmt(pr.get('damping'), 3)} | "
            f"{'yes' if region else 'no'} ({'sampled' if disc else 'continuous'}) | "
            f"{c.get('delay_margin_steps', 'n/a')} | "
            f"{'n/a' if gm is None else f'{gm[0]:.3g}..{gm[1]:.3g}'} | "
            f"{_ms(c.get('max_step'))} | {_ms(c.get('stability_step'))} | "
            f"{c['decoupling_r_to_Y']:.3g} / "
            f"{_fmt(c.get('decoupling_r_to_Y_sampled_below_100Hz'), 3)} / "
            f"{_fmt(c.get('decoupling_r_to_Y_sampled'), 3)} | "
            f"{c['decoupling_ground_to_Y_feedforward']:.3g} / "
            f"{_fmt(c.get('decoupling_ground_to_Y_feedforward_sampled_below_100Hz'), 3)} | "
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
    h, N = spec.controller_step, spec.delay_steps
    rows = [tradeoff_row(model, g, h, N) for g in sets] + [passive_row(model)]
    return tradeoff_markdown(rows, step_table(model, sets, delay=N),
                             route_table(model, sets, h), h, N)


def write_tradeoff(out_dir, model: AvisModel, spec: DesignSpec) -> list[Path]:
    """The rate x latency trade-off: ``tradeoff.md``, ``tradeoff.csv``, ``tradeoff.png``.

    Parameters
    ----------
    out_dir : str or Path
        Where they go.
    model : AvisModel
        The table.
    spec : DesignSpec
        The specification (its step and delay vary over the grid).
    """
    import time

    from ..design.tradeoff_grid import grid_markdown, tradeoff_grid, write_grid_csv
    from .plotting import tradeoff_figure

    out = Path(out_dir)
    t0 = time.perf_counter()
    rows = tradeoff_grid(model, spec)
    lines = grid_markdown(rows, spec)
    lines += [f"Designed and measured in {time.perf_counter() - t0:.1f} s.", ""]
    md = out / "tradeoff.md"
    md.write_text("\n".join(lines))
    return [md, write_grid_csv(rows, out / "tradeoff.csv"),
            tradeoff_figure(rows, out / "tradeoff.png")]


def run_design(out_dir, spec: DesignSpec = DEFAULT_SPEC,
               params: AvisParameters | None = None,
               tradeoff: bool = True) -> dict[str, GainSet]:
    """Design and certify every gain set; write ``gains.json``, ``design.md`` and the trade-off.

    Parameters
    ----------
    out_dir : str or Path
        Where gains.json, design.md and tradeoff.md/.csv/.png go.
    spec : DesignSpec
        The design's options.
    params : AvisParameters, optional
        The table (default: Table 1).
    tradeoff : bool
        Also design and measure the rate x latency grid (:func:`write_tradeoff`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = AvisModel(params)
    sets, timings = design_all(model, spec)
    save_gains(out / "gains.json", sets, model.params.to_dict())
    (out / "design.md").write_text(design_report(sets, timings, spec, model,
                                                 tradeoff_section(model, sets, spec)))
    if tradeoff:
        write_tradeoff(out, model, spec)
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
        gains = run_design(out, params=params, tradeoff=False)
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
