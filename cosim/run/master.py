"""Fixed-step co-simulation master on fmpy: Gauss-Seidel (or Jacobi) over FMI 2.0 FMUs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .exchange import ALGORITHMS, build_plan, input_groups
from .fmi import STATUS_NAMES, FmuInstance, extracted, fmi2Discard
from .pacing import Pacer, Recorder
from .results import Result, Written
from .start_values import resolve_start_values
from .stepping import Diverged, Fail, Stepper
from .system import (
    DivergedError,
    MasterError,
    SystemSpec,
    _inputs,
    _outputs,
    connections,
    feedthrough,
    step_order,
)

__all__ = ["Master", "MasterError", "DivergedError", "Result", "Written", "Session",
           "simulate", "connections", "step_order", "CHUNK_BYTES"]

#: Bytes of recorded rows held in memory when the rows stream to a file.
CHUNK_BYTES = 4 << 20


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
            realtime: bool = False, clock=None, sleep=None, out=None, keep: bool = False,
            diverge: float | None = None) -> Result | Written:
        """Run the system; return the :class:`Result`, or the :class:`Written` file.

        With ``out`` (a path: CSV, or Parquet for ``.parquet``/``.pq``; or a
        :class:`cosim.run.writers.ResultWriter`) the rows stream to the file in chunks
        of :data:`CHUNK_BYTES`, through a temporary file renamed onto ``out`` when the
        run ends; memory stays bounded whatever the length, unless ``keep`` keeps
        every row in memory too (then the :class:`Result` is returned). A run that
        fails leaves ``out`` as it was and puts its rows in ``<stem>.partial<suffix>``
        (``MasterError.written``; ``.result`` in memory). ``diverge`` [m or rad] stops
        the run at the first recorded row whose plant pose leaves that bound or turns
        non-finite (:func:`cosim.run.metrics.divergence`), with
        :class:`DivergedError`, its rows up to that one kept as for a failure.

        The steps run in the C loop when it can serve (:mod:`cosim.run.native_loop`),
        else in the Python loop; ``self.loop_backend`` says which (``"c"`` or
        ``"python"``) and ``self.loop_fallback`` why not C. With ``realtime`` (Python
        loop) the master waits before each step until ``t_k - start`` seconds have
        passed since the first, for a controller that runs on hardware or in another
        process; ``self.realtime_stats`` then holds the count of deadline misses (a
        step that starts more than one step late) and the lateness statistics.

        Parameters
        ----------
        progress : bool
            Show progress.
        session : Session, optional
            Instances to reuse (reset) across runs.
        realtime : bool
            Pace the steps to the wall clock.
        clock, sleep : callable, optional
            Replace ``time.perf_counter`` and ``time.sleep`` (tests).
        out : str or Path or ResultWriter, optional
            Stream the rows there.
        keep : bool
            With ``out``, keep the rows in memory as well and return the Result.
        diverge : float, optional
            Stop at a pose beyond this bound [m or rad].
        """
        self._clock = time.perf_counter if clock is None else clock
        self._sleep = time.sleep if sleep is None else sleep
        return self._run(progress, session, realtime, out, keep, diverge)

    def _backend(self, plan, vals, rec, realtime):
        """The C loop over ``plan``, or ``None`` with the reason in ``loop_fallback``."""
        from .native_loop import NativeLoop, loop_library
        self.loop_backend, self.loop_fallback = "python", None
        if realtime:
            self.loop_fallback = "real-time pacing runs in the Python loop"
            return None
        lib, why = loop_library()
        if lib is None:
            self.loop_fallback = why
            return None
        spec = self.spec
        try:
            native = NativeLoop(lib, plan, vals, rec.idx, rec.every, spec.start, spec.step,
                                spec.n_steps)
        except TypeError as exc:
            self.loop_fallback = f"the C loop cannot serve this plan: {exc}"
            return None
        self.loop_backend = "c"
        return native

    def _run(self, progress, session, realtime, out, keep, diverge):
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
        record = list(index) if spec.record is None else list(spec.record)
        stream = out is not None and not keep
        chunk = max(1, CHUNK_BYTES // (8 * (1 + len(record))))      # rows of a chunk
        try:
            rec = Recorder(record, index, n_steps, every, chunk if stream else None)
        except KeyError as exc:
            raise MasterError(f"cannot record {exc.args[0]}: not Real outputs of the "
                              "instances") from None
        vals = np.zeros(max(total, 1))
        vr_of_input = {n: {v.name: v.valueReference for v in _inputs(self.mds[n])}
                       for n in names}
        early, late = input_groups(self.algorithm, self.order, self.connections, index,
                                   vr_of_input, {n: feedthrough(self.mds[n]) for n in names})
        for e in spec.events:
            inst, _, var = e.target.partition(".")
            if inst not in vr_of_input or var not in vr_of_input[inst]:
                raise MasterError(f"event target {e.target!r} is not a Real input")

        opened: list[FmuInstance] = []
        used: dict = {}
        sink = None if out is None or isinstance(out, (str, Path)) else out
        self._at = [None, 0, spec.start]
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
            native = self._backend(plan, vals, rec, realtime)
            pacer = Pacer(spec.step, n_steps + 1, getattr(self, "_clock", None),
                          getattr(self, "_sleep", None)) if realtime else None
            if isinstance(out, (str, Path)):
                from .writers import open_writer
                sink = open_writer(out, ["time"] + record)
            stepper = Stepper(spec, plan, vals, rec, slots, self._at, native, pacer, None,
                              sink, keep, diverge, chunk)
            self._loop(stepper, pacer, progress)
            self.loop_seconds = self._wall
            if pacer is not None:
                self.realtime_stats = pacer.stats(self._wall, n_steps)
            written = self._finish(sink, rec, used, partial=False)
            return written if stream else self._result(rec.rows_so_far(), rec.record, used)
        except Diverged as d:
            written = self._finish(sink, rec, used, partial=True)
            raise DivergedError(
                f"the run diverged: {d.column} = {d.value:.4g} at t = {d.t:.6g} s (step "
                f"{d.k}; beyond {diverge:g} m or rad)", column=d.column, value=d.value,
                time=d.t, step=d.k, written=written,
                result=None if stream else self._result(rec.rows_so_far(), rec.record, used,
                                                        True)) from None
        except Fail as f:
            raise self._failed(f.slot, f.function, f.status, f.k, f.t, f.exc, opened, sink,
                               rec, used, stream) from f.exc
        except MasterError:
            self._finish(sink, rec, used, partial=True)
            raise
        except BaseException as exc:
            if not isinstance(exc, Exception):     # KeyboardInterrupt: keep what ran
                self._finish(sink, rec, used, partial=True)
                raise
            raise self._failed(None, getattr(exc, "function", None),
                               getattr(exc, "status", None), self._at[1], self._at[2], exc,
                               opened, sink, rec, used, stream) from exc
        finally:
            if session is None:
                for inst in opened:
                    inst.close()

    def _failed(self, slot, function, status, k, t, exc, opened, sink, rec, used, stream):
        written = self._finish(sink, rec, used, partial=True)
        return self._error(None if slot is None else slot.name, function, status, k, t, exc,
                           opened, None if stream else
                           self._result(rec.rows_so_far(), rec.record, used, True), written)

    @staticmethod
    def _finish(sink, rec, used, partial):
        """Close the sink: the complete file, or the rows so far in the partial sibling
        (none written: no file). ``None`` without a sink."""
        if sink is None:
            return None
        try:
            if rec.rows > rec.flushed:
                sink.write(rec.buf[rec.flushed:rec.rows])
            rows = sink.rows
            if partial and rows == 0:
                sink.discard()
                return None
            path = sink.close_partial() if partial else sink.close()
        except BaseException:
            sink.discard()
            raise
        return Written(Path(path), rows, ["time"] + rec.record, dict(used), sink.span)

    def _loop(self, stepper, pacer, progress):
        """Run the steps with a progress bar and the wall time; any failure inside
        comes out located (instance, step, time)."""
        n_steps = self.spec.n_steps
        bar = None
        if progress:
            from .progress import progress as _progress
            bar = _progress(n_steps, "co-simulation", "step", leave=False)
        stepper.bar = bar
        clock = pacer.clock if pacer is not None else time.perf_counter
        t_loop = pacer.start() if pacer is not None else clock()
        try:
            stepper.run()
        except (Fail, Diverged):
            raise
        except Exception as exc:    # noqa: BLE001 - any other failure, located
            cur, k, t = self._at
            raise Fail(getattr(exc, "function", None), getattr(exc, "status", None), cur,
                       k, t, exc) from exc
        finally:
            if bar is not None:
                bar.close()
        self._wall = clock() - t_loop

    @staticmethod
    def _result(rows, record, used=None, partial=False) -> Result:
        dtype = np.dtype([("time", "f8")] + [(r, "f8") for r in record])
        return Result(np.ascontiguousarray(rows).view(dtype).reshape(-1), dict(used or {}),
                      partial)

    def _error(self, name, function, status, k, t, exc, opened, result=None, written=None):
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
                           result=result, written=written)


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
