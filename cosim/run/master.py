"""Fixed-step co-simulation master on fmpy: Gauss-Seidel (or Jacobi) over FMI 2.0 FMUs."""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import CosimError
from .fmi import STATUS_NAMES, FmuInstance, extracted, fmi2Warning
from .start_values import resolve_start_values
from .system import SystemSpec

__all__ = ["Master", "MasterError", "Result", "Session", "simulate", "connections",
           "step_order"]


class MasterError(CosimError, RuntimeError):
    """A co-simulation failed; names where and when, and carries the results so far.

    Attributes ``instance``, ``function``, ``time``, ``step`` and ``status``
    locate the failing call (``None`` where not applicable); ``result`` holds
    the recorded rows up to the failure.
    """

    def __init__(self, message, instance=None, function=None, time=None, step=None,
                 status=None, result=None):
        super().__init__(message)
        self.instance, self.function, self.time = instance, function, time
        self.step, self.status, self.result = step, status, result


@dataclass
class Result:
    """Recorded values: a structured array with ``time`` and ``instance.variable`` fields."""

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


def _outputs(md):
    return [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def _inputs(md):
    return [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]


def connections(spec: SystemSpec, mds: dict) -> list[tuple]:
    """``(src, src_var, dst, dst_var, gain)`` for every connected input.

    An input connects to the output of the same name in another instance;
    ``spec.connections`` overrides: ``"dst.var": "src.var"``, ``None`` (left
    unconnected), or ``{"src.var": gain, ...}``, a linear combination of outputs
    (a unit or sign conversion, a coordinate transformation). ``gain`` is ``None``
    for a plain copy. Two candidate sources for one input is an error: say which
    one to use.
    """
    outs = {}
    for inst in spec.instances:
        for v in _outputs(mds[inst.name]):
            outs.setdefault(v.name, []).append(inst.name)
    result = []
    for key in spec.connections:
        dst, _, var = key.partition(".")
        if dst not in mds or var not in {v.name for v in _inputs(mds[dst])}:
            raise MasterError(f"connection override {key!r}: no Real input {var!r} in "
                              f"instance {dst!r}")

    def source(key, src):
        s_inst, _, s_var = src.partition(".")
        if s_inst not in mds or s_var not in {o.name for o in _outputs(mds[s_inst])}:
            raise MasterError(f"connection {key!r} <- {src!r}: no Real output "
                              f"{s_var!r} in instance {s_inst!r}")
        return s_inst, s_var

    for inst in spec.instances:
        for v in _inputs(mds[inst.name]):
            key = f"{inst.name}.{v.name}"
            if key in spec.connections:
                src = spec.connections[key]
                if src is None:
                    continue
                if isinstance(src, dict):
                    if not src:
                        raise MasterError(f"connection {key!r}: an empty combination")
                    for name, gain in src.items():
                        gain = float(gain)
                        if not np.isfinite(gain):
                            raise MasterError(f"connection {key!r} <- {name!r}: gain "
                                              f"{gain!r} is not finite")
                        result.append((*source(key, name), inst.name, v.name, gain))
                    continue
                result.append((*source(key, src), inst.name, v.name, None))
                continue
            cands = [s for s in outs.get(v.name, []) if s != inst.name]
            if len(cands) > 1:
                raise MasterError(f"input {key!r} matches outputs of {cands}; add "
                                  f"connections={{{key!r}: '<instance>.{v.name}'}} to choose")
            if cands:
                result.append((cands[0], v.name, inst.name, v.name, None))
    return result


def _feedthrough(md) -> set[str]:
    """Inputs on which some output depends (no ``dependencies`` attribute: all inputs)."""
    ins = {v.name for v in _inputs(md)}
    dep = set()
    for u in md.outputs:
        if u.dependencies is None:
            return ins
        dep |= {d.name for d in u.dependencies if d.name in ins}
    return dep


def step_order(spec: SystemSpec, mds: dict, conns) -> list[str]:
    """Instances in an order where each one's outputs are read after its feedthrough inputs.

    Raises :class:`MasterError` for an algebraic loop.
    """
    names = [i.name for i in spec.instances]
    ft = {n: _feedthrough(mds[n]) for n in names}
    edges = {n: set() for n in names}
    for src, _, dst, dvar, _ in conns:
        if dvar in ft[dst] and src != dst:
            edges[src].add(dst)
    indeg = {n: 0 for n in names}
    for s in names:
        for d in edges[s]:
            indeg[d] += 1
    order, ready = [], [n for n in names if indeg[n] == 0]
    while ready:
        n = ready.pop(0)
        order.append(n)
        for d in sorted(edges[n], key=names.index):
            indeg[d] -= 1
            if indeg[d] == 0:
                ready.append(d)
        ready.sort(key=names.index)
    if len(order) != len(names):
        loop = [n for n in names if n not in order]
        raise MasterError(f"algebraic loop through instances {loop}: their outputs depend on "
                          "each other's inputs at the same time; break it with a "
                          "connection override or use algorithm='jacobi'")
    return order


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
        self.order = (step_order(spec, self.mds, self.connections)
                      if spec.algorithm == "gauss-seidel" else [i.name for i in spec.instances])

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
        record = list(index) if spec.record is None else list(spec.record)
        missing = [r for r in record if r not in index]
        if missing:
            raise MasterError(f"cannot record {missing}: not Real outputs of the instances")
        rec_idx = np.array([index[r] for r in record], dtype=np.intp)
        n_rows = n_steps // every + 1
        buf = np.zeros((n_rows, 1 + len(record)))
        vals = np.zeros(max(total, 1))
        position = {n: k for k, n in enumerate(self.order)}
        in_vr = {n: self.mds[n] for n in names}
        vr_of_input = {n: {v.name: v.valueReference for v in _inputs(in_vr[n])} for n in names}
        early = {n: [] for n in names}
        late = {n: [] for n in names}
        # per input: its terms (index in vals, gain or None); an input is set early
        # (before its instance's outputs are read) when every source comes before it
        terms: dict = {}
        for s, svar, d, dvar, gain in self.connections:
            terms.setdefault((d, dvar), []).append((index[f"{s}.{svar}"], gain, s))
        for (d, dvar), ts in terms.items():
            first = spec.algorithm == "gauss-seidel" and all(
                position[s] < position[d] for _, _, s in ts)
            plain = len(ts) == 1 and ts[0][1] is None
            entry = (ts[0][0] if plain else [(i, g) for i, g, _ in ts], vr_of_input[d][dvar])
            (early if first else late)[d].append(entry)
        events = sorted(spec.events, key=lambda e: e.time)
        for e in events:
            inst, _, var = e.target.partition(".")
            if inst not in vr_of_input or var not in vr_of_input[inst]:
                raise MasterError(f"event target {e.target!r} is not a Real input")

        opened: list[FmuInstance] = []
        used: dict = {}
        j = 0
        k = 0
        t = spec.start
        cur = None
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

            def plan(groups):
                out = []
                for n in self.order:
                    pairs = groups[n]
                    if not pairs:
                        out.append(None)
                        continue
                    vr = (ctypes.c_uint * len(pairs))(*[p[1] for p in pairs])
                    c_vals = (ctypes.c_double * len(pairs))()
                    np_vals = np.ctypeslib.as_array(c_vals)
                    if all(not isinstance(p[0], list) for p in pairs):
                        src = np.array([p[0] for p in pairs], dtype=np.intp)
                    else:           # some input is a combination: one matrix product
                        src = _Linear([p[0] if isinstance(p[0], list) else [(p[0], 1.0)]
                                       for p in pairs])
                    out.append((src, vr, len(pairs), c_vals, np_vals))
                return out

            early_plan, late_plan = plan(early), plan(late)
            jacobi = spec.algorithm == "jacobi"
            # Flat operation lists: (fmi function, component, vrs, n, ctypes buffer,
            # source indices in vals or None, numpy view of the buffer, slot, name).
            reads, writes, steps = [], [], []
            for pos, n in enumerate(self.order):
                s = slots[n]
                groups = ((early_plan[pos], writes if jacobi else reads),
                          (late_plan[pos], writes))
                delay = int(spec.delays.get(n, 0))
                for p, target in groups:
                    if p is not None:
                        src = p[0]
                        if src.__class__ is _Linear:
                            src = src.bind(p[4], delay)
                        elif delay:
                            src = _Delay(src, delay, p[4])
                        target.append((s.setReal, s.comp, p[1], p[2], p[3], src, p[4], s,
                                       "fmi2SetReal"))
                if out_vrs[n]:
                    vr = (ctypes.c_uint * len(out_vrs[n]))(*out_vrs[n])
                    c_out = (ctypes.c_double * len(out_vrs[n])).from_buffer(vals, offset[n] * 8)
                    reads.append((s.getReal, s.comp, vr, len(out_vrs[n]), c_out, None, None, s,
                                  "fmi2GetReal"))
                steps.append((s.doStep, s.comp, s))
            h = spec.step
            t0 = spec.start
            ev_i, n_ev = 0, len(events)
            bar = None
            if progress:
                from .progress import progress as _progress
                bar = _progress(n_steps, "co-simulation", "step", leave=False)
            chunk = max(1, n_steps // 100)
            take = np.take
            ndarray = np.ndarray
            worst_ok = fmi2Warning          # a status above it ends the run
            fname = ""
            lateness = np.zeros(n_steps + 1) if realtime else None
            clock = getattr(self, "_clock", time.perf_counter)
            sleep = getattr(self, "_sleep", time.sleep)
            t_loop = clock()
            for k in range(n_steps + 1):
                t = t0 + k * h
                if realtime:
                    target = t_loop + k * h
                    now = clock()
                    while now < target:          # sleep most of the wait, spin the rest
                        if target - now > 2e-3:
                            sleep(target - now - 1e-3)
                        now = clock()
                    lateness[k] = now - target
                while ev_i < n_ev and events[ev_i].time <= t + 1e-9 * h:
                    e = events[ev_i]
                    inst, _, var = e.target.partition(".")
                    cur = slots[inst]
                    cur.inst.set(var, e.value)
                    ev_i += 1
                for ops in (reads, writes):
                    for fn, comp, vr, n, cbuf, src, dst, slot, fname in ops:
                        if src is not None:
                            if src.__class__ is ndarray:
                                take(vals, src, out=dst)
                            else:                 # delayed or combined inputs
                                src.push(vals, k)
                        st = fn(comp, vr, n, cbuf)
                        if st > worst_ok:
                            cur = slot
                            raise _Fail(fname, st)
                if k % every == 0:
                    row = buf[j]
                    row[0] = t
                    take(vals, rec_idx, out=row[1:])
                    j += 1
                if k == n_steps:
                    break
                for fn, comp, slot in steps:
                    st = fn(comp, t, h, 1)
                    if st > worst_ok:
                        cur, fname = slot, "fmi2DoStep"
                        raise _Fail(fname, st)
                if bar is not None and k % chunk == 0:
                    bar.update(chunk if k + chunk <= n_steps else n_steps - k)
            self.loop_seconds = clock() - t_loop
            if realtime:
                self.realtime_stats = {
                    "steps": int(n_steps + 1), "deadline_misses": int(np.sum(lateness > h)),
                    "lateness_mean_s": float(lateness.mean()),
                    "lateness_max_s": float(lateness.max()),
                    "lateness_p99_s": float(np.quantile(lateness, 0.99)),
                    "wall_s": float(self.loop_seconds), "simulated_s": float(n_steps * h)}
            if bar is not None:
                bar.close()
            return self._result(buf[:j], record, used)
        except _Fail as f:
            raise self._error(cur.name, f.function, f.status, k, t, None, opened,
                              self._result(buf[:j], record, used)) from None
        except MasterError:
            raise
        except Exception as exc:
            name = None if cur is None else cur.name
            raise self._error(name, getattr(exc, "function", None), getattr(exc, "status", None),
                              k, t, exc, opened, self._result(buf[:j], record, used)) from exc
        finally:
            if session is None:
                for inst in opened:
                    inst.close()

    @staticmethod
    def _result(rows, record, used=None) -> Result:
        dtype = np.dtype([("time", "f8")] + [(r, "f8") for r in record])
        return Result(np.ascontiguousarray(rows).view(dtype).reshape(-1), dict(used or {}))

    def _error(self, name, function, status, k, t, exc, opened, result=None):
        log = ""
        for inst in opened:
            if inst.name == name:
                msgs = inst.messages(min_status=2)
                if msgs:
                    log = f"; the FMU said: {msgs[-1]}"
        what = (f"{function} returned "
                f"{STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else status}"
                if status is not None else str(exc))
        return MasterError(f"instance {name!r}, {what}, at t = {t:.9g} s (step {k}){log}",
                           instance=name, function=function, time=t, step=k, status=status,
                           result=result)


class _Delay:
    """Inputs that arrive ``n`` steps late: a ring of the gathered values (zeros before)."""

    def __init__(self, src, n, dst):
        self.src, self.n, self.dst = src, n, dst
        self.ring = np.zeros((n + 1, len(src)))

    def push(self, vals, k):
        np.take(vals, self.src, out=self.ring[k % (self.n + 1)])
        self.dst[:] = self.ring[(k - self.n) % (self.n + 1)]


class _Linear:
    """Inputs that are linear combinations of outputs: ``dst = M vals[src]``, then
    optionally ``n`` steps late (a ring of the combined values, zeros before)."""

    def __init__(self, rows):
        cols = sorted({i for row in rows for i, _ in row})
        at = {i: j for j, i in enumerate(cols)}
        self.src = np.array(cols, dtype=np.intp)
        self.M = np.zeros((len(rows), len(cols)))
        for r, row in enumerate(rows):
            for i, g in row:
                self.M[r, at[i]] += g
        self.buf = np.zeros(len(cols))

    def bind(self, dst, n):
        self.dst, self.n = dst, int(n)
        self.ring = np.zeros((self.n + 1, len(dst)))
        return self

    def push(self, vals, k):
        np.take(vals, self.src, out=self.buf)
        if self.n == 0:
            np.dot(self.M, self.buf, out=self.dst)
        else:
            np.dot(self.M, self.buf, out=self.ring[k % (self.n + 1)])
            self.dst[:] = self.ring[(k - self.n) % (self.n + 1)]


class _Fail(Exception):
    def __init__(self, function, status):
        self.function, self.status = function, status


def simulate(spec: SystemSpec, progress: bool = False, session: Session | None = None) -> Result:
    """Run ``spec`` and return the :class:`Result` (see :class:`Master`)."""
    return Master(spec).run(progress=progress, session=session)
