"""Design figures: the Bode grids of Fig. 3 and 5, and the time response of Fig. 4."""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import LogLocator

from ...core.parameters import AXES
from ._common import _TEX, _UNIT, STYLES, _db, _finish_grid, plt

__all__ = ["bode_grid", "step_figure"]


def bode_grid(freqs_hz, responses: dict, path, title: str, input_names, floor_db=-150.0,
              top_db=30.0):
    """6x6 grid of Bode magnitudes; ``responses[name]`` has shape ``(nf, 6, 6)``.

    Row ``i`` is output ``Y_i``, column ``j`` input ``j``. Magnitudes below
    ``floor_db`` (structural zeros, decoupled channels) are drawn at the floor.

    Parameters
    ----------
    freqs_hz : array_like
        Frequencies [Hz].
    responses : dict
        Name -> frequency response, shape (nf, 6, 6).
    path : str or Path
        The image file.
    title : str
        The figure's title.
    input_names : sequence of str
        Names of the inputs (columns).
    floor_db, top_db : float
        Range of the magnitude axes [dB].
    """
    fig, axes = plt.subplots(6, 6, figsize=(17, 13), sharex=True, sharey=True)
    for name, H in responses.items():
        mag = np.maximum(_db(H), floor_db)
        for i in range(6):
            for j in range(6):
                axes[i, j].semilogx(freqs_hz, mag[:, i, j], **STYLES[name])
    for i in range(6):
        for j in range(6):
            ax = axes[i, j]
            ax.grid(True, which="both", lw=0.3)
            ax.set_ylim(floor_db - 5, top_db)
            if i == 0:
                ax.set_title(f"from ${input_names[j]}$", fontsize=10)
            if j == 0:
                ax.set_ylabel(f"${_TEX[AXES[i]]}$ [dB]", fontsize=10)
            if i == 5:
                ax.set_xlabel("frequency [Hz]")
            ax.tick_params(labelsize=7)
    # minor lines at 2 and 5 of each decade (the shared axes share the locator): the
    # full 2..9 set is 5000 tick objects over the grid, most of the figure's time
    axes[0, 0].xaxis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    # shared axes: tick labels on the outer ones only, so the margins are fixed
    return _finish_grid(fig, handles, labels, title, path, margins=dict(
        left=0.045, right=0.995, bottom=0.045, top=0.93, wspace=0.06, hspace=0.1))


def step_figure(t, ground, responses: dict, path, title: str, zoom=("its", "noninteracting"),
                own_window: float = 1.0):
    """Fig. 4 layout: pose vs time, all controllers (left) and a zoom on the
    cross-axis motion of ``zoom`` controllers (right).

    ``ground`` and ``responses[name]`` have shape ``(len(t), 6)``.

    Parameters
    ----------
    t : array_like
        Times [s].
    ground : array_like, shape (n, 6)
        The ground pose.
    responses : dict
        Controller -> pose, shape (n, 6).
    path : str or Path
        The image file.
    title : str
        The figure's title.
    zoom : sequence of str
        Controllers whose cross-axis motion is zoomed.
    own_window : float
        Length of the zoom after each step [s].
    """
    fig, axes = plt.subplots(6, 2, figsize=(14, 13), sharex=True)
    for i, axis in enumerate(AXES):
        unit = _UNIT[axis]
        left, right = axes[i]
        left.plot(t, ground[:, i], **STYLES["ground"])
        for name, Y in responses.items():
            left.plot(t, Y[:, i], **STYLES[name])
        left.set_ylabel(f"${_TEX[axis]}$ [{unit}]")
        # zoom on cross-axis motion: hide the second after each own-axis step
        own = np.zeros(t.size, bool)
        for k in np.flatnonzero(np.diff(ground[:, i]) != 0) + 1:
            own |= (t >= t[k]) & (t < t[k] + own_window)
        lim = 0.0
        for name in zoom:
            if name in responses:
                right.plot(t, responses[name][:, i], **STYLES[name])
                lim = max(lim, float(np.max(np.abs(responses[name][~own, i]), initial=0.0)))
        # below 1 nm / 1 nrad there is only round-off to see
        lim = max(lim, 1e-9)
        right.set_ylim(-1.3 * lim, 1.3 * lim)
        right.set_ylabel(f"${_TEX[axis]}$ [{unit}] (zoom)")
        for ax in (left, right):
            ax.grid(True, lw=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].set_title("(a) uncontrolled vs controlled")
    axes[0, 1].set_title("(b) cross-axis motion, zoomed")
    handles, labels = [], []
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    return _finish_grid(fig, handles, labels, title, path)


