"""Benchmark of the offline design: both LMI designs and the certification of all four sets.

Run: ``python benchmarks/bench_design.py [--repeat 5]``. Times ``design_all`` (the
noninteracting LMI, the ITS LMI, and the certification of the four gain sets:
poles, H-infinity norm, the analysis LMI, the sampled loop's margins and largest
stable step, decoupling) and prints the best and the median of the repeats, the
share of each part, and the ratio of the total to the 5 s budget, all measured in
this run. The first call (imports, solver set-up) is not counted.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim import AvisModel, DesignSpec, design_all  # noqa: E402

BUDGET_S = 5.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5,
                    help="timed repetitions after one warm-up call (default 5)")
    args = ap.parse_args(argv)
    model, spec = AvisModel(), DesignSpec()
    design_all(model, spec)                                  # warm-up
    runs = [design_all(model, spec)[1] for _ in range(args.repeat)]
    keys = ("noninteracting", "its", "certification", "total")
    best = {k: min(r[k] for r in runs) for k in keys}
    med = {k: statistics.median(r[k] for r in runs) for k in keys}
    print(f"design_all, {args.repeat} runs (best / median) [s]:")
    for k in keys:
        print(f"  {k:15s} {best[k]:7.3f} / {med[k]:7.3f}   "
              f"({med[k] / med['total']:5.1%} of the total)")
    print(f"total / budget ({BUDGET_S:g} s): best {best['total'] / BUDGET_S:.2f}, "
          f"median {med['total'] / BUDGET_S:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
