"""Result files: exact round trips, atomic replacement under kill -9, partial siblings."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cosim.run.results import Result, read_result
from cosim.run.writers import (
    PARTIAL_KEY,
    CsvWriter,
    atomic_write_text,
    clean_stale_temporaries,
    open_writer,
    partial_path,
)

COLS = ["time", "plant.x", "plant.y", "controller.f_x1"]


def _hard_doubles(n=5000, seed=0):
    """Doubles that printing gets wrong most easily: every exponent, subnormals, -0,
    the largest and smallest, ties, integers; no non-finite."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2 ** 63, size=(n, len(COLS)), dtype=np.uint64)
    x = bits.view(np.float64).copy()
    x[~np.isfinite(x)] = 1.0
    x[:8, 1] = [5e-324, -0.0, np.finfo(float).max, np.finfo(float).tiny, 0.1, 1 / 3,
                2.0 ** 53 + 2, 9007199254740993.0]
    x[:, 0] = np.arange(n) * 2.5e-4
    return x


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    nan = np.isnan(a)
    np.testing.assert_array_equal(nan, np.isnan(b))
    np.testing.assert_array_equal(a[~nan].view(np.int64), b[~nan].view(np.int64))


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_every_double_reads_back_bit_identically(tmp_path, suffix):
    """Written in three chunks (one with nan, inf and -inf): numpy's loadtxt (CSV) and
    read_result read back the same bits; the header is time then the variables."""
    x = _hard_doubles()
    x[10, 2], x[11, 2], x[12, 3] = np.nan, np.inf, -np.inf
    path = tmp_path / f"r{suffix}"
    w = open_writer(path, COLS)
    for part in np.array_split(x, 3):
        w.write(part)
    assert not path.exists()                          # only the temporary so far
    assert w.close() == path and w.rows == len(x)
    back = read_result(path)
    assert back.columns == COLS and not back.partial
    _same_bits(back.rows(), x)
    if suffix == ".csv":
        assert path.read_text().splitlines()[0] == ",".join(COLS)
        _same_bits(np.loadtxt(path, delimiter=",", skiprows=1), x)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_partial_goes_beside_and_never_over(tmp_path):
    """A failed run's rows go to r.partial.csv (Parquet: the metadata says so too); the
    earlier complete file stays; the next complete run removes the stale partial."""
    import pyarrow.parquet as pq
    x = _hard_doubles(100)
    for suffix in (".csv", ".parquet"):
        path = tmp_path / f"r{suffix}"
        w = open_writer(path, COLS)
        w.write(x)
        w.close()
        before = path.read_bytes()
        w = open_writer(path, COLS)
        w.write(x[:40])
        got = w.close_partial()
        assert got == partial_path(path) == tmp_path / f"r.partial{suffix}"
        assert path.read_bytes() == before
        back = read_result(got)
        assert back.partial and len(back) == 40
        _same_bits(back.rows(), x[:40])
        if suffix == ".parquet":
            assert pq.ParquetFile(got).metadata.metadata[PARTIAL_KEY.encode()] == b"true"
            assert pq.ParquetFile(path).metadata.metadata[PARTIAL_KEY.encode()] == b"false"
        w = open_writer(path, COLS)
        w.write(x[:5])
        w.close()
        assert not got.exists() and len(read_result(path)) == 5


_WRITER = """
import sys, time, numpy as np
from cosim.run.writers import CsvWriter
w = CsvWriter(sys.argv[1], ["time", "a", "b"])
print("open", flush=True)
for k in range(400):
    w.write(np.full((2000, 3), float(k)))
    time.sleep(0.002)
w.close()
"""


def test_kill_9_at_any_moment_leaves_the_complete_file(tmp_path):
    """12 writers killed at different moments: the earlier file is intact each time, and
    the next writer removes what the killed ones left (recognisable names)."""
    path = tmp_path / "r.csv"
    atomic_write_text(path, "time,a,b\n1,2,3\n")
    before = path.read_bytes()
    for i in range(12):
        p = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)],
                             stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "open"
        time.sleep(0.02 + 0.06 * i)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        assert path.read_bytes() == before, i
    litter = [q for q in tmp_path.iterdir() if q != path]
    assert litter and all(q.name.startswith(".r.csv.") and q.name.endswith(".avis-tmp")
                          for q in litter)
    for q in litter:                                   # as if they were older
        os.utime(q, (time.time() - 10, time.time() - 10))
    assert sorted(clean_stale_temporaries(path)) == sorted(litter)
    assert [q.name for q in tmp_path.iterdir()] == ["r.csv"]


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    path = tmp_path / "r.csv"
    w = CsvWriter(path, ["time"])
    w.write(np.zeros((3, 1)))
    os.utime(w.file.tmp, (time.time() - 10, time.time() - 10))
    assert clean_stale_temporaries(path) == []        # locked by its writer
    w.close()
    assert path.read_text() == "time\n0.0\n0.0\n0.0\n"


def test_atomic_text_and_to_csv(tmp_path):
    """atomic_write_text and Result.to_csv replace a file only once complete; a failure
    half way leaves the old file and no temporary."""
    p = atomic_write_text(tmp_path / "m.json", '{"a": 1}\n')
    assert p.read_text() == '{"a": 1}\n'
    res = _result(_hard_doubles(50))
    out = res.to_csv(tmp_path / "r.csv")
    _same_bits(np.loadtxt(out, delimiter=",", skiprows=1), res.rows())
    w = CsvWriter(tmp_path / "r.csv", COLS)
    with pytest.raises(ValueError, match=r"rows of shape \(2,\): expected \(n, 4\)"):
        w.write(np.zeros(2))
    w.discard()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["m.json", "r.csv"]
    _same_bits(read_result(out).rows(), res.rows())


def _result(x, partial=False):
    data = np.ascontiguousarray(x).view([(c, "f8") for c in COLS]).reshape(-1)
    return Result(data, {"plant.m": 288.0}, partial)


def test_repr_pandas_and_save():
    x = _hard_doubles(100000)
    res = _result(x)
    text = repr(res)
    assert text.startswith("Result(100000 rows, t = 0 .. 24.9997 s, columns: time, plant.x")
    assert len(text) < 200
    assert "(partial)" in repr(_result(x[:3], partial=True))
    df = res.to_pandas()
    assert list(df.columns) == COLS and len(df) == 100000
    _same_bits(df.to_numpy(), x)


def test_save_partial_by_flag(tmp_path):
    res = _result(_hard_doubles(20), partial=True)
    got = res.save(tmp_path / "r.parquet")
    assert got.name == "r.partial.parquet" and read_result(got).partial
    assert not (tmp_path / "r.parquet").exists()
