"""Progress of long work: a tqdm bar on a terminal, a few plain lines in a log."""

from __future__ import annotations

import sys
import time

__all__ = ["progress", "PlainProgress"]


class PlainProgress:
    """A tqdm stand-in for logs (CI, pipes, files): one line at each ``every`` fraction
    of the total, and one at the end, instead of thousands of ``\\r`` updates.

    Parameters
    ----------
    total : int
        Units of work.
    desc, unit : str
        What is done, and its unit (``sweep``, ``run``).
    initial : int
        Units already done (a resumed sweep).
    every : float
        Fraction of the total between two lines.
    file : file-like, optional
        Where to write (default stderr).
    clock : callable
        Clock [s], for the elapsed time.
    """

    def __init__(self, total: int, desc: str, unit: str, initial: int = 0,
                 every: float = 0.25, file=None, clock=time.monotonic):
        self.total, self.desc, self.unit = int(total), desc, unit
        self.n = int(initial)
        self.file = sys.stderr if file is None else file
        self.clock = clock
        self.t0 = clock()
        self.every = every
        self._next = self._mark_after(self.n)
        self._closed = False

    def _mark_after(self, n: int) -> int:
        if self.total <= 0:
            return 1
        step = max(1, int(round(self.every * self.total)))
        return (n // step + 1) * step

    def _line(self) -> None:
        pct = 100.0 * self.n / self.total if self.total > 0 else 100.0
        print(f"{self.desc}: {self.n}/{self.total} {self.unit}s ({pct:.0f} %), "
              f"{self.clock() - self.t0:.1f} s", file=self.file, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        if self.n >= self._next and self.n < self.total:
            self._line()
            self._next = self._mark_after(self.n)

    def set_postfix_str(self, text: str) -> None:
        """Name the stage that starts now (one line)."""
        print(f"{self.desc}: {text} ({self.n}/{self.total} {self.unit}s done)",
              file=self.file, flush=True)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._line()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def progress(total: int, desc: str, unit: str, initial: int = 0, leave: bool = True,
             file=None):
    """A tqdm bar when ``file`` (default stderr) is a terminal, else :class:`PlainProgress`.

    Parameters
    ----------
    total : int
        Units of work.
    desc, unit : str
        What is done, and its unit.
    initial : int
        Units already done.
    leave : bool
        Keep the bar when done.
    file : file-like, optional
        Where to write (default stderr).
    """
    stream = sys.stderr if file is None else file
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm import tqdm
        return tqdm(total=total, desc=desc, unit=unit, initial=initial, leave=leave,
                    file=stream)
    return PlainProgress(total, desc, unit, initial=initial, file=stream)
