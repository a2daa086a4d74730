"""Bench figures: the interface layout, VC chart, transmissibility, time responses, faults."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...core.parameters import AXES
from ._common import _TEX, plt

__all__ = ["interface_layout", "vc_chart", "transmissibility_chart", "bench_time_response",
           "fault_bars"]


def interface_layout(path, params=None):
    """Top and side views of the springs, actuators (arrows along their positive force;
    a dot or a cross across the page) and sensors, at the parameters' positions (the
    interface document's figure).

    Parameters
    ----------
    path : str or Path
        The image file.
    params : AvisParameters, optional
        The table (default: Table 1).
    """
    from ..core.parameters import ACTUATORS, AvisParameters
    p = AvisParameters() if params is None else params
    act, sen, spr = p.actuator_positions, p.sensor_positions, p.spring_positions
    dirs = p.actuator_directions
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 5.2),
                                    gridspec_kw={"width_ratios": [1.25, 1]})
    a, b = p.a, p.b
    for ax, (i, j), title, labels in ((top, (0, 1), "top view (z up, out of the page)",
                                       ("x [m]", "y [m]")),
                                      (side, (0, 2), "side view (y into the page)",
                                       ("x [m]", "z [m]"))):
        ax.scatter(spr[:, i], spr[:, j], marker="s", s=60, color="0.5", label="springs")
        for k in range(len(ACTUATORS)):
            d = dirs[k]
            if abs(d[i]) + abs(d[j]) > 0:       # in the plane: an arrow along the axis
                ax.annotate("", xy=(act[k, i] + 0.12 * d[i], act[k, j] + 0.12 * d[j]),
                            xytext=(act[k, i], act[k, j]),
                            arrowprops=dict(arrowstyle="-|>", color="tab:blue", lw=1.6))
            else:           # across the plane: a dot out of the page, a cross into it
                out = np.cross(np.eye(3)[i], np.eye(3)[j])
                ax.plot(act[k, i], act[k, j], "o", mfc="white", mec="tab:blue", ms=11)
                ax.plot(act[k, i], act[k, j], "." if d @ out > 0 else "x",
                        color="tab:blue", ms=5 if d @ out > 0 else 7)
        at: dict = {}                 # actuators that coincide in this view share a label
        for k, name in enumerate(ACTUATORS):
            at.setdefault((round(act[k, i], 6), round(act[k, j], 6)), []).append(name)
        for (x0, y0), names in at.items():
            ax.annotate(", ".join(names), (x0, y0), textcoords="offset points",
                        xytext=(6, -12), fontsize=8, color="tab:blue")
        ax.scatter(sen[:, i], sen[:, j], marker="x", s=40, color="tab:red",
                   label="sensors d, s (at their actuators by default)", zorder=3)
        ax.plot(0, 0, "k+", ms=12)
        ax.annotate("centre of mass", (0, 0), textcoords="offset points", xytext=(6, 6),
                    fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        pts = np.vstack([spr[:, [i, j]], act[:, [i, j]], act[:, [i, j]] + 0.12 * dirs[:, [i, j]]])
        lo, hi = pts.min(axis=0) - 0.08, pts.max(axis=0) + 0.08
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    top.add_patch(plt.Rectangle((-a, -b), 2 * a, 2 * b, fill=False, ls=":", color="0.5"))
    top.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=8)
    fig.suptitle("Actuators (blue): arrow along the positive force, dot out of the page, "
                 "cross into it; sensors (red)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# --- bench report -------------------------------------------------------------------
_MICRO = {a: ("µm" if i < 3 else "µrad") for i, a in enumerate(AXES)}
_AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def vc_chart(fc, curves: dict, classes: dict, path, title: str):
    """One-third-octave RMS velocity [µm/s] per band against the VC criterion lines.

    ``curves``: label -> band values [m/s] (the first is drawn boldest); ``classes``:
    name -> limit [m/s], drawn as horizontal lines.

    Parameters
    ----------
    fc : array_like
        Band centres [Hz].
    curves : dict
        Label -> band values [m/s].
    classes : dict
        Criterion -> limit [m/s].
    path : str or Path
        The image file.
    title : str
        The figure's title.
    """
    fig, ax = plt.subplots(figsize=(8.5, 5))
    styles = [dict(color="tab:blue", lw=2.2, marker="o", ms=4),
              dict(color="0.45", lw=1.4, ls="--", marker="s", ms=3),
              dict(color="k", lw=1.0, ls=":", marker="^", ms=3)]
    for (label, values), st in zip(curves.items(), styles, strict=False):
        ax.plot(fc, np.asarray(values) * 1e6, label=label, **st)
    for name, lim in sorted(classes.items(), key=lambda kv: -kv[1]):
        ax.axhline(lim * 1e6, color="tab:red", lw=0.7, alpha=0.6)
        ax.annotate(name, (fc[-1], lim * 1e6), textcoords="offset points", xytext=(4, -3),
                    fontsize=7, color="tab:red", annotation_clip=False)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("one-third-octave band centre [Hz]")
    ax.set_ylabel("RMS velocity in the band [µm/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def transmissibility_chart(curves: dict, sine: dict, path, title: str,
                           min_coherence: float = 0.9):
    """Transmissibility [dB] per axis: the broadband H1 curves (controlled and passive;
    solid where the coherence is at least ``min_coherence``, faint elsewhere), the
    steady-state sine points and the requirement (the largest allowed controlled value).

    Parameters
    ----------
    curves : dict
        Axis -> dict(f, controlled_dB, passive_dB, controlled_coherence,
        passive_coherence); may be empty.
    sine : dict
        Axis -> dict(freqs, controlled_dB, passive_dB, limit_dB); may be empty.
    path : str or Path
        The image file.
    title : str
        The figure's title.
    min_coherence : float
        Coherence below which a curve is drawn faint.
    """
    axes_shown = [a for a in _TEX if a in curves or a in sine]
    n = max(1, len(axes_shown))
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.9 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, axis in zip(axes.flat, axes_shown, strict=False):
        c = curves.get(axis, {})
        f = np.asarray(c.get("f", []))
        for key, color, label in (("passive", "0.45", "passive (H1)"),
                                  ("controlled", "tab:blue", "controlled (H1)")):
            if f"{key}_dB" not in c:
                continue
            y = np.asarray(c[f"{key}_dB"], float)
            good = np.asarray(c[f"{key}_coherence"]) >= min_coherence
            ax.semilogx(f, y, color=color, lw=0.6, alpha=0.35)
            ax.semilogx(f, np.where(good, y, np.nan), color=color, lw=1.6, label=label)
        d = sine.get(axis)
        if d and d["freqs"]:
            fs = np.asarray(d["freqs"])
            ax.semilogx(fs, d["passive_dB"], "s", color="0.3", mfc="none", ms=7,
                        label="passive (sine)")
            ax.semilogx(fs, d["controlled_dB"], "o", color="tab:blue", mfc="none", ms=7,
                        label="controlled (sine)")
            ax.semilogx(fs, d["limit_dB"], "v", color="tab:red", ms=7,
                        label="requirement (controlled at most)")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"|${_TEX[axis]}$ / ground| [dB]")
        ax.set_title(f"ground along {axis}", fontsize=10)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def bench_time_response(t, controlled, passive, path, title: str, window=(1.0, 2.0)):
    """Ground-step responses a reader can see: the passive table on its scale, the
    controlled one on its own (µm, µrad), and the cross-axis motion during the x step.

    ``controlled`` and ``passive``: arrays (n, 6) of the pose.

    Parameters
    ----------
    t : array_like
        Times [s].
    controlled, passive : array_like, shape (n, 6)
        The pose, with the controller and without.
    path : str or Path
        The image file.
    title : str
        The figure's title.
    window : (float, float)
        The zoomed window of the x step [s].
    """
    t = np.asarray(t)
    C, P = np.asarray(controlled) * 1e6, np.asarray(passive) * 1e6
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(9, 10))
    for i, axis in enumerate(AXES):
        a.plot(t, P[:, i] / 1e3, color=_AXIS_COLORS[i], lw=1.0, label=axis)
        b.plot(t, C[:, i], color=_AXIS_COLORS[i], lw=1.2, label=axis)
    a.set_title("passive table (no controller)", fontsize=10)
    a.set_ylabel("pose [mm, mrad]")
    b.set_title("controlled, on its own scale", fontsize=10)
    b.set_ylabel("pose [µm, µrad]")
    sel = (t >= window[0]) & (t < window[1])
    for i, axis in enumerate(AXES[1:], start=1):
        c.plot(t[sel], C[sel, i], color=_AXIS_COLORS[i], lw=1.2, label=axis)
    c.set_title(f"controlled cross-axis motion during the x step ({window[0]:g}–"
                f"{window[1]:g} s), zoomed", fontsize=10)
    c.set_ylabel(f"[{_MICRO['y']}, {_MICRO['phi_x']}]")
    c.set_xlabel("time [s]")
    for ax in (a, b, c):
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, ncol=6, loc="upper right")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def fault_bars(labels, peaks, ends, base_peak: float, base_end: float, path, title: str,
               bounded=None):
    """Each fault's peak and end pose against the fault-free run (log scale, µm/µrad).

    A fault whose run did not stay bounded (``bounded`` false, or no finite peak) gets
    no bars but a red "diverged" mark; values below the axis floor sit on it.

    Parameters
    ----------
    labels : sequence of str
        The faults.
    peaks, ends : sequence of float
        Peak and end pose of each fault's run [m or rad].
    base_peak, base_end : float
        The same for the fault-free run.
    path : str or Path
        The image file.
    title : str
        The figure's title.
    bounded : sequence of bool, optional
        Whether each run stayed bounded.
    """
    y = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(labels) + 1.8))
    pk = np.asarray(peaks, float) * 1e6
    en = np.asarray(ends, float) * 1e6
    ok = np.isfinite(pk) & (np.ones(len(pk), bool) if bounded is None
                            else np.asarray(bounded, bool))
    finite = np.concatenate([pk[ok], en[ok], [base_peak * 1e6]])
    floor = max(finite[finite > 0].min() / 100 if np.any(finite > 0) else 1e-6, 1e-9)
    ax.barh(y[ok] - 0.2, np.maximum(pk[ok], floor), height=0.38, color="tab:blue",
            label="peak pose")
    ax.barh(y[ok] + 0.2, np.maximum(en[ok], floor), height=0.38, color="tab:orange",
            label="pose at the end")
    for k in np.flatnonzero(~ok):
        ax.annotate("diverged (not bounded)", (floor, y[k]), xytext=(6, -3),
                    textcoords="offset points", color="tab:red", fontsize=8, weight="bold")
    ax.axvline(base_peak * 1e6, color="tab:blue", ls="--", lw=1, label="fault-free peak")
    if base_end * 1e6 > floor:
        ax.axvline(base_end * 1e6, color="tab:orange", ls=":", lw=1, label="fault-free end")
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlim(left=floor)
    ax.set_xlabel("largest |pose| over the axes [µm, µrad]; bars at the left edge are "
                  "below it")
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="x", which="both", lw=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
