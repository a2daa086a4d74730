"""A small fmpy wrapper: one FMU instance with name lookup, captured log and safe shutdown."""

from __future__ import annotations

import functools
import itertools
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


#: Folders this process extracted FMUs into; removed at exit.
EXTRACTED: list[str] = []


def _remove_extracted():
    import shutil
    for d in EXTRACTED:
        shutil.rmtree(d, ignore_errors=True)   # loaded libraries stay mapped until exit
    EXTRACTED.clear()


@functools.lru_cache(maxsize=32)
def _extract(path: str, mtime: float):
    from fmpy import extract, read_model_description
    md, unzip = read_model_description(path), extract(path)
    if not EXTRACTED:
        import atexit
        atexit.register(_remove_extracted)
    EXTRACTED.append(str(unzip))
    return md, unzip


def extracted(path):
    """``(model_description, unzip_dir)``, extracted once per file version and process.

    Parameters
    ----------
    path : str or Path
        The FMU file.
    """
    path = Path(path).resolve()
    return _extract(str(path), path.stat().st_mtime)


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
