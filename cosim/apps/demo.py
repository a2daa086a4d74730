"""Co-simulated scenarios of the demo: Fig. 4 from the FMUs, and the summary table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.parameters import AXES, CONTROLLER_STEP
from ..run.master import simulate
from ..run.scenarios import scenario
from .columns import attenuation_db

__all__ = ["run_demo", "run_cosim_figures", "axis_step_summary", "residue_ratios",
           "write_summary"]

CONTROLLER_LABEL = {"none": "uncontrolled", "its": "its", "noninteracting": "noninteracting"}
POSE_KEYS = [f"plant.{a}" for a in AXES]
GROUND_KEYS = ["ground.x_b", "ground.y_b", "ground.z_b", "ground.phi_xb", "ground.phi_yb",
               "ground.phi_zb"]


def run_demo(out_dir, spec=None) -> list[Path]:
    """The main job: design and certify the gains, build the four FMUs into
    ``out_dir/fmus`` from them, write the design figures, the co-simulated Fig. 4 and
    the summary. Returns every file written.

    Parameters
    ----------
    out_dir : str or Path
        The output folder.
    spec : DesignSpec, optional
        The design's options (default: the defaults).
    """
    from ..run.progress import progress
    from .fmus import build_fmus
    from .workflow import run_design, run_figures

    out = Path(out_dir)
    with progress(total=5, desc="demo", unit="job") as bar:
        bar.set_postfix_str("design")
        sets = run_design(out, *([] if spec is None else [spec]))
        bar.update()
        bar.set_postfix_str("FMUs")
        fmus = build_fmus(out / "fmus", out / "gains.json")
        bar.update()
        bar.set_postfix_str("figures")
        paths = run_figures(out, sets)
        bar.update()
        bar.set_postfix_str("co-simulated Fig. 4")
        paths += run_cosim_figures(out, out / "fmus")
        bar.update()
        bar.set_postfix_str("summary")
        paths += write_summary(out, out / "fmus")
        bar.update()
    return [out / "gains.json", out / "design.md", *fmus, *paths]


def _pose(res):
    return np.column_stack([res[k] for k in POSE_KEYS])


def run_cosim_figures(out_dir, fmu_dir, step=CONTROLLER_STEP, progress=False) -> list[Path]:
    """Fig. 4 from co-simulation: ideal steps and 20 ms raised-cosine steps.

    Parameters
    ----------
    out_dir : str or Path
        Where the figures go.
    fmu_dir : str or Path
        Folder of the FMUs.
    step : float
        Communication step [s].
    progress : bool
        Show progress.
    """
    from .plotting import step_figure

    out = Path(out_dir)
    paths = []
    for rise, tag in ((0.0, "ideal"), (0.02, "rise20ms")):
        resp, t, qb = {}, None, None
        for ctrl in ("none", "its", "noninteracting"):
            res = simulate(scenario("paper-steps", fmu_dir, ctrl, step=step, rise_time=rise,
                                    record=POSE_KEYS + GROUND_KEYS), progress=progress)
            resp[CONTROLLER_LABEL[ctrl]] = _pose(res)
            t = res.time
            qb = np.column_stack([res[k] for k in GROUND_KEYS])
        what = "ideal ground steps" if rise == 0 else "raised-cosine ground steps (20 ms rise)"
        paths.append(step_figure(
            t, qb, resp, out / f"fig4_cosim_{tag}.png",
            f"Fig. 4 (co-simulation of the FMUs, h = {step:g} s): {what} of 0.01 m / 0.01 rad "
            "at t = 1..6 s"))
    return paths


def axis_step_summary(fmu_dir, step=CONTROLLER_STEP, rise_time=0.0, controllers=("none", "its",
                                                                      "noninteracting")):
    """One co-simulation per axis and controller: a 0.01 ground step at t = 1 s, to 2 s.

    Per row: the controller, the stepped axis, the peak of that axis, its
    attenuation ``20 log10(0.01 / peak)`` in dB (positive: the table moves less than
    the ground, :func:`cosim.apps.columns.attenuation_db`), and the largest motion of
    any other axis (cross-axis), with the axis that shows it.

    Parameters
    ----------
    fmu_dir : str or Path
        Folder of the FMUs.
    step : float
        Communication step [s].
    rise_time : float
        Rise time of the ground steps [s].
    controllers : sequence of str
        Controllers to run.
    """
    rows = []
    for ctrl in controllers:
        for j, axis in enumerate(AXES):
            start = {f"step_amplitude[{i + 1}]": (0.01 if i == j else 0.0) for i in range(6)}
            start.update({f"step_time[{i + 1}]": 1.0 for i in range(6)})
            spec = scenario("paper-steps", fmu_dir, ctrl, step=step, stop=2.0,
                            rise_time=rise_time, record=POSE_KEYS)
            spec.instances[0].start_values.update(start)
            P = np.abs(_pose(simulate(spec)))
            peaks = P.max(axis=0)
            others = [i for i in range(6) if i != j]
            k = others[int(np.argmax(peaks[others]))]
            rows.append({"controller": CONTROLLER_LABEL[ctrl], "step_axis": axis,
                         "own_peak": float(peaks[j]),
                         "attenuation_dB": float(attenuation_db(0.01, peaks[j])),
                         "cross_axis": AXES[k], "cross_peak": float(peaks[k])})
    return rows


def residue_ratios(fmu_dir, steps=(5e-4, 2.5e-4, 1.25e-4), rise_time=0.02):
    """Noninteracting loop, x ground step: peak phi_y per peak x for several steps.

    Parameters
    ----------
    fmu_dir : str or Path
        Folder of the FMUs.
    steps : sequence of float
        Communication steps to compare [s].
    rise_time : float
        Rise time of the ground steps [s].
    """
    out = []
    for h in steps:
        spec = scenario("paper-steps", fmu_dir, "noninteracting", step=h, stop=1.6,
                        rise_time=rise_time, record=["plant.x", "plant.phi_y"])
        res = simulate(spec)
        out.append((h, float(np.abs(res["plant.phi_y"]).max() / np.abs(res["plant.x"]).max())))
    return out


def write_summary(out_dir, fmu_dir, step=CONTROLLER_STEP) -> list[Path]:
    """``summary.md`` and ``summary.csv``: attenuation and cross-axis peaks per controller.

    Parameters
    ----------
    out_dir : str or Path
        Where summary.md and summary.csv go.
    fmu_dir : str or Path
        Folder of the FMUs.
    step : float
        Communication step [s].
    """
    out = Path(out_dir)
    lines = ["# Co-simulation summary", "",
             f"Co-simulation of the FMUs at h = {step:g} s. One run per axis and "
             "controller: a ground step of 0.01 m or 0.01 rad along that axis at t = 1 s, "
             "recorded to t = 2 s. Attenuation is 20 log10(0.01 / peak of the stepped axis), "
             "positive when the table moves less than the ground; "
             "cross-axis is the largest peak of any other axis (m or rad).", ""]
    csv_rows = []
    for rise in (0.0, 0.02):
        rows = axis_step_summary(fmu_dir, step, rise)
        lines += [f"## {'Ideal steps' if rise == 0 else 'Raised-cosine steps, 20 ms rise'}", "",
                  "| controller | step axis | own peak | attenuation [dB] | worst cross axis | "
                  "cross-axis peak |", "|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['controller']} | {r['step_axis']} | {r['own_peak']:.4g} | "
                         f"{r['attenuation_dB']:.1f} | {r['cross_axis']} | "
                         f"{r['cross_peak']:.3g} |")
            csv_rows.append({"rise_time": rise, **r})
        lines.append("")
    ratios = residue_ratios(fmu_dir)
    lines += ["## Cross-axis residue of the noninteracting loop against the step size", "",
              "x ground step with a 20 ms rise: peak phi_y [rad] per peak x [m]. The "
              "feedforward cancels the cross-axis ground forces in continuous time; what is "
              "left is a sampling effect and shrinks in proportion to h. With ideal steps the "
              "damper impulse moves phi_y under any sampled controller.", "",
              "| h [s] | phi_y / x |", "|---|---|"]
    lines += [f"| {h:g} | {r:.4g} |" for h, r in ratios]
    lines.append("")
    md = out / "summary.md"
    md.write_text("\n".join(lines))
    csv = out / "summary.csv"
    keys = list(csv_rows[0])
    csv.write_text(",".join(keys) + "\n" + "\n".join(
        ",".join(str(r[k]) for k in keys) for r in csv_rows) + "\n")
    return [md, csv]
