"""The paper's printed gains, Eq. (32) and (35), read as docs/theory.md says."""

from __future__ import annotations

import numpy as np

from .gains import GainSet

__all__ = ["paper_noninteracting", "paper_its", "PAPER_C_SUM_CX", "PRESETS"]

#: The unreadable velocity entry F[5,1] of Eq. (32) is c * sum(c_x) in the authors'
#: convention, where the printed couplings (k*c = 2836) show that their "sum" of
#: the four springs is one spring's value: 0.2 m * 100 N s/m.
PAPER_C_SUM_CX = 0.2 * 100.0


def paper_noninteracting() -> GainSet:
    """Eq. (32): noninteracting gains, with ``G[4,4] = 81818216.496`` (docs/theory.md)."""
    Fq = np.diag([44984006.525, 44988623.006, 44981212.885,
                  5680686.115, 2547779.731, 8151470.398])
    Fq[3, 1] = -2836.0
    Fq[4, 0] = 2836.0
    Fv = np.diag([285212.077, 285243.371, 285186.983, 30735.931, 13697.327, 44134.904])
    Fv[4, 0] = PAPER_C_SUM_CX
    G = np.diag([644291218.410, 644343230.526, 644258432.699,
                 81818216.496, 36687353.269, 117422614.479])
    return GainSet("paper-noninteracting", np.hstack([Fq, Fv]), G, np.zeros((6, 12)),
                   "Paper Eq. (32), printed noninteracting gains; no feedforward")


def paper_its() -> GainSet:
    """Eq. (35): integral-type servo gains, reading ``331246.305`` and ``343167.966``."""
    Fq = np.zeros((6, 6))
    Fq[0, [0, 4]] = [23055996.125, -451615.356]
    Fq[1, [1, 3]] = [23037296.982, 343167.966]
    Fq[2, 2] = 23020562.484
    Fq[3, [1, 3]] = [-48722.485, 331246.305]
    Fq[4, [0, 4]] = [52733.158, 226948.799]
    Fq[5, 5] = 500955.474
    Fv = np.zeros((6, 6))
    Fv[0, [0, 4]] = [66660.618, -1121.874]
    Fv[1, [1, 3]] = [66606.378, 863.757]
    Fv[2, 2] = 66560.178
    Fv[3, [1, 3]] = [-145.165, 803.471]
    Fv[4, [0, 4]] = [156.715, 526.273]
    Fv[5, 5] = 1231.046
    G = np.zeros((6, 6))
    G[0, [0, 4]] = [242833691.013, -4787897.103]
    G[1, [1, 3]] = [242637163.198, 3633362.131]
    G[2, 2] = 242461475.407
    G[3, [1, 3]] = [-508721.625, 3530889.292]
    G[4, [0, 4]] = [550890.757, 2420898.234]
    G[5, 5] = 5336827.751
    return GainSet("paper-its", np.hstack([Fq, Fv]), G, np.zeros((6, 12)),
                   "Paper Eq. (35), printed ITS gains; no feedforward")


#: The printed gain sets by name.
PRESETS = {"paper-noninteracting": paper_noninteracting, "paper-its": paper_its}
