"""Command line: ``python -m cosim design|figures|build|simulate|sweep|bench|demo``.

The command line parses (:mod:`cosim.cli.parser`), calls one job of :mod:`cosim.apps`
(:mod:`cosim.cli.commands`) and maps what comes back to an exit code: 0 done, 1 a run
or a build that failed, 2 a usage error (found before anything runs), 130 interrupted.
"""

from __future__ import annotations

import sys

from ..core.errors import CosimError
from .parser import build_parser

__all__ = ["main", "build_parser", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED"]

#: Exit code of a command whose run failed (an FMU error, a diverged run, failed sweep
#: runs, a failed bench requirement).
EXIT_FAILED = 1
#: Exit code of a usage error: a bad option value, an unusable path, a start value the
#: FMUs refuse, a controller that does not fit; always before anything runs.
EXIT_USAGE = 2
#: Exit code after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130


def main(argv=None) -> int:
    """Run a command; return its exit code (0 ok, 1 a failed run, 2 a usage error, 130
    interrupted).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: the process's).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    from . import commands
    try:
        return getattr(commands, args.command)(args, argv)
    except KeyboardInterrupt as exc:      # a sweep's says what is kept and how to go on
        print(str(exc) or f"interrupted: {args.command} stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:         # UsageError, ParameterError, BenchError: the input
        if not isinstance(exc, CosimError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except CosimError as exc:         # a run or a build that failed
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
