"""The master's fixed-step loop in C: compiled once per user, fed the FMUs' own C functions."""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
from pathlib import Path

import numpy as np

from .cache import CACHE_ENV, cache_dir
from .exchange import Combined, Delayed

__all__ = ["NativeLoop", "loop_library", "cache_dir", "SOURCE", "DISABLE_ENV", "CACHE_ENV"]

SOURCE = Path(__file__).resolve().parent / "cloop" / "fixed_step.c"
#: Set to ``0`` (or ``off``, ``no``, ``false``) to run every step in the Python loop.
DISABLE_ENV = "AVIS_COSIM_C_LOOP"

_READ, _INDEX, _MATRIX = 0, 1, 2
_i64 = ctypes.c_int64
_ptr = ctypes.c_void_p


class _Call(ctypes.Structure):
    _fields_ = [("fn", _ptr), ("comp", _ptr), ("vr", _ptr), ("n", _i64), ("buf", _ptr),
                ("kind", _i64), ("src", _ptr), ("ncol", _i64), ("gain", _ptr),
                ("gathered", _ptr), ("delay", _i64), ("ring", _ptr)]


class _Step(ctypes.Structure):
    _fields_ = [("fn", _ptr), ("comp", _ptr)]


class _Loop(ctypes.Structure):
    _fields_ = [("calls", _ptr), ("n_calls", _i64), ("steps", _ptr), ("n_step_calls", _i64),
                ("vals", _ptr), ("t0", ctypes.c_double), ("h", ctypes.c_double),
                ("n_steps", _i64), ("rec_idx", _ptr), ("n_rec", _i64), ("every", _i64)]


class _Fail(ctypes.Structure):
    _fields_ = [("where", _i64), ("status", _i64), ("k", _i64), ("t", ctypes.c_double)]


def _identity(cmd: list[str]) -> str:
    """What names the compiler: its command, and the size and time of its executable
    (``zig``: the ziglang package's version)."""
    parts = list(cmd)
    if "ziglang" in cmd:
        from importlib.metadata import PackageNotFoundError, version
        try:
            parts.append(version("ziglang"))
        except PackageNotFoundError:
            pass
    else:
        try:
            st = os.stat(os.path.realpath(cmd[0]))
            parts.append(f"{st.st_size}:{st.st_mtime_ns}")
        except OSError:
            pass
    return "\0".join(parts)


def _compile(folder: Path) -> tuple[Path | None, str]:
    import fcntl
    import subprocess

    from ..fmu.gateway import c_compilers
    source = SOURCE.read_bytes()
    folder.mkdir(parents=True, exist_ok=True)
    failures = []
    for cmd, _portable in c_compilers():
        key = hashlib.sha256(source + b"\0" + _identity(cmd).encode()).hexdigest()[:20]
        lib = folder / f"fixed_step-{key}.so"
        if lib.exists():
            return lib, ""
        with open(folder / f"fixed_step-{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)       # two processes: one compiles
            if lib.exists():
                return lib, ""
            for stale in folder.glob(f".fixed_step-{key}.*.tmp.so"):   # a killed compile's
                stale.unlink(missing_ok=True)
            tmp = folder / f".fixed_step-{key}.{os.getpid()}.tmp.so"
            full = cmd + ["-shared", "-fPIC", "-O2", "-ffp-contract=off", "-Wall", "-o",
                          str(tmp), str(SOURCE)]
            try:
                proc = subprocess.run(full, capture_output=True, text=True, timeout=300)
            except (OSError, subprocess.TimeoutExpired) as exc:
                tmp.unlink(missing_ok=True)
                failures.append(f"{cmd[0]}: {exc}")
                continue
            if proc.returncode == 0:
                os.replace(tmp, lib)
                return lib, ""
            tmp.unlink(missing_ok=True)
            failures.append(f"{' '.join(full)}: {proc.stderr.strip()[-300:]}")
    return None, "; ".join(failures) or "no C compiler (install ziglang, or set CC)"


@functools.lru_cache(maxsize=4)
def _library(folder: str):
    try:
        path, why = _compile(Path(folder))
    except OSError as exc:                  # an unwritable cache folder, a full disk
        return None, f"cannot compile the C loop in {folder}: {exc}"
    if path is None:
        return None, f"cannot compile the C loop: {why}"
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        return None, f"cannot load the C loop {path}: {exc}"
    lib.cl_run.restype = _i64
    lib.cl_run.argtypes = [ctypes.POINTER(_Loop), _i64, _i64, _ptr, ctypes.POINTER(_i64),
                           ctypes.POINTER(_Fail)]
    return lib, ""


def loop_library():
    """``(library, "")``, or ``(None, why)`` when the C loop cannot serve in this process:
    switched off by ``AVIS_COSIM_C_LOOP=0``, no compiler, or a cache folder that cannot
    be written. Compiled at first use into :func:`cache_dir`, keyed by a hash of the
    source and the compiler, under a lock."""
    if os.environ.get(DISABLE_ENV, "").strip().lower() in ("0", "off", "no", "false"):
        return None, f"switched off by {DISABLE_ENV}={os.environ[DISABLE_ENV]}"
    return _library(str(cache_dir() / "cloop"))


def _address(fn) -> int:
    """The C address of a ctypes function; ``TypeError`` for anything else (a Python
    wrapper the C loop cannot call)."""
    if not isinstance(fn, ctypes._CFuncPtr):
        raise TypeError(f"{fn!r} is not a C function")
    return ctypes.cast(fn, _ptr).value


def _array(a, dtype, what):
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous):
        raise TypeError(f"{what} is not a contiguous {np.dtype(dtype)} array")
    return a.ctypes.data


class NativeLoop:
    """A :class:`~cosim.run.exchange.Plan` as the C loop's tables, over the same buffers.

    The C loop reads and writes the very arrays the Python loop uses (the output
    vector, each call's buffer, the delay rings), so the two can take turns in one run.
    ``TypeError`` when the plan holds something the C loop does not serve (a Python
    function instead of an FMU's C function, an unknown input manipulator).

    Parameters
    ----------
    lib : ctypes.CDLL
        :func:`loop_library`.
    plan : Plan
        The call lists (:func:`cosim.run.exchange.build_plan`).
    vals : numpy.ndarray
        The output vector the plan's reads write into.
    rec_idx : numpy.ndarray
        Indices of the recorded outputs in ``vals``.
    every : int
        Record every ``every`` steps.
    t0, h : float
        Start time and step [s].
    n_steps : int
        The grid's last point.
    """

    def __init__(self, lib, plan, vals, rec_idx, every, t0, h, n_steps):
        self.lib = lib
        self.calls = list(plan.reads) + list(plan.writes)
        self.step_calls = list(plan.steps)
        self._keep = [vals, rec_idx]
        table = (_Call * max(1, len(self.calls)))()
        for c, call in zip(table, self.calls, strict=False):
            self._fill(c, call)
        steps = (_Step * max(1, len(self.step_calls)))()
        for s, sc in zip(steps, self.step_calls, strict=False):
            s.fn, s.comp = _address(sc.fn), _comp(sc.comp)
        self._tables = (table, steps)
        self.loop = _Loop(ctypes.addressof(table), len(self.calls), ctypes.addressof(steps),
                          len(self.step_calls), _array(vals, np.float64, "the output vector"),
                          float(t0), float(h), int(n_steps), self._ints(rec_idx),
                          len(rec_idx), int(every))
        self.fail = _Fail()
        self.rows = _i64(0)

    def _fill(self, c, call):
        c.fn, c.comp = _address(call.fn), _comp(call.comp)
        c.vr, c.n, c.buf = ctypes.addressof(call.vrs), int(call.n), ctypes.addressof(call.buf)
        src = call.src
        if src is None:
            c.kind = _READ
            return
        c.kind = _INDEX
        if src.__class__ is np.ndarray:
            c.src = self._ints(src)
        elif src.__class__ is Delayed:
            c.src, c.delay = self._ints(src.src), src.n
            c.ring = _array(src.ring, np.float64, "a delay ring")
            self._same(src.dst, call)
        elif src.__class__ is Combined:
            c.kind, c.src, c.ncol = _MATRIX, self._ints(src.src), len(src.src)
            c.gain = _array(src.M, np.float64, "a gain matrix")
            c.gathered = _array(src.buf, np.float64, "a gather buffer")
            c.delay = src.n
            if src.n:
                c.ring = _array(src.ring, np.float64, "a delay ring")
            self._same(src.dst, call)
        else:
            raise TypeError(f"an input manipulator the C loop does not serve: "
                            f"{type(src).__name__}")
        self._keep.append(src)

    @staticmethod
    def _same(dst, call):
        if dst.ctypes.data != ctypes.addressof(call.buf):
            raise TypeError("a manipulator that writes elsewhere than its call's buffer")

    def _ints(self, a):
        a = np.ascontiguousarray(a, dtype=np.int64)
        self._keep.append(a)
        return a.ctypes.data

    def run(self, k0: int, k1: int, buf: np.ndarray, rows: int):
        """Steps ``k0 <= k < k1`` recorded into ``buf`` from row ``rows`` on.

        Returns ``(rows, None)``, or ``(rows, (call, function, status, k, t))`` for the
        first call whose status is above fmi2Warning (``call`` a :class:`Call` or
        :class:`StepCall` of the plan).

        Parameters
        ----------
        k0, k1 : int
            The steps to run.
        buf : numpy.ndarray
            The recording buffer, ``(capacity, 1 + recorded)``, with room for the rows.
        rows : int
            Rows already in ``buf``.
        """
        self.rows.value = rows
        st = self.lib.cl_run(ctypes.byref(self.loop), k0, k1, buf.ctypes.data,
                             ctypes.byref(self.rows), ctypes.byref(self.fail))
        if st == 0:
            return self.rows.value, None
        f = self.fail
        if f.where >= 0:
            call, name = self.calls[f.where], self.calls[f.where].name
        else:
            call, name = self.step_calls[-1 - f.where], "fmi2DoStep"
        return self.rows.value, (call, name, int(f.status), int(f.k), float(f.t))


def _comp(comp) -> int:
    value = comp.value if hasattr(comp, "value") else comp
    if not isinstance(value, int):
        raise TypeError(f"component {comp!r} is not a pointer")
    return value
