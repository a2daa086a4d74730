"""Benchmark of the offline design: both designs and the certification of all four sets, per step.

Run: ``python benchmarks/bench_design.py [--repeat 3] [--steps 1e-4 2.5e-4 ...]``. Times
``design_all`` (the noninteracting set designed on the sampled loop, the ITS LMI with its
disc fitted to the step, and the certification of the four gain sets: poles, norms, the
analysis LMI, the sampled loop's margins, max_step and stability_step, decoupling) at
each controller step from 0.1 to 2 ms with one step of delay, and prints the best and
the median of the repeats, the share of each part, and the ratio of the total to the
10 s budget, all measured in this run, with the machine's load average. The first call
(imports, solver set-up) is not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim import AvisModel, DesignSpec, design_all  # noqa: E402

BUDGET_S = 10.0
STEPS = (1e-4, 2.5e-4, 5e-4, 1e-3, 2e-3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed repetitions per step after one warm-up call (default 3)")
    ap.add_argument("--steps", type=float, nargs="+", default=list(STEPS),
                    help="controller steps [s] (default: 0.1, 0.25, 0.5, 1 and 2 ms)")
    ap.add_argument("--delay-steps", type=int, default=1,
                    help="steps from a sample to its force (default 1)")
    args = ap.parse_args(argv)
    model = AvisModel()
    design_all(model, DesignSpec())                         # warm-up
    keys = ("noninteracting", "its", "certification", "total")
    worst = 0.0
    for h in args.steps:
        spec = DesignSpec(controller_step=h, delay_steps=args.delay_steps)
        load = os.getloadavg()[0]
        runs = [design_all(model, spec)[1] for _ in range(args.repeat)]
        best = {k: min(r[k] for r in runs) for k in keys}
        med = {k: statistics.median(r[k] for r in runs) for k in keys}
        worst = max(worst, med["total"])
        print(f"h = {1e3 * h:g} ms, {args.delay_steps} step(s) of delay, {args.repeat} runs "
              f"(best / median) [s], load average {load:.1f} on {os.cpu_count()} cores:")
        for k in keys:
            print(f"  {k:15s} {best[k]:7.3f} / {med[k]:7.3f}   "
                  f"({med[k] / med['total']:5.1%} of the total)")
        print(f"  total / budget ({BUDGET_S:g} s): best {best['total'] / BUDGET_S:.2f}, "
              f"median {med['total'] / BUDGET_S:.2f}")
    print(f"slowest median over the steps: {worst:.2f} s ({worst / BUDGET_S:.2f} of the "
          "budget)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
