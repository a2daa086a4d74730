"""Build the plant, ground-source and controller FMUs with pythonfmu, baking the designed gains.

Usage: ``python build_fmus.py [--out DIR] [--gains gains.json] [--no-gateway]``, the same
as ``python -m cosim build``.
"""

from __future__ import annotations

import sys
from pathlib import Path

# run from a checkout without an install, too
sys.path.insert(0, str(Path(__file__).resolve().parent))

from cosim.cli import main as _cli  # noqa: E402


def main(argv=None) -> int:
    return _cli(["build", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
