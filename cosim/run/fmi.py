"""A small fmpy wrapper: one FMU instance with name lookup, captured log and safe shutdown."""

from __future__ import annotations

import functools
import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["FmuInstance", "extracted", "LogRecord", "EXTRACTED", "fmi2OK", "fmi2Warning",
           "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending", "STATUS_NAMES"]

#: fmi2Status values (FMI 2.0, fmi2FunctionTypes.h), under the standard's names.
fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending = range(6)
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal",
                "fmi2Pending")

# fmpy formats an FMU's variadic log call in a native proxy that forwards to one global
# Python callback, the one named by the latest addLoggerProxy call. So every instance
# registers the same dispatcher, which lives as long as the process (a freed callback
# there crashes the next FMU that logs), and it routes each message by the instance's
# componentEnvironment key to that instance's own log.
_LOGS: dict[int, FmuInstance] = {}
_KEYS = itertools.count(1)
_DISPATCH = None


def _dispatch(env, instance, status, category, message):
    inst = _LOGS.get(env or 0)
    text = (message or b"").decode(errors="replace")
    name = (instance or b"").decode(errors="replace")
    if inst is None:                  # an FMU instantiated elsewhere (fmpy's defaults)
        print(f"[{name}] {text}")
        return
    rec = LogRecord(name, status, (category or b"").decode(errors="replace"), text)
    inst.log.append(rec)
    if inst.echo:
        print(f"[{rec.instance}] {rec.message}")


def _dispatcher():
    global _DISPATCH
    if _DISPATCH is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE
        _DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)
    return _DISPATCH


#: Folders this process loaded FMUs from: entries of the per-user cache
#: (:func:`cosim.run.cache.cache_dir` ``/ "fmus"``), one per FMU content, kept across runs.
EXTRACTED: list[str] = []
#: A cache entry unused for this long [s] is removed when another FMU is extracted.
UNUSED_AFTER = 7 * 86400.0


@functools.lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int, size: int):
    """The model description, the content's digest and the member names of one FMU file
    version."""
    import hashlib
    import zipfile

    from fmpy import read_model_description
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    with zipfile.ZipFile(path) as z:
        members = tuple(n for n in z.namelist() if not n.endswith("/"))
    return read_model_description(path), h.hexdigest()[:32], members


def _complete(folder: Path, members) -> bool:
    return all(os.path.isfile(os.path.join(folder, m)) for m in members)


def _lock_dir(path: Path):
    import fcntl
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def _tidy(root: Path, keep: str) -> None:
    """Remove what killed extractions left (unlocked ``.tmp-*`` folders) and entries
    unused for :data:`UNUSED_AFTER`."""
    import fcntl
    import shutil
    import time
    now = time.time()
    for entry in os.scandir(root):
        if not entry.is_dir(follow_symlinks=False) or entry.name == keep:
            continue
        if entry.name.startswith((".tmp-", ".old-")):
            if now - entry.stat().st_mtime < 60.0:
                continue                          # may be just made, not yet locked
            try:
                fd = os.open(entry.path, os.O_RDONLY)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue                          # an extraction under way
            shutil.rmtree(entry.path, ignore_errors=True)
            os.close(fd)
        elif now - entry.stat().st_mtime > UNUSED_AFTER:
            shutil.rmtree(entry.path, ignore_errors=True)


def _unzip(path: str, digest: str, members) -> Path:
    """The cache entry of an FMU: extracted into a locked temporary folder beside it and
    renamed into place, so that a killed process never leaves a half entry."""
    import shutil
    import zipfile

    from .cache import cache_dir
    root = cache_dir() / "fmus"
    final = root / digest
    if _complete(final, members):
        try:
            os.utime(final)                       # in use: not pruned
        except OSError:
            pass
        return final
    root.mkdir(parents=True, exist_ok=True)
    _tidy(root, digest)
    tmp = root / f".tmp-{digest}-{os.getpid()}-{os.urandom(4).hex()}"
    tmp.mkdir()
    fd = _lock_dir(tmp)
    try:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        if final.exists():                        # damaged (files removed): replace it
            old = root / f".old-{digest}-{os.urandom(4).hex()}"
            try:
                os.rename(final, old)
                shutil.rmtree(old, ignore_errors=True)
            except OSError:
                pass
        try:
            os.rename(tmp, final)
        except OSError:                           # another process was first
            shutil.rmtree(tmp, ignore_errors=True)
            if not _complete(final, members):
                raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        os.close(fd)
    return final


# (path, mtime, size) -> (description, entry, the files loading needs first)
_SEEN: dict[tuple, tuple] = {}


def extracted(path):
    """``(model_description, unzip_dir)`` of an FMU file, extracted into the per-user cache.

    The entry is keyed by a hash of the file's content, shared by runs and processes,
    and created atomically (a killed extraction leaves an unlocked temporary that the
    next one removes). When files of the entry have gone (a cleaner), it is extracted
    again.

    Parameters
    ----------
    path : str or Path
        The FMU file.
    """
    path = os.path.abspath(path)
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size)
    seen = _SEEN.get(key)
    # every member checked at the entry's first use in this process; then the
    # description and the binaries, what loading needs first
    if seen is not None and all(os.path.isfile(f) for f in seen[2]):
        return seen[0], seen[1]
    md, digest, members = _read(*key)
    unzip = str(_unzip(path, digest, members))
    _SEEN[key] = (md, unzip, [os.path.join(unzip, m) for m in members
                              if m == "modelDescription.xml" or m.startswith("binaries/")])
    if unzip not in EXTRACTED:
        EXTRACTED.append(unzip)
    return md, unzip


@dataclass
class LogRecord:
    """One message an FMU logged.

    Parameters
    ----------
    instance : str
        Instance name.
    status : int
        fmi2Status of the message.
    category : str
        Log category.
    message : str
        The text.
    """

    instance: str
    status: int
    category: str
    message: str


@dataclass
class FmuInstance:
    """An instantiated co-simulation FMU (FMI 2.0) with its log captured.

    Use as a context manager: ``terminate`` and ``freeInstance`` run on exit,
    whatever happened. ``start_values`` are set in initialisation mode.

    Parameters
    ----------
    path : str or Path
        The FMU file.
    name : str
        Instance name.
    start_values : dict
        Set in initialisation mode, by variable name.
    start_time : float
        Start time of the experiment [s].
    echo : bool
        Print the FMU's log messages as they come.
    """

    path: Path
    name: str = "instance"
    start_values: dict = field(default_factory=dict)
    start_time: float = 0.0
    echo: bool = False

    def __post_init__(self):
        from ctypes import byref

        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
        )
        self.md, unzip = extracted(self.path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[LogRecord] = []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)

        self._key = next(_KEYS)
        cb = fmi2CallbackFunctions()
        cb.logger = _dispatcher()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.componentEnvironment = self._key
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(cb))
        except ImportError:
            pass
        self._callbacks = cb        # keep alive as long as the instance
        _LOGS[self._key] = self
        try:
            self.fmu.instantiate(callbacks=cb, loggingOn=True)
        except Exception:
            _LOGS.pop(self._key, None)
            raise
        self._alive = True

    # --- lifecycle ------------------------------------------------------------------
    def initialize(self):
        self.fmu.setupExperiment(startTime=self.start_time)
        self.fmu.enterInitializationMode()
        for name, value in self.start_values.items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        return self

    def close(self):
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            except Exception:   # noqa: BLE001 - an instance in error may refuse; free anyway
                pass
            self.fmu.freeInstance()
            _LOGS.pop(self._key, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- values by name ---------------------------------------------------------------
    def vr(self, names):
        return [self.vars[n].valueReference for n in names]

    def set(self, name, value):
        v = self.vars.get(name)
        if v is None:
            from ..core.errors import ParameterError
            raise ParameterError(f"instance {self.name!r} ({self.md.modelName}) has no "
                                 f"variable {name!r}")
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            self.fmu.setString([v.valueReference], [str(value)])

    def get(self, names):
        return self.fmu.getReal(self.vr(names))

    def value(self, name):
        """The current value of any variable, as its Python type."""
        v = self.vars[name]
        vr = [v.valueReference]
        if v.type == "Real":
            return float(self.fmu.getReal(vr)[0])
        if v.type in ("Integer", "Enumeration"):
            return int(self.fmu.getInteger(vr)[0])
        if v.type == "Boolean":
            return bool(self.fmu.getBoolean(vr)[0])
        raw = self.fmu.getString(vr)[0]
        return raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)

    def messages(self, min_status: int = 0) -> list[str]:
        return [r.message for r in self.log if r.status >= min_status]
