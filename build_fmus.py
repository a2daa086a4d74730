"""Build the plant, ground-source and controller FMUs with pythonfmu, baking the designed gains.

Usage: ``python build_fmus.py [--out DIR] [--gains gains.json]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from cosim.fmu_build import build_all  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python build_fmus.py",
        description="Build AvisPlant.fmu, GroundVibration.fmu, NoninteractingController.fmu "
                    "(noninteracting gains, ground feedforward on) and ItsController.fmu "
                    "(ITS gains, feedforward off), and validate each with fmpy.")
    p.add_argument("--out", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="output folder (default build/fmus)")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="gains.json from 'python -m cosim design'; by default the design "
                        "is run first and its gains.json written into DIR")
    p.add_argument("--no-gateway", action="store_true",
                   help="keep pythonfmu's own binary instead of compiling the status gateway "
                        "(bad input then gives fmi2Discard at doStep, not fmi2Error)")
    args = p.parse_args(argv)
    from cosim.errors import CosimError
    try:
        paths = build_all(args.out, args.gains, gateway=not args.no_gateway)
    except CosimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: --out {str(args.out)!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
