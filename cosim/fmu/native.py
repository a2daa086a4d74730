"""Native step programs: the native block, placing a core program, the checker, the interpreter.

The numerical core emits its step as plain data (:class:`cosim.core.program.StepProgram`:
operations over named regions, value ranges and header slots). A slave keeps a
:class:`NativeBlock` of those regions (its core's state lives in one of them, so their
addresses never change) and *places* the program: the names become offsets, the
operations rows of the code array (:mod:`cosim.fmu.abi`), the constants are written
into their regions, and the result is checked by :func:`check_program`, the twin of the
C binary's checker (the same rules, the same messages), before it is published. The C
binary's ``fmi2DoStep`` runs a published program without Python for a ``doStep`` at the
instance's time that the program is ready for (:func:`ready`: the header accepts the
step, and the rows its streams read are filled); it writes ``h`` into slot ``H`` and
``t + h`` into ``TIME`` and advances ``ROW`` first. :func:`run_program` is the same
semantics in numpy, checked the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ..core.linalg import ordered_matvec
from . import abi
from .abi import (
    CODE_HEADER,
    CODE_VERSION,
    END_BEFORE,
    HEADER,
    MAX_OPS,
    OP_WIDTH,
    ROW,
    ROWS,
    START_BEFORE,
    STEP,
    STEP_MAX,
    STEP_RTOL,
)

__all__ = ["NativeBlock", "Placed", "check_program", "run_program", "accepts", "ready",
           "SEMANTICS", "ProgramError"]


class ProgramError(ValueError):
    """A step program that cannot be placed or run: its message says which operation and
    field, and what was expected."""


class Placed(NamedTuple):
    """A placed program, ready to commit.

    Parameters
    ----------
    rows : numpy.ndarray
        Its operations, ``(n, OP_WIDTH)`` int64.
    stores : frozenset of int
        The indices of the value array that it writes.
    """

    rows: np.ndarray
    stores: frozenset


class NativeBlock:
    """A slave's native block (header and named regions) and its code array.

    Parameters
    ----------
    regions : mapping of str to int
        The doubles of each region, in the order they are laid out after the header.
    """

    def __init__(self, regions: Mapping[str, int]):
        self.offsets, used = {}, HEADER
        for name, n in regions.items():
            self.offsets[name] = used
            used += int(n)
        self.sizes = {name: int(n) for name, n in regions.items()}
        self.block = np.zeros(used)
        self.code = np.zeros(CODE_HEADER + MAX_OPS * OP_WIDTH, dtype=np.int64)
        self.code[0] = CODE_VERSION

    def region(self, name: str) -> np.ndarray:
        """The doubles of region ``name`` (a view of the block).

        Parameters
        ----------
        name : str
            A region of the block.
        """
        off = self.offsets[name]
        return self.block[off:off + self.sizes[name]]

    def cursor(self) -> np.ndarray:
        """The header slots ``[ROW, ROWS]`` (a view): the cursor of the block's stream."""
        return self.block[ROW:ROWS + 1]

    def place(self, program, values: Mapping[str, slice], n_values: int | None = None) -> Placed:
        """Translate ``program`` into rows, write its constants, and check it.

        Raises :class:`ProgramError` (nothing published) when an operation names a region,
        value range or slot that does not exist, leaves its region, or fails
        :func:`check_program`.

        Parameters
        ----------
        program : cosim.core.program.StepProgram
            The core's program.
        values : mapping of str to slice
            Where each value range the program names lies in the value array.
        n_values : int, optional
            Doubles in the value array (default: up to the last range).
        """
        self.clear()
        if n_values is None:
            n_values = max((s.stop for s in values.values()), default=0)
        rows = np.zeros((len(program.ops), OP_WIDTH), dtype=np.int64)
        for i, (name, *fields) in enumerate(program.ops):
            op = abi.OP_BY_NAME.get(name)
            if op is None or len(fields) != len(op.fields):
                raise ProgramError(f"operation {i}: {name!r} with {len(fields)} fields is not "
                                   f"an operation of {sorted(abi.OP_BY_NAME)}")
            rows[i, 0] = op.code
            rows[i, 1:1 + len(fields)] = [self._field(f, values, i, name) for f in fields]
            self._within_regions(op, fields, rows[i], values, i)
        for region, value in program.constants.items():
            a = np.ascontiguousarray(value, dtype=float).reshape(-1)
            if region not in self.sizes or a.size > self.sizes[region]:
                raise ProgramError(f"constant {region!r} of {a.size} doubles does not fit a "
                                   f"region of this block ({self.sizes.get(region)})")
            self.region(region)[:a.size] = a
        code = np.zeros(CODE_HEADER + rows.size, dtype=np.int64)
        code[0], code[1], code[CODE_HEADER:] = CODE_VERSION, len(rows), rows.reshape(-1)
        msg = check_program(code, self.block.size, n_values)
        if msg is not None:
            raise ProgramError(msg)
        stores = frozenset(int(k) for r in rows if r[0] == abi.OP_BY_NAME["STORE"].code
                           for k in range(r[1], r[1] + r[3]))
        return Placed(rows, stores)

    def _field(self, f, values, i, name) -> int:
        if isinstance(f, (int, np.integer)) and not isinstance(f, bool):
            return int(f)
        kind, target, offset = f
        if kind == "block" and target in self.offsets:
            return self.offsets[target] + offset
        if kind == "value" and target in values:
            return values[target].start + offset
        if kind == "slot" and target in dict(abi.HEADER_SLOTS):
            return [n for n, _ in abi.HEADER_SLOTS].index(target) + offset
        raise ProgramError(f"operation {i} ({name}): no {kind} {target!r} in this slave")

    def _within_regions(self, op, fields, row, values, i) -> None:
        """Every operand that names a region or a value range stays inside it."""
        for o in op.operands:
            ref = fields[o.offset - 1]
            if isinstance(ref, (int, np.integer)) or ref[0] == "slot":
                continue
            n = math.prod(int(row[f]) + p for f, p in o.size)
            lo, hi = ((self.offsets[ref[1]], self.offsets[ref[1]] + self.sizes[ref[1]])
                      if ref[0] == "block" else (values[ref[1]].start, values[ref[1]].stop))
            if not (lo <= row[o.offset] and row[o.offset] + n <= hi):
                raise ProgramError(f"operation {i} ({op.name}): "
                                   f"{op.fields[o.offset - 1]} = {ref[1]}[{ref[2]}:"
                                   f"{ref[2] + n}] leaves its {ref[0]} range of {hi - lo}")

    def commit(self, placed: Placed, step: float, rtol: float, h_max: float,
               start_before: float = np.inf, end_before: float = np.inf) -> None:
        """Publish a placed program for the steps ``h`` from ``t`` with ``|h - step| <=
        rtol * step``, ``h <= h_max``, ``t < start_before`` and ``t + h < end_before``; the
        step last, so a half-written header accepts nothing.

        Parameters
        ----------
        placed : Placed
            From :meth:`place`.
        step, rtol, h_max : float
            The step sizes it accepts.
        start_before, end_before : float
            The times before which a step must start and end [s].
        """
        rows = placed.rows
        self.code[CODE_HEADER:CODE_HEADER + rows.size] = rows.reshape(-1)
        self.block[STEP_RTOL], self.block[STEP_MAX] = rtol, h_max
        self.block[START_BEFORE], self.block[END_BEFORE] = start_before, end_before
        self.block[STEP] = step
        self.code[1] = len(rows)

    def clear(self) -> None:
        """Withdraw the program (no step is accepted)."""
        self.code[1] = 0
        self.block[STEP] = 0.0


def accepts(block: np.ndarray, t: float, h: float) -> bool:
    """Whether the committed program's header accepts a step of ``h`` from ``t`` (as the
    C binary decides it): its size, and the times before which the program runs.

    Parameters
    ----------
    block : numpy.ndarray
        The native block.
    t, h : float
        The step's start and size [s].
    """
    step, rtol, h_max = (float(x) for x in block[STEP:STEP_MAX + 1])
    return (step > 0.0 and 0.0 < h <= h_max and np.isfinite(h)
            and abs(h - step) <= rtol * step
            and t < block[START_BEFORE] and t + h < block[END_BEFORE])


def ready(code: np.ndarray, block: np.ndarray, t: float, h: float) -> bool:
    """Whether a checked program may run for a step of ``h`` from ``t``: :func:`accepts`,
    and every stream it reads (:data:`~cosim.fmu.abi.STREAM_OPS`) has its next row
    ``k = ROW + 1`` filled (``k < ROWS``), among the operation's ``cap`` rows, and keyed by
    ``t + h`` where the operation has keys; as the C binary's ``avis_program_ready``.

    Parameters
    ----------
    code : numpy.ndarray
        A code array that :func:`check_program` accepted.
    block : numpy.ndarray
        The native block.
    t, h : float
        The step's start and size [s].
    """
    if not accepts(block, t, h):
        return False
    k, t_new = float(block[ROW]) + 1.0, t + h
    for i in range(int(code[1])):
        o = code[CODE_HEADER + i * OP_WIDTH:CODE_HEADER + (i + 1) * OP_WIDTH]
        op = abi.OP_BY_CODE.get(int(o[0]))
        if op is None or op.name not in abi.STREAM_OPS:
            continue
        cap, keys = abi.STREAM_OPS[op.name]
        if not (math.isfinite(k) and k >= 0.0 and k == math.floor(k) and k < block[ROWS]
                and k < float(o[op.fields.index(cap) + 1])):
            return False
        if keys is not None and not block[int(o[op.fields.index(keys) + 1]) + int(k)] == t_new:
            return False
    return True


_SPACE = {"W": "block", "V": "value array"}


def _check_op(i: int, o, nw: int, nv: int) -> str | None:
    op = abi.OP_BY_CODE.get(int(o[0]))
    if op is None:
        return f"operation {i}: unknown opcode {int(o[0])}"
    head = f"operation {i} ({op.name})"
    for k in range(len(op.fields) + 1, OP_WIDTH):
        if o[k] != 0:
            return f"{head}: field {k} = {int(o[k])} is not one of {op.name}'s; expected 0"
    extent = []
    for x in op.operands:
        limit = nw if x.space == "W" else nv
        name, n = op.fields[x.offset - 1], 1
        for f, plus in x.size:
            v = int(o[f])
            if v < 0:
                return f"{head}: {op.fields[f - 1]} = {v} is negative"
            # v <= limit first, so v + plus cannot overflow; then n * (v + plus) <= limit
            if v > limit or (n != 0 and v + plus > limit // n):
                return (f"{head}: {name} spans more elements than the {_SPACE[x.space]} "
                        f"of {limit} holds")
            n *= v + plus
        off = int(o[x.offset])
        if not (0 <= off <= limit and n <= limit - off):
            return (f"{head}: {name} = {off} with {n} elements is outside the "
                    f"{_SPACE[x.space]} of {limit}")
        if x.write and x.space == "W" and off < HEADER:
            return f"{head}: {name} = {off} writes into the block's header of {HEADER}"
        extent.append((off, n))
    dst = op.operands[0]
    d0, dn = extent[0]
    for x, (a, n) in zip(op.operands[1:], extent[1:], strict=True):
        apart = a + n <= d0 or d0 + dn <= a
        if x.space == dst.space and not (x.overlap == "any" or apart
                                         or (x.overlap == "elementwise" and a == d0)):
            return (f"{head}: {op.fields[x.offset - 1]} overlaps the destination "
                    f"{op.fields[dst.offset - 1]}")
    return None


def check_program(code: np.ndarray, n_block: int, n_values: int) -> str | None:
    """Why a code array may not run over a block and a value array of these sizes, or None.

    The rules of the C binary's checker, in its order and with its messages: the version,
    the number of operations, a known opcode with no fields past its own, every operand
    inside its array (sizes computed without overflow), no destination in the block's
    header, and no source overlapping the destination unless the operation allows it.

    Parameters
    ----------
    code : numpy.ndarray
        The code array (int64).
    n_block, n_values : int
        Doubles in the native block and in the value array.
    """
    if code.size < CODE_HEADER:
        return f"a code array of {code.size} entries; expected at least {CODE_HEADER}"
    if int(code[0]) != CODE_VERSION:
        return f"code version {int(code[0])}; expected {CODE_VERSION}"
    n, cap = int(code[1]), (code.size - CODE_HEADER) // OP_WIDTH
    if not 1 <= n <= cap:
        return f"{n} operations; expected 1 to {cap}"
    for i in range(n):
        msg = _check_op(i, code[CODE_HEADER + i * OP_WIDTH:CODE_HEADER + (i + 1) * OP_WIDTH],
                        n_block, n_values)
        if msg is not None:
            return msg
    return None


def _table(W, V, a, b, c, d, e):
    k = int(np.count_nonzero(W[abi.TIME] >= W[b:b + c]))
    W[a:a + e] = W[d + k * e:d + (k + 1) * e]


def _clip(W, V, a, b, c, d, e):
    # numpy's clip, spelled out (its float loop): max(x, lo) keeps a NaN x and takes lo
    # unless x > lo; min(., hi) keeps a NaN and takes hi unless . < hi
    x, lo, hi = W[b:b + c], W[d], W[e]
    x = np.where(np.isnan(x) | (x > lo), x, lo)
    W[a:a + c] = np.where(np.isnan(x) | (x < hi), x, hi)


def _select(W, V, a, b, c, d, e):
    W[a:a + d] = np.where(W[b:b + d] != 0.0, W[c:c + d], W[a:a + d])


def _stream(W, V, a, b, c, d, e):
    k = int(W[ROW])
    W[a:a + c] = W[b + k * c:b + (k + 1) * c]


def _stream_at(W, V, a, b, c, d, e):
    k = int(W[ROW])
    W[a:a + d] = W[c + k * d:c + (k + 1) * d]


#: What each opcode does, in numpy (fields a to e; the C binary's program_run.c in C).
SEMANTICS = {
    1: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + c), W[b:b + c].copy()),
    2: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + c), V[b:b + c]),
    3: lambda W, V, a, b, c, d, e: V.__setitem__(slice(a, a + c), W[b:b + c]),
    4: lambda W, V, a, b, c, d, e: W.__setitem__(
        slice(a, a + d), ordered_matvec(W[b:b + d * e].reshape(d, e), W[c:c + e])),
    5: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + d), W[b:b + d] + W[c:c + d]),
    6: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + d), W[b:b + d] - W[c:c + d]),
    7: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + c), W[d] * W[b:b + c]),
    8: _table,
    9: lambda W, V, a, b, c, d, e: W.__setitem__(slice(a, a + d), W[b:b + d] * W[c:c + d]),
    10: _clip,
    11: _select,
    12: _stream,
    13: _stream_at,
}


def run_program(code: np.ndarray, block: np.ndarray, values: np.ndarray, h: float,
                t_new: float) -> bool:
    """Run a program once for a step of ``h`` that ends at ``t_new``, as the C binary does:
    ``h`` into slot ``H``, ``t_new`` into ``TIME``, ``ROW`` advanced by one, then the
    operations. :class:`ProgramError` (nothing changed) if :func:`check_program` refuses
    it. Returns whether every value it stored is finite. The caller checks :func:`ready`
    first (the C binary never runs a program that is not).

    Parameters
    ----------
    code : numpy.ndarray
        The code array (int64).
    block : numpy.ndarray
        The native block, changed in place.
    values : numpy.ndarray
        The slave's value array, changed in place.
    h, t_new : float
        The step's size and end [s].
    """
    msg = check_program(code, block.size, values.size)
    if msg is not None:
        raise ProgramError(msg)
    block[abi.H], block[abi.TIME] = h, t_new
    block[ROW] += 1.0
    finite = True
    store = abi.OP_BY_NAME["STORE"].code
    for i in range(int(code[1])):
        o = [int(x) for x in code[CODE_HEADER + i * OP_WIDTH:CODE_HEADER + (i + 1) * OP_WIDTH]]
        if o[0] == store:
            finite &= bool(np.isfinite(block[o[2]:o[2] + o[3]]).all())
        SEMANTICS[o[0]](block, values, *o[1:])
    return finite
