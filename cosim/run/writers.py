"""Result files written in chunks, atomically: a locked temporary file renamed at the end."""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

import numpy as np

__all__ = ["AtomicFile", "atomic_write_text", "partial_path", "clean_stale_temporaries",
           "ResultWriter", "CsvWriter", "ParquetWriter", "open_writer", "PARTIAL_KEY",
           "PARQUET_SUFFIXES", "estimated_bytes", "free_bytes"]

#: Parquet key-value metadata: ``"true"`` in the rows of a failed or diverged run.
PARTIAL_KEY = "avis.partial"
PARQUET_SUFFIXES = (".parquet", ".pq")
_TMP_TAG = ".avis-tmp"


def partial_path(path) -> Path:
    """Where a failed or diverged run's rows go: ``r.csv`` -> ``r.partial.csv``.

    Parameters
    ----------
    path : str or Path
        The result file.
    """
    path = Path(path)
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def _temporaries(path: Path):
    folder = path.parent if str(path.parent) else Path(".")
    prefix = f".{path.name}."
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return [folder / n for n in names if n.startswith(prefix) and n.endswith(_TMP_TAG)]


def clean_stale_temporaries(path, min_age: float = 1.0) -> list[Path]:
    """Remove the temporary files of writers of ``path`` that died (``kill -9``).

    A live writer holds a lock on its temporary file; a file nobody holds, untouched
    for ``min_age`` seconds, is a dead writer's. Returns the files removed.

    Parameters
    ----------
    path : str or Path
        The result file whose temporaries to look for.
    min_age : float
        Seconds since the last write before an unlocked temporary counts as stale.
    """
    removed = []
    now = time.time()
    for tmp in _temporaries(Path(path)):
        try:
            fd = os.open(tmp, os.O_RDONLY)
        except OSError:
            continue
        try:
            if now - os.fstat(fd).st_mtime < min_age:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue                      # a live writer holds it
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
        finally:
            os.close(fd)
    return removed


class AtomicFile:
    """A file written under a temporary name in the target's folder and renamed at the end.

    The temporary, ``.<name>.<pid>.<random>.avis-tmp``, is locked while it is written;
    :meth:`commit` flushes it to disk and renames it onto ``path``, :meth:`commit_to`
    onto another name (the partial sibling), :meth:`discard` removes it. A process
    killed at any moment leaves ``path`` as it was, and a temporary that the next writer
    of ``path`` removes (:func:`clean_stale_temporaries`).

    Parameters
    ----------
    path : str or Path
        The file to write.
    mode : str
        ``"wb"`` or ``"w"``.
    """

    def __init__(self, path, mode: str = "wb"):
        self.path = Path(path)
        clean_stale_temporaries(self.path)
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}."
                                       f"{os.urandom(4).hex()}{_TMP_TAG}")
        fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        fcntl.flock(fd, fcntl.LOCK_EX)
        self.file = os.fdopen(fd, mode)
        self.closed = False

    def _finish(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
        self.closed = True

    def commit_to(self, target) -> Path:
        """Flush, close and rename the temporary onto ``target``.

        Parameters
        ----------
        target : str or Path
            The final name (in the same folder).
        """
        target = Path(target)
        if not self.closed:
            self._finish()
        os.replace(self.tmp, target)
        try:                                  # the rename itself, on disk
            dfd = os.open(target.parent if str(target.parent) else ".", os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass
        return target

    def commit(self) -> Path:
        """Flush, close and rename onto ``path``."""
        return self.commit_to(self.path)

    def discard(self) -> None:
        """Close and remove the temporary."""
        if not self.closed:
            self.file.close()
            self.closed = True
        self.tmp.unlink(missing_ok=True)


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file renamed at the end.

    Parameters
    ----------
    path : str or Path
        The file.
    text : str
        Its content.
    """
    f = AtomicFile(path, "w")
    try:
        f.file.write(text)
    except BaseException:
        f.discard()
        raise
    return f.commit()


class ResultWriter:
    """Rows ``[time, instance.variable, ...]`` streamed to a file in chunks, atomically.

    :meth:`write` appends rows; :meth:`close` renames the file onto ``path`` (and
    removes an older ``<stem>.partial<suffix>``, which belonged to an earlier failed
    run); :meth:`close_partial` puts the rows so far in the partial sibling instead,
    never over ``path``. Until one of them runs, ``path`` is untouched.

    Parameters
    ----------
    path : str or Path
        The result file.
    columns : list of str
        ``time`` then the ``instance.variable`` names.
    """

    def __init__(self, path, columns):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows = 0
        self.span = (float("nan"), float("nan"))      # first and last time written [s]
        self.file = AtomicFile(self.path)
        try:
            self._open()
        except BaseException:
            self.file.discard()
            raise

    def _open(self):                          # pragma: no cover - subclasses
        raise NotImplementedError

    def _write(self, rows):                   # pragma: no cover - subclasses
        raise NotImplementedError

    def _end(self, partial: bool):
        pass

    def write(self, rows: np.ndarray) -> None:
        """Append rows.

        Parameters
        ----------
        rows : numpy.ndarray
            ``(n, len(columns))`` float64.
        """
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"rows of shape {rows.shape}: expected (n, {len(self.columns)})")
        if len(rows):
            self._write(rows)
            self.span = (self.span[0] if self.rows else float(rows[0, 0]), float(rows[-1, 0]))
            self.rows += len(rows)

    def close(self) -> Path:
        """The complete file, renamed onto ``path``."""
        self._end(False)
        out = self.file.commit()
        partial_path(self.path).unlink(missing_ok=True)
        return out

    def close_partial(self) -> Path:
        """The rows so far, renamed onto the partial sibling (:func:`partial_path`)."""
        self._end(True)
        return self.file.commit_to(partial_path(self.path))

    def discard(self) -> None:
        """Drop the temporary file."""
        self.file.discard()


def _columns(cols, n):
    """float64 arrow arrays over the first ``n`` values of each contiguous row of
    ``cols``, without copying (``pa.array`` would set up its conversion machinery,
    some 40 MB of memory at first use)."""
    import pyarrow as pa
    return [pa.Array.from_buffers(pa.float64(), n, [None, pa.py_buffer(c[:n])])
            for c in cols]


def _table(rows, names):
    import pyarrow as pa
    cols = np.ascontiguousarray(rows.T)
    return pa.Table.from_arrays(_columns(cols, cols.shape[1]), names=names)


class CsvWriter(ResultWriter):
    """CSV: a header line, then every double in its shortest form that reads back to
    the same bits (what ``%.17g`` guarantees, in fewer digits); ``nan``, ``inf``.

    Finite chunks are formatted by orjson (Ryu's shortest round-trip digits: one flat
    JSON array whose every ``len(columns)``-th comma becomes a line end); a chunk with
    a non-finite value by pyarrow's CSV writer, which spells them ``nan``, ``inf`` and
    ``-inf``.

    Parameters
    ----------
    path : str or Path
        The result file.
    columns : list of str
        ``time`` then the ``instance.variable`` names.
    """

    def _open(self):
        self.file.file.write((",".join(self.columns) + "\n").encode())
        self._names = [f"c{i}" for i in range(len(self.columns))]

    def _write(self, rows):
        import orjson
        out = self.file.file
        rows = np.ascontiguousarray(rows)
        if np.isfinite(rows).all():
            # one flat JSON array "[v,v,...]": every len(columns)-th comma ends a line
            text = bytearray(orjson.dumps(rows.reshape(-1), option=orjson.OPT_SERIALIZE_NUMPY))
            chars = np.frombuffer(text, np.uint8)
            commas = np.flatnonzero(chars == 44)
            chars[commas[rows.shape[1] - 1::rows.shape[1]]] = 10
            text[-1] = 10
            out.write(memoryview(text)[1:])
            return
        import pyarrow.csv as pc
        pc.write_csv(_table(rows, self._names), out,
                     pc.WriteOptions(include_header=False, batch_size=8192))


class ParquetWriter(ResultWriter):
    """Parquet: float64 columns in row groups of :attr:`GROUP_BYTES` of values; the key
    ``avis.partial`` says whether the rows are those of a complete run (``"false"``) or
    stop at a failure (``"true"``).

    The rows are gathered column by column into one row group's buffer, so that a
    long run makes few row groups: the writer keeps every row group's metadata until
    the footer is written, about 90 kB a group of 49 columns.

    Parameters
    ----------
    path : str or Path
        The result file.
    columns : list of str
        ``time`` then the ``instance.variable`` names.
    """

    #: Bytes of values in a row group (and in the writer's buffer).
    GROUP_BYTES = 32 << 20

    def _open(self):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self._schema = pa.schema([(c, pa.float64()) for c in self.columns])
        self._pq = pq.ParquetWriter(self.file.file, self._schema)
        self._group_rows = max(1, self.GROUP_BYTES // (8 * len(self.columns)))
        self._cols = None
        self._n = 0

    def _write(self, rows):
        if self._cols is None:
            self._cols = np.empty((len(self.columns), min(self._group_rows, max(
                len(rows), 1024))))
        i = 0
        while i < len(rows):
            if self._n == self._cols.shape[1] and self._n < self._group_rows:
                grown = np.empty((len(self.columns), min(self._group_rows, 2 * self._n)))
                grown[:, :self._n] = self._cols[:, :self._n]
                self._cols = grown
            take = min(len(rows) - i, self._cols.shape[1] - self._n)
            self._cols[:, self._n:self._n + take] = rows[i:i + take].T
            self._n += take
            i += take
            if self._n == self._group_rows:
                self._flush()

    def _flush(self):
        import pyarrow as pa
        if self._n:
            self._pq.write_table(pa.Table.from_arrays(_columns(self._cols, self._n),
                                                      schema=self._schema))
            self._n = 0

    def _end(self, partial: bool):
        self._flush()
        self._pq.add_key_value_metadata({PARTIAL_KEY: "true" if partial else "false"})
        self._pq.close()

    def discard(self) -> None:
        try:
            self._pq.close()
        except Exception:       # noqa: BLE001 - the file is dropped anyway
            pass
        super().discard()


def estimated_bytes(path, rows: int, columns: int) -> int:
    """An upper bound on the size of a result file: 8 bytes a value in Parquet, 25 in
    CSV (``-1.2345678901234567e-100,``).

    Parameters
    ----------
    path : str or Path
        The file (its extension decides the format).
    rows, columns : int
        The shape of the recording.
    """
    per = 8 if Path(path).suffix.lower() in PARQUET_SUFFIXES else 25
    return int(rows) * int(columns) * per


def free_bytes(path) -> int:
    """Bytes free on the file system of ``path``'s folder (of its nearest existing
    ancestor, for a folder yet to be created).

    Parameters
    ----------
    path : str or Path
        A file, existing or not.
    """
    import shutil
    folder = Path(path).resolve().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return shutil.disk_usage(folder).free


def open_writer(path, columns) -> ResultWriter:
    """A :class:`ParquetWriter` for ``.parquet`` or ``.pq``, else a :class:`CsvWriter`.

    Parameters
    ----------
    path : str or Path
        The result file.
    columns : list of str
        ``time`` then the ``instance.variable`` names.
    """
    cls = ParquetWriter if Path(path).suffix.lower() in PARQUET_SUFFIXES else CsvWriter
    return cls(path, columns)
