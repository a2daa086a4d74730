"""Shared pieces of the figures: the Agg backend, line styles, units and the grid's legend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ...core.parameters import AXES  # noqa: E402

__all__ = ["STYLES", "plt"]

#: One line style per controller, used in every figure.
STYLES = {
    "uncontrolled": dict(color="0.45", ls="--", lw=1.2, label="uncontrolled"),
    "its": dict(color="tab:red", ls=":", lw=1.8, label="LMI ITS"),
    "noninteracting": dict(color="tab:blue", ls="-", lw=1.4, label="LMI noninteracting"),
    "paper-its": dict(color="tab:orange", ls="-.", lw=1.2, label="paper ITS (35)"),
    "paper-noninteracting": dict(color="tab:green", ls="-", lw=1.0,
                                 label="paper noninteracting (32)"),
    "ground": dict(color="k", ls=(0, (6, 2, 1, 2)), lw=1.0, label="bottom plate"),
}

_UNIT = {a: ("m" if i < 3 else "rad") for i, a in enumerate(AXES)}
_TEX = {"x": "x", "y": "y", "z": "z", "phi_x": r"\varphi_x", "phi_y": r"\varphi_y",
        "phi_z": r"\varphi_z"}


def _db(H):
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.maximum(np.abs(H), 1e-300))


def _finish_grid(fig, handles, labels, title, path, margins=None):
    """One legend above a grid of axes, the title, and the file; returns its path.

    ``margins`` (``Figure.subplots_adjust``'s arguments) place the axes where a grid's
    labels are known to fit; without them the layout is measured (``tight_layout``,
    which costs seconds on a 6 x 6 grid of log axes)."""
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=10,
               bbox_to_anchor=(0.5, 0.985))
    fig.suptitle(title, y=0.998, fontsize=12)
    if margins is None:
        fig.tight_layout(rect=(0, 0, 1, 0.965))
    else:
        fig.subplots_adjust(**margins)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


