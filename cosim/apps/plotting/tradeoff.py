"""Trade-off figure: isolation, peak force and margins of the discrete design per rate, latency."""

from __future__ import annotations

import numpy as np

from ._common import plt

__all__ = ["tradeoff_figure"]

_FREQ_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_DELAY_STYLES = {1: "-", 2: "--"}


def tradeoff_figure(rows, path, title: str = "Noninteracting design per controller rate "
                    "and latency (sampled loop)"):
    """Four panels against the controller rate, one line style per latency.

    (a) the worst axis's sampled transmissibility at each grid frequency [dB];
    (b) the peak actuator force for a 0.01 m ground step, ideal and with a 20 ms
    rise, and over the bench's positioning steps [N]; (c) the delay margin [steps],
    with the target; (d) the gain margin's
    range, with the target range shaded.

    Parameters
    ----------
    rows : list of GridRow
        :func:`cosim.design.tradeoff_grid.tradeoff_grid`.
    path : str or Path
        The image file.
    title : str
        The figure's title.
    """
    from pathlib import Path

    from ...design.defaults import DELAY_MARGIN_TARGET, GAIN_MARGIN_TARGET
    from ...design.tradeoff_grid import GRID_FREQS_HZ

    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    (a, b), (c, d) = ax
    for delay in sorted({r.delay for r in rows}):
        sel = [r for r in rows if r.delay == delay and r.error is None]
        if not sel:
            continue
        rate = np.array([r.rate_hz for r in sel]) / 1e3
        ls = _DELAY_STYLES.get(delay, ":")
        worst = np.array([r.T_dB.max(axis=1) for r in sel])        # (rates, freqs)
        for j, f in enumerate(GRID_FREQS_HZ):
            a.plot(rate, worst[:, j], ls=ls, marker="o", color=_FREQ_COLOURS[j % 4],
                   label=f"{f:g} Hz, latency {delay}")
        b.plot(rate, [r.peak_force_ideal for r in sel], ls=ls, marker="o", color="k",
               label=f"ideal step, latency {delay}")
        b.plot(rate, [r.peak_force_rise for r in sel], ls=ls, marker="s", color="0.5",
               label=f"20 ms rise, latency {delay}")
        b.plot(rate, [np.nan if r.reference_force is None else r.reference_force
                      for r in sel], ls=ls, marker="^", color="tab:purple",
               label=f"reference steps, latency {delay}")
        c.plot(rate, [r.delay_margin_steps for r in sel], ls=ls, marker="o", color="k",
               label=f"latency {delay}")
        gm = np.array([r.gain_margin for r in sel])
        d.plot(rate, gm[:, 0], ls=ls, marker="v", color="k", label=f"lower, latency {delay}")
        d.plot(rate, gm[:, 1], ls=ls, marker="^", color="k", label=f"upper, latency {delay}")
    c.axhline(DELAY_MARGIN_TARGET, color="tab:red", lw=1, label="target")
    d.axhspan(*GAIN_MARGIN_TARGET, color="tab:green", alpha=0.15, label="target range")
    d.set_yscale("log")
    labels = ("(a) worst axis's transmissibility [dB]", "(b) peak actuator force [N]",
              "(c) delay margin [steps]", "(d) gain margin")
    for axis, label in zip(ax.ravel(), labels, strict=True):
        axis.set_xscale("log", base=2)
        rates = sorted({r.rate_hz / 1e3 for r in rows})
        axis.set_xticks(rates, [f"{x:g}" for x in rates])
        axis.set_xlabel("controller rate [kHz]")
        axis.set_title(label, fontsize=10)
        axis.grid(True, which="both", lw=0.3)
        axis.legend(fontsize=7)
    fig.suptitle(title, fontsize=12)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
