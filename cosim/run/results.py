"""A run's recorded values: in memory (:class:`Result`) or streamed to a file (:class:`Written`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .writers import PARQUET_SUFFIXES, PARTIAL_KEY, open_writer

__all__ = ["Result", "Written", "read_result"]


def _span(t) -> str:
    return f"t = {t[0]:.6g} .. {t[-1]:.6g} s" if len(t) else "no rows"


@dataclass(repr=False)
class Result:
    """Recorded values: a structured array with ``time`` and ``instance.variable`` fields.

    Parameters
    ----------
    data : numpy.ndarray
        Structured array: ``time`` and the recorded ``instance.variable`` fields.
    start_values : dict
        The start values as the FMUs report them after initialisation.
    partial : bool
        The rows stop at a failure or a divergence.
    """

    data: np.ndarray
    #: Start values as the FMUs report them after initialisation, ``{"plant.m": 288.0}``.
    start_values: dict = field(default_factory=dict)
    partial: bool = False

    @property
    def time(self) -> np.ndarray:
        return self.data["time"]

    def __getitem__(self, name):
        return self.data[name]

    def __len__(self) -> int:
        return len(self.data)

    def __repr__(self) -> str:
        cols = self.columns[1:]
        shown = ", ".join(cols[:4]) + (f", ... ({len(cols)} in all)" if len(cols) > 4 else "")
        return (f"Result({len(self.data)} rows{' (partial)' if self.partial else ''}, "
                f"{_span(self.time)}, columns: time, {shown})")

    @property
    def columns(self) -> list[str]:
        return list(self.data.dtype.names)

    def head(self, n: int) -> Result:
        """The first ``n`` rows.

        Parameters
        ----------
        n : int
            How many.
        """
        return Result(self.data[:n], self.start_values, self.partial)

    def rows(self) -> np.ndarray:
        """The values as a plain ``(rows, columns)`` float64 array."""
        names = self.columns
        if self.data.dtype == np.dtype([(c, "f8") for c in names]) and \
                self.data.flags.c_contiguous:
            return self.data.view(np.float64).reshape(len(self.data), len(names))
        return np.column_stack([self.data[c] for c in names]) if len(self.data) else \
            np.zeros((0, len(names)))

    def save(self, path, partial: bool | None = None) -> Path:
        """Write the rows to ``path`` atomically: CSV, or Parquet by extension.

        A partial result (``partial``, default :attr:`partial`) goes to the sibling
        ``<stem>.partial<suffix>`` instead, never over ``path``. Returns the file.

        Parameters
        ----------
        path : str or Path
            The result file (``.csv``; ``.parquet`` or ``.pq`` for Parquet).
        partial : bool, optional
            Whether the rows stop at a failure.
        """
        return self._through(open_writer(path, self.columns),
                             self.partial if partial is None else partial)

    def _through(self, w, partial: bool) -> Path:
        try:
            w.write(self.rows())
        except BaseException:
            w.discard()
            raise
        return w.close_partial() if partial else w.close()

    def to_csv(self, path) -> Path:
        """Write ``time, instance.variable, ...`` as CSV, atomically, every double exact.

        Parameters
        ----------
        path : str or Path
            The file (replaced only once it is complete).
        """
        from .writers import CsvWriter
        return self._through(CsvWriter(path, self.columns), False)

    def to_pandas(self):
        """A :class:`pandas.DataFrame`, one column per recorded variable and ``time``."""
        import pandas as pd
        return pd.DataFrame({c: self.data[c] for c in self.columns})


@dataclass(repr=False)
class Written:
    """What :meth:`cosim.run.master.Master.run` streamed to a file (``out=``).

    Parameters
    ----------
    path : Path
        The file.
    rows : int
        Rows written.
    columns : list of str
        ``time`` then the ``instance.variable`` names.
    start_values : dict
        The start values as the FMUs report them after initialisation.
    span : tuple of float
        First and last time [s].
    """

    path: Path
    rows: int
    columns: list
    start_values: dict = field(default_factory=dict)
    span: tuple = (float("nan"), float("nan"))

    def __len__(self) -> int:
        return self.rows

    def __repr__(self) -> str:
        return (f"Written({str(self.path)!r}, {self.rows} rows, t = {self.span[0]:.6g} .. "
                f"{self.span[1]:.6g} s, {len(self.columns)} columns)")

    def load(self) -> Result:
        """The file read back as a :class:`Result`."""
        res = read_result(self.path)
        res.start_values = dict(self.start_values)
        return res


def read_result(path) -> Result:
    """A result file (CSV or Parquet, as written here) read back, every double exact.

    A Parquet file of a failed run, and any file named ``<stem>.partial<suffix>``,
    reads as ``partial``.

    Parameters
    ----------
    path : str or Path
        The file.
    """
    path = Path(path)
    if path.suffix.lower() in PARQUET_SUFFIXES:
        import pyarrow.parquet as pq
        f = pq.ParquetFile(path)
        table = f.read()
        meta = f.metadata.metadata or {}
        partial = meta.get(PARTIAL_KEY.encode()) == b"true"
    else:
        import pyarrow.csv as pc
        table = pc.read_csv(path, convert_options=pc.ConvertOptions(
            column_types={n: "float64" for n in _header(path)}))
        partial = False
    partial = partial or path.stem.endswith(".partial")
    names = table.column_names
    data = np.empty(table.num_rows, dtype=[(c, "f8") for c in names])
    for c in names:
        data[c] = table.column(c).to_numpy()
    return Result(data, {}, partial)


def _header(path) -> list[str]:
    with open(path) as f:
        return f.readline().strip().split(",")
