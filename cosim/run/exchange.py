"""How values move between instances each step: the call plan, delayed and combined inputs."""

from __future__ import annotations

import ctypes
from typing import NamedTuple

import numpy as np

__all__ = ["Call", "StepCall", "Plan", "Delayed", "Combined", "input_groups", "build_plan",
           "ALGORITHMS", "GaussSeidel", "Jacobi", "Events"]


class Call(NamedTuple):
    """One fmi2GetReal or fmi2SetReal of the step: the raw function, the component,
    value references and their count, the ctypes buffer, where the values come from
    (indices into the output vector, a :class:`Delayed` or :class:`Combined`, or
    ``None`` for a read), a numpy view of the buffer, the instance's slot, and the
    FMI function's name for messages.

    Parameters
    ----------
    fn : callable
        The raw fmi2GetReal or fmi2SetReal.
    comp : ctypes pointer
        The component.
    vrs : ctypes array
        Value references.
    n : int
        How many.
    buf : ctypes array
        The values' buffer.
    src : numpy.ndarray or Delayed or Combined or None
        Where the values come from (``None`` for a read).
    dst : numpy.ndarray or None
        A numpy view of ``buf``.
    slot : object
        The instance's slot.
    name : str
        The FMI function's name, for messages.
    """

    fn: object
    comp: object
    vrs: object
    n: int
    buf: object
    src: object
    dst: object
    slot: object
    name: str


class StepCall(NamedTuple):
    """One fmi2DoStep: the raw function, the component and the instance's slot.

    Parameters
    ----------
    fn : callable
        The raw fmi2DoStep.
    comp : ctypes pointer
        The component.
    slot : object
        The instance's slot.
    """

    fn: object
    comp: object
    slot: object


class Plan(NamedTuple):
    """The flat call lists of one macro step, in order: ``reads`` (outputs, and the
    inputs Gauss-Seidel sets before them), ``writes`` (the other inputs), ``steps``.

    Parameters
    ----------
    reads, writes, steps : list
        The :class:`Call` and :class:`StepCall` lists of a macro step.
    """

    reads: list
    writes: list
    steps: list


class Delayed:
    """Inputs that arrive ``n`` steps late: a ring of the gathered values (zeros before).

    Parameters
    ----------
    src : numpy.ndarray
        Indices into the output vector.
    n : int
        Delay [steps].
    dst : numpy.ndarray
        Where the delayed values go.
    """

    def __init__(self, src, n, dst):
        self.src, self.n, self.dst = src, n, dst
        self.ring = np.zeros((n + 1, len(src)))

    def push(self, vals, k):
        np.take(vals, self.src, out=self.ring[k % (self.n + 1)])
        self.dst[:] = self.ring[(k - self.n) % (self.n + 1)]


class Combined:
    """Inputs that are linear combinations of outputs: ``dst = M vals[src]``, each row
    summed left to right, then optionally ``n`` steps late (a ring of the combined
    values, zeros before).

    Parameters
    ----------
    rows : list of list of (int, float)
        Per input, its terms: an index into the output vector and a gain.
    """

    def __init__(self, rows):
        cols = sorted({i for row in rows for i, _ in row})
        at = {i: j for j, i in enumerate(cols)}
        self.src = np.array(cols, dtype=np.intp)
        self.M = np.zeros((len(rows), len(cols)))
        for r, row in enumerate(rows):
            for i, g in row:
                self.M[r, at[i]] += g
        self.buf = np.zeros(len(cols))
        self._terms = np.zeros_like(self.M)

    def bind(self, dst, n):
        self.dst, self.n = dst, int(n)
        self.ring = np.zeros((self.n + 1, len(dst)))
        return self

    def push(self, vals, k):
        # each row summed left to right (cosim.core.linalg.ordered_matvec), the order the
        # C loop takes: both loops give the same bits, whatever BLAS would do
        np.take(vals, self.src, out=self.buf)
        p = self._terms
        np.multiply(self.M, self.buf, out=p)
        np.add.accumulate(p, axis=1, out=p)
        if self.n == 0:
            self.dst[:] = p[:, -1]
        else:
            self.ring[k % (self.n + 1)] = p[:, -1]
            self.dst[:] = self.ring[(k - self.n) % (self.n + 1)]


class GaussSeidel:
    """Instances in the order of their declared dependencies; an input that an output
    depends on, and whose sources all come earlier, is set just before its instance's
    outputs are read. Any other input is set after every read, all of an instance's
    in one call."""

    name = "gauss-seidel"

    def order(self, spec, mds, conns):
        from .system import step_order
        return step_order(spec, mds, conns)

    def early(self, source_positions, position, fed=True) -> bool:
        return fed and all(p < position for p in source_positions)


class Jacobi:
    """Every output is read before any input is set: each feedthrough path is one
    step late, and the order does not matter."""

    name = "jacobi"

    def order(self, spec, mds, conns):
        return [i.name for i in spec.instances]

    def early(self, source_positions, position, fed=True) -> bool:
        return False


#: The master's algorithms, by ``SystemSpec.algorithm``: they decide the order of the
#: instances and which inputs are set before their instance's outputs are read.
ALGORITHMS = {"gauss-seidel": GaussSeidel(), "jacobi": Jacobi()}


class Events:
    """Input events in time order: :meth:`fire` sets those due at ``t`` (within
    ``1e-9`` of a step) through their instance's slot, noting each slot in ``at[0]``
    first, for a failure's message.

    Parameters
    ----------
    events : iterable of InputEvent
        The events.
    slots : dict
        The instances' slots by name.
    h : float
        The step [s], for the time tolerance.
    """

    def __init__(self, events, slots, h: float):
        self.events = sorted(events, key=lambda e: e.time)
        self.targets = [(slots[e.target.partition(".")[0]], e.target.partition(".")[2], e.value)
                        for e in self.events]
        self.i, self.tol = 0, 1e-9 * h
        self.next_time = self.events[0].time if self.events else float("inf")

    def fire(self, t: float, at: list) -> None:
        while self.next_time <= t + self.tol:
            slot, var, value = self.targets[self.i]
            at[0] = slot
            slot.inst.set(var, value)
            self.i += 1
            self.next_time = (self.events[self.i].time if self.i < len(self.events)
                              else float("inf"))


def input_groups(algorithm, order, conns, index, vr_of_input, feedthrough=None):
    """Per instance, the inputs set ``early`` (before its outputs are read) and ``late``.

    ``algorithm`` (one of :data:`ALGORITHMS`) decides. Each entry is
    ``(source index or [(index, gain), ...], value reference)``.

    Parameters
    ----------
    algorithm : GaussSeidel or Jacobi
        One of :data:`ALGORITHMS`.
    order : list of str
        Instances in the algorithm's order.
    conns : list of Connection
        The wiring.
    index : dict
        Index of each ``instance.output`` in the output vector.
    vr_of_input : dict
        Value reference of each instance's inputs, by name.
    feedthrough : dict, optional
        Per instance, the inputs that some output depends on (default: all inputs).
    """
    position = {n: k for k, n in enumerate(order)}
    early = {n: [] for n in order}
    late = {n: [] for n in order}
    terms: dict = {}
    for c in conns:
        terms.setdefault((c.dst, c.dst_var), []).append((index[f"{c.src}.{c.src_var}"],
                                                          c.gain, c.src))
    for (d, dvar), ts in terms.items():
        fed = feedthrough is None or dvar in feedthrough[d]
        first = algorithm.early([position[s] for _, _, s in ts], position[d], fed)
        plain = len(ts) == 1 and ts[0][1] is None
        entry = (ts[0][0] if plain else [(i, g) for i, g, _ in ts], vr_of_input[d][dvar])
        (early if first else late)[d].append(entry)
    return early, late


def _buffers(pairs):
    vr = (ctypes.c_uint * len(pairs))(*[p[1] for p in pairs])
    c_vals = (ctypes.c_double * len(pairs))()
    np_vals = np.ctypeslib.as_array(c_vals)
    if all(not isinstance(p[0], list) for p in pairs):
        src = np.array([p[0] for p in pairs], dtype=np.intp)
    else:                   # some input is a combination: one matrix product for all
        src = Combined([p[0] if isinstance(p[0], list) else [(p[0], 1.0)] for p in pairs])
    return src, vr, len(pairs), c_vals, np_vals


def build_plan(order, slots, early, late, out_vrs, offset, vals, delays) -> Plan:
    """The flat call lists of a macro step over preallocated ctypes buffers.

    ``early`` inputs go into ``reads``, before their instance's outputs, ``late`` ones
    into ``writes``, after every read. ``vals`` is the output vector (every instance's
    Real outputs, at ``offset``); ``delays`` the communication delay of each
    instance's inputs [steps].

    Parameters
    ----------
    order : list of str
        Instances in the order the algorithm gives.
    slots : dict
        The instances' slots by name.
    early, late : dict
        :func:`input_groups`.
    out_vrs : dict
        Value references of each instance's Real outputs.
    offset : dict
        Where each instance's outputs start in ``vals``.
    vals : numpy.ndarray
        The output vector.
    delays : dict
        Communication delay of each instance's inputs [steps].
    """
    reads, writes, steps = [], [], []
    for n in order:
        s = slots[n]
        delay = int(delays.get(n, 0))
        for pairs, target in ((early[n], reads), (late[n], writes)):
            if not pairs:
                continue
            src, vr, count, c_vals, np_vals = _buffers(pairs)
            if src.__class__ is Combined:
                src = src.bind(np_vals, delay)
            elif delay:
                src = Delayed(src, delay, np_vals)
            target.append(Call(s.setReal, s.comp, vr, count, c_vals, src, np_vals, s,
                               "fmi2SetReal"))
        if out_vrs[n]:
            vr = (ctypes.c_uint * len(out_vrs[n]))(*out_vrs[n])
            c_out = (ctypes.c_double * len(out_vrs[n])).from_buffer(vals, offset[n] * 8)
            reads.append(Call(s.getReal, s.comp, vr, len(out_vrs[n]), c_out, None, None, s,
                              "fmi2GetReal"))
        steps.append(StepCall(s.doStep, s.comp, s))
    return Plan(reads, writes, steps)
