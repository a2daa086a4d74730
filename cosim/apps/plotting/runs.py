"""Figures of single runs and sweeps: a pose time response, the robustness study."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...core.parameters import AXES
from ._common import _TEX, _UNIT, STYLES, plt

__all__ = ["time_response", "robustness_figure", "sweep_spread"]


def time_response(result, path, title: str, instance: str = "plant"):
    """Pose of ``instance`` against time from a co-simulation result, one row per axis."""
    fig, axes = plt.subplots(6, 1, figsize=(10, 12), sharex=True)
    for i, axis in enumerate(AXES):
        ax = axes[i]
        key = f"{instance}.{axis}"
        if key in result.columns:
            ax.plot(result.time, result[key], color="tab:blue", lw=1.2)
        gkey = f"ground.{axis}b" if axis.startswith("phi") else f"ground.{axis}_b"
        if gkey in result.columns:
            ax.plot(result.time, result[gkey], **STYLES["ground"])
        ax.set_ylabel(f"${_TEX[axis]}$ [{_UNIT[axis]}]")
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def robustness_figure(rows, path):
    """Robustness study: cross-axis ratio and attenuation against the payload mass and the
    centre-of-mass offset, noninteracting against ITS."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    for ctrl, style in (("noninteracting", STYLES["noninteracting"]), ("its", STYLES["its"])):
        ok = [r for r in rows if r["controller"] == ctrl and r["status"] == "ok"]
        if not ok:
            continue
        m = np.array([float(r["plant.m"]) for r in ok])
        off = np.array([np.hypot(float(r["plant.com_offset[1]"]),
                                 float(r["plant.com_offset[2]"])) for r in ok])
        cross = np.array([float(r["cross_axis_ratio"]) for r in ok])
        att = np.array([float(r["attenuation_dB"]) for r in ok])
        kw = dict(color=style["color"], label=style["label"], s=18,
                  marker="o" if ctrl == "noninteracting" else "^")
        axes[0, 0].scatter(m, cross, **kw)
        axes[0, 1].scatter(off * 1e3, cross, **kw)
        axes[1, 0].scatter(m, att, **kw)
        axes[1, 1].scatter(off * 1e3, att, **kw)
    axes[0, 0].set_ylabel("cross-axis ratio, peak other DoF / peak x [rad/m]")
    axes[1, 0].set_ylabel("attenuation of the x step [dB]")
    axes[1, 0].set_xlabel("payload mass [kg]")
    axes[1, 1].set_xlabel("centre-of-mass offset in the plane [mm]")
    for ax in axes.ravel():
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=9)
    fig.suptitle("Robustness: nominal controllers on perturbed plants (mass and inertia "
                 "±30 %, centre of mass offset)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path




def sweep_spread(rows, cols, params: dict, path, title: str):
    """The spread of every numeric metric of a sweep, one panel per metric: against the
    varied parameter when one is varied, else the runs of each controller side by
    side (with their median); failed runs are left out and counted in the title.

    Parameters
    ----------
    rows : list of dict
        The sweep's rows (runs.csv).
    cols : list of str
        Its columns.
    params : dict
        ``{parameter column: (unit, meaning)}``.
    path : str or Path
        The image.
    title : str
        The figure's title.
    """
    from ..columns import COLUMNS
    metrics = [c for c in cols if c in COLUMNS and c != "vc_class"]
    varied = [c for c in cols if c in params]
    ok = [r for r in rows if r["status"] == "ok"]
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    n = len(metrics)
    ncol = min(4, n)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    for ax, m in zip(axes.flat, metrics, strict=False):
        for j, c in enumerate(ctrls):
            mine = [r for r in ok if r["controller"] == c]
            y = np.array([float(r[m]) for r in mine])
            label = Path(c).name
            if len(varied) == 1:
                x = np.array([float(r[varied[0]]) for r in mine])
                order = np.argsort(x)
                ax.plot(x[order], y[order], "o-", ms=3, lw=0.8, label=label)
            else:
                x = j + 0.15 * np.linspace(-1, 1, max(len(y), 1))[:len(y)]
                ax.plot(x, y, "o", ms=3, alpha=0.7, label=label)
                if len(y):
                    ax.plot([j - 0.3, j + 0.3], [np.median(y)] * 2, "k-", lw=1.5)
        if len(varied) == 1:
            unit = params[varied[0]][0]
            ax.set_xlabel(f"{varied[0]}" + (f" [{unit}]" if unit else ""))
        else:
            ax.set_xticks(range(len(ctrls)), [Path(c).name for c in ctrls], fontsize=7)
        unit = COLUMNS[m][0]
        ax.set_ylabel(m + (f" [{unit}]" if unit else ""), fontsize=8)
        ax.grid(True, lw=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    failed = len(rows) - len(ok)
    fig.suptitle(title + (f" ({failed} failed, not shown)" if failed else ""))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
