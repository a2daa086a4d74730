"""Fixed-step co-simulation master on fmpy: Gauss-Seidel (or Jacobi) over FMI 2.0 FMUs."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .exchange import ALGORITHMS, Events, build_plan, input_groups
from .fmi import STATUS_NAMES, FmuInstance, extracted, fmi2Discard, fmi2Warning
from .pacing import Pacer, Recorder
from .start_values import resolve_start_values
from .system import MasterError, SystemSpec, _inputs, _outputs, connections, feedthrough, step_order

__all__ = ["Master", "MasterError", "Result", "Session", "simulate", "connections",
           "step_order"]


@dataclass
class Result:
    """Recorded values: a structured array with ``time`` and ``instance.variable`` fields.

    Parameters
    ----------
    data : numpy.ndarray
        Structured array: ``time`` and the recorded ``instance.variable`` fields.
    start_values : dict
        The start values as the FMUs report them after initialisation.
    """

    data: np.ndarray
    #: Start values as the FMUs report them after initialisation, ``{"plant.m": 288.0}``.
    start_values: dict = field(default_factory=dict)

    @property
    def time(self) -> np.ndarray:
        return self.data["time"]

    def __getitem__(self, name):
        return self.data[name]

    @property
    def columns(self) -> list[str]:
        return list(self.data.dtype.names)

    def head(self, n: int) -> Result:
        """The first ``n`` rows."""
        return Result(self.data[:n], self.start_values)

    def to_csv(self, path) -> Path:
        """Write ``time, instance.variable, ...`` with full double precision."""
        path = Path(path)
        cols = self.columns
        arr = np.column_stack([self.data[c] for c in cols]) if len(self.data) else \
            np.zeros((0, len(cols)))
        np.savetxt(path, arr, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
        return path


class Session:
    """FMU instances kept across runs of the same system: reset, not re-instantiated.

    Batch runs pass one session to many :meth:`Master.run` calls; each run
    resets the instances (``fmi2Reset``), sets its own start values and
    initialises. :meth:`close` terminates and frees them.
    """

    def __init__(self):
        self.instances: dict[tuple, FmuInstance] = {}

    def acquire(self, ispec, start_time, start_values=None) -> FmuInstance:
        key = (ispec.name, str(Path(ispec.fmu).resolve()))
        inst = self.instances.get(key)
        start = dict(ispec.start_values if start_values is None else start_values)
        if inst is None:
            inst = FmuInstance(Path(ispec.fmu), ispec.name, start, start_time)
            self.instances[key] = inst
        else:
            inst.fmu.reset()
            inst.log.clear()
            inst.start_values = start
            inst.start_time = start_time
        return inst

    def close(self):
        for inst in self.instances.values():
            inst.close()
        self.instances.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Slot:
    """Per-instance preallocated ctypes buffers and raw FMI functions."""

    def __init__(self, inst: FmuInstance):
        self.inst = inst
        self.name = inst.name
        self.comp = inst.fmu.component
        funcs = getattr(inst.fmu, "_functions", {})
        self.getReal = funcs.get("fmi2GetReal") or inst.fmu.fmi2GetReal
        self.setReal = funcs.get("fmi2SetReal") or inst.fmu.fmi2SetReal
        self.doStep = funcs.get("fmi2DoStep") or inst.fmu.fmi2DoStep


class Master:
    """Run a :class:`SystemSpec`.

    Lifecycle per instance: load (extracted once per file), instantiate, set
    start values in initialisation mode, initialise; then a fixed step on the
    grid ``t_k = start + k*step``; terminate and free in ``finally``.
    Gauss-Seidel order follows the declared output dependencies (an output
    that depends on an input is read after that input is set); Jacobi reads
    every output first and so delays each feedthrough path by one step. The
    project's FMUs declare no feedthrough, so both give the same trajectory.

    Parameters
    ----------
    spec : SystemSpec
        The system; its FMUs are loaded and its start values checked here.
    """

    def __init__(self, spec: SystemSpec):
        self.spec = spec
        self.mds = {}
        for inst in spec.instances:
            try:
                self.mds[inst.name] = extracted(inst.fmu)[0]
            except Exception as exc:   # noqa: BLE001 - any load failure, with its cause
                raise MasterError(f"instance {inst.name!r}: cannot load FMU {inst.fmu!r}: "
                                  f"{exc}", instance=inst.name) from exc
        # every name and value checked before anything is instantiated
        self.start_values = resolve_start_values(spec, self.mds)
        self.connections = connections(spec, self.mds)
        self.loop_seconds: float | None = None   # wall time of the last run's step loop
        self.realtime_stats: dict | None = None
        self.algorithm = ALGORITHMS[spec.algorithm]
        self.order = self.algorithm.order(spec, self.mds, self.connections)

    # --- the loop -------------------------------------------------------------------
    def run(self, progress: bool = False, session: Session | None = None,
            realtime: bool = False, clock=None, sleep=None) -> Result:
        """Run the system; ``realtime`` paces the steps to the wall clock.

        With ``realtime`` the master waits before each step until ``t_k - start``
        seconds have passed since the first, for a controller that runs on
        hardware or in another process; ``self.realtime_stats`` then holds the
        count of deadline misses (a step that starts more than one step late)
        and the lateness statistics. ``clock`` (seconds, default
        ``time.perf_counter``) and ``sleep`` can be replaced, for tests.
        """
        self._clock = time.perf_counter if clock is None else clock
        self._sleep = time.sleep if sleep is None else sleep
        return self._run(progress, session, realtime)

    def _run(self, progress, session, realtime) -> Result:
        spec = self.spec
        n_steps, every = spec.n_steps, spec.output_every
        names = [i.name for i in spec.instances]
        out_names = {n: [v.name for v in _outputs(self.mds[n])] for n in names}
        out_vrs = {n: [v.valueReference for v in _outputs(self.mds[n])] for n in names}
        offset, total = {}, 0
        for n in names:
            offset[n] = total
            total += len(out_names[n])
        index = {f"{n}.{v}": offset[n] + j for n in names for j, v in enumerate(out_names[n])}
        try:
            rec = Recorder(list(index) if spec.record is None else list(spec.record), index,
                           n_steps, every)
        except KeyError as exc:
            raise MasterError(f"cannot record {exc.args[0]}: not Real outputs of the "
                              "instances") from None
        vals = np.zeros(max(total, 1))
        vr_of_input = {n: {v.name: v.valueReference for v in _inputs(self.mds[n])}
                       for n in names}
        early, late = input_groups(self.algorithm, self.order, self.connections, index,
                                   vr_of_input, {n: feedthrough(self.mds[n]) for n in names})
        events = sorted(spec.events, key=lambda e: e.time)
        for e in events:
            inst, _, var = e.target.partition(".")
            if inst not in vr_of_input or var not in vr_of_input[inst]:
                raise MasterError(f"event target {e.target!r} is not a Real input")

        opened: list[FmuInstance] = []
        used: dict = {}
        k = 0
        t = spec.start
        try:
            for ispec in spec.instances:
                try:
                    start = self.start_values[ispec.name]
                    if session is None:
                        inst = FmuInstance(Path(ispec.fmu), ispec.name, dict(start),
                                           spec.start)
                    else:
                        inst = session.acquire(ispec, spec.start, start)
                    opened.append(inst)
                    inst.initialize()
                    for name in start:        # what the FMU took, not what was asked
                        used[f"{ispec.name}.{name}"] = inst.value(name)
                except Exception as exc:   # noqa: BLE001 - report with the FMU's own log
                    raise self._error(ispec.name, getattr(exc, "function", "initialise"),
                                      getattr(exc, "status", None), 0, spec.start, exc,
                                      opened) from exc
            slots = {s.name: s for s in (_Slot(i) for i in opened)}
            plan = build_plan(self.order, slots, early, late, out_vrs, offset, vals,
                              spec.delays)
            pacer = Pacer(spec.step, n_steps + 1, getattr(self, "_clock", None),
                          getattr(self, "_sleep", None)) if realtime else None
            self._loop(plan, vals, rec, events, slots, pacer, progress)
            self.loop_seconds = self._wall
            if pacer is not None:
                self.realtime_stats = pacer.stats(self._wall, n_steps)
            return self._result(rec.rows_so_far(), rec.record, used)
        except _Fail as f:
            raise self._error(None if f.slot is None else f.slot.name, f.function, f.status,
                              f.k, f.t, f.exc, opened,
                              self._result(rec.rows_so_far(), rec.record, used)) from f.exc
        except MasterError:
            raise
        except Exception as exc:
            name = None
            raise self._error(name, getattr(exc, "function", None), getattr(exc, "status", None),
                              k, t, exc, opened,
                              self._result(rec.rows_so_far(), rec.record, used)) from exc
        finally:
            if session is None:
                for inst in opened:
                    inst.close()

    def _loop(self, plan, vals, rec, events, slots, pacer, progress):
        """Run the steps (:meth:`_steps`, the flat hot loop) with a progress bar and the
        wall time; any failure inside comes out located (instance, step, time)."""
        spec = self.spec
        n_steps, t0 = spec.n_steps, spec.start
        bar = None
        if progress:
            from .progress import progress as _progress
            bar = _progress(n_steps, "co-simulation", "step", leave=False)
        clock = pacer.clock if pacer is not None else time.perf_counter
        self._at = [None, 0, t0]
        t_loop = pacer.start() if pacer is not None else clock()
        try:
            self._steps(plan, vals, rec, events, slots, pacer, bar, t_loop)
        except _Fail:
            raise
        except Exception as exc:    # noqa: BLE001 - any other failure, located
            cur, k, t = self._at
            raise _Fail(getattr(exc, "function", None), getattr(exc, "status", None), cur,
                        k, t, exc) from exc
        self._wall = clock() - t_loop
        if bar is not None:
            bar.close()

    def _steps(self, plan, vals, rec, events, slots, pacer, bar, t_loop):
        spec = self.spec
        n_steps, h, t0 = spec.n_steps, spec.step, spec.start
        reads, writes, steps = plan
        buf, rec_idx, every = rec.buf, rec.idx, rec.every
        events = Events(events, slots, h)
        chunk = max(1, n_steps // 100)
        take = vals.take                # the bound method: np.take adds a Python wrapper
        ndarray = np.ndarray
        worst_ok = fmi2Warning          # a status above it ends the run
        at = self._at = [None, 0, t0]   # where the loop is, for a failure's message
        j = 0
        for k in range(n_steps + 1):
            t = t0 + k * h
            at[1], at[2] = k, t
            if pacer is not None:
                pacer.wait(k)
            if events.next_time <= t + events.tol:
                events.fire(t, at)
            for ops in (reads, writes):
                for fn, comp, vr, n, cbuf, src, dst, slot, fname in ops:
                    if src is not None:
                        if src.__class__ is ndarray:
                            take(src, out=dst)
                        else:                 # delayed or combined inputs
                            src.push(vals, k)
                    st = fn(comp, vr, n, cbuf)
                    if st > worst_ok:
                        raise _Fail(fname, st, slot, k, t)
            if k % every == 0:
                row = buf[j]
                row[0] = t
                take(rec_idx, out=row[1:])
                j += 1
                rec.rows = j
            if k == n_steps:
                break
            for fn, comp, slot in steps:
                st = fn(comp, t, h, 1)
                if st > worst_ok:
                    raise _Fail("fmi2DoStep", st, slot, k, t)
            if bar is not None and k % chunk == 0:
                bar.update(chunk if k + chunk <= n_steps else n_steps - k)

    @staticmethod
    def _result(rows, record, used=None) -> Result:
        dtype = np.dtype([("time", "f8")] + [(r, "f8") for r in record])
        return Result(np.ascontiguousarray(rows).view(dtype).reshape(-1), dict(used or {}))

    def _error(self, name, function, status, k, t, exc, opened, result=None):
        log = ""
        for inst in opened:
            if inst.name == name:
                msgs = inst.messages(min_status=fmi2Discard)
                if msgs:
                    log = f"; the FMU said: {msgs[-1]}"
        what = (f"{function} returned "
                f"{STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else status}"
                if status is not None else str(exc))
        return MasterError(f"instance {name!r}, {what}, at t = {t:.9g} s (step {k}){log}",
                           instance=name, function=function, time=t, step=k, status=status,
                           result=result)


class _Fail(Exception):
    """A failed call in the loop: the FMI function and status (or the exception), the
    instance's slot, the step and the time."""

    def __init__(self, function, status, slot, k, t, exc=None):
        self.function, self.status, self.slot, self.k, self.t = function, status, slot, k, t
        self.exc = exc


def simulate(spec: SystemSpec, progress: bool = False, session: Session | None = None) -> Result:
    """Run ``spec`` and return the :class:`Result` (see :class:`Master`).

    Parameters
    ----------
    spec : SystemSpec
        The system.
    progress : bool
        Show progress (a bar on a terminal, a few lines in a log).
    session : Session, optional
        Instances to reuse (reset) across runs.
    """
    return Master(spec).run(progress=progress, session=session)
