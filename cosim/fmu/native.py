"""Step programs that the FMUs' C binary runs natively, and a numpy interpreter of them.

A slave whose step is purely linear publishes it as a short *program*: a few
vector operations over two arrays of doubles, the slave's value array (its FMI
Real variables) and its *native block* (its state, workspace and step maps).
The C binary's ``fmi2DoStep`` runs the program without entering Python while
the slave keeps it valid; the slave drops it as soon as anything happens that
the program does not cover (a parameter set, a state restored, an error).

The block starts with a header of :data:`HEADER` doubles: the instance's time
(slot :data:`TIME`), the step size the program was built for (:data:`STEP`), the
relative tolerance around it (:data:`STEP_RTOL`), the largest step it allows
(:data:`STEP_MAX`) and the size of the step being run (:data:`H`). The C binary runs
the program only for a ``doStep`` at the instance's time (as the slave checks it)
with a positive finite step ``h`` such that ``|h - STEP| <= STEP_RTOL * STEP`` and
``h <= STEP_MAX``, the same floating-point test the slave's Python makes; it writes
``h`` into :data:`H` and ``t + h`` into :data:`TIME` first, so a program may read
both.

Operations (one row of :data:`OP_WIDTH` int64 in the code array; ``W`` is the
block, ``V`` the value array, offsets are element indices):

============  ==========================  =============================================
op            fields                      effect
============  ==========================  =============================================
``COPY``      dst, src, n                 ``W[dst:dst+n] = W[src:src+n]``
``LOAD``      dst, v, n                   ``W[dst:dst+n] = V[v:v+n]``
``STORE``     v, src, n                   ``V[v:v+n] = W[src:src+n]``
``GEMV``      dst, mat, src, rows, cols   ``W[dst:dst+rows] = M @ W[src:src+cols]``,
                                          ``M`` row-major at ``W[mat]``, every row
                                          summed left to right (``ordered_matvec``)
``ADD``       dst, a, b, n                ``W[dst:] = W[a:] + W[b:]`` (n elements)
``SUB``       dst, a, b, n                ``W[dst:] = W[a:] - W[b:]``
``SCALE``     dst, src, n, s              ``W[dst:] = W[s] * W[src:]``
``TABLE``     dst, thr, m, rows, n        ``k = #{j < m : W[TIME] >= W[thr+j]}``,
                                          ``W[dst:dst+n] = W[rows+k*n : rows+(k+1)*n]``
============  ==========================  =============================================

The code array starts with ``[CODE_VERSION, number of operations]``. The C
binary checks every field against the array sizes before it runs anything, and
marks the slave's outputs fresh after the program: a program stores every output
(the slave publishes no other).
:func:`run_program` is the same semantics in numpy, for tests.
"""

from __future__ import annotations

import numpy as np

from ..core.linalg import ordered_matvec

__all__ = ["NativeBlock", "run_program", "accepts", "OPS", "OP_WIDTH", "HEADER", "TIME", "STEP",
           "STEP_RTOL", "STEP_MAX", "H", "CODE_VERSION", "CODE_HEADER", "MAX_OPS"]

#: Version of the program format (checked by the C binary).
CODE_VERSION = 1
#: Header of the code array: version, number of operations.
CODE_HEADER = 2
#: int64 fields per operation: the opcode and up to five operands.
OP_WIDTH = 6
#: Operations a program may hold.
MAX_OPS = 32
#: Header of the native block: the instance's time, the steps the program accepts
#: (its step size, the relative tolerance around it, the largest step) and the size of
#: the step being run.
HEADER = 5
TIME, STEP, STEP_RTOL, STEP_MAX, H = 0, 1, 2, 3, 4
#: Opcodes, as in the C binary.
OPS = {"COPY": 1, "LOAD": 2, "STORE": 3, "GEMV": 4, "ADD": 5, "SUB": 6, "SCALE": 7,
       "TABLE": 8}


class NativeBlock:
    """A slave's native block and code array, with an allocator and a program builder.

    Regions are allocated once, when the slave is constructed (the state of the
    numerical core lives in them, so their addresses never change); a program is
    rebuilt from :meth:`begin` to :meth:`commit` whenever the slave publishes it.

    Parameters
    ----------
    size : int
        Number of doubles after the header.
    """

    def __init__(self, size: int):
        self.block = np.zeros(HEADER + int(size))
        self.code = np.zeros(CODE_HEADER + MAX_OPS * OP_WIDTH, dtype=np.int64)
        self.code[0] = CODE_VERSION
        self._used = HEADER
        self._ops: list[list[int]] | None = None

    def alloc(self, n: int) -> int:
        """Reserve ``n`` doubles; return their offset in the block."""
        n = int(n)
        if self._used + n > self.block.size:
            raise ValueError(f"native block of {self.block.size} doubles is full: "
                             f"{self._used} used, {n} more requested")
        off = self._used
        self._used += n
        return off

    def view(self, off: int, n: int) -> np.ndarray:
        """The doubles ``[off, off + n)`` of the block (a view)."""
        return self.block[off:off + n]

    # --- building a program -----------------------------------------------------------
    def begin(self, h: float) -> None:
        """Start a program for steps of exactly ``h`` (see :meth:`accept`); it is not
        visible until committed."""
        self.code[1] = 0
        self.block[STEP] = 0.0
        self._ops = []
        self._accept = (float(h), 0.0, np.inf)

    def accept(self, step: float, rtol: float = 0.0, h_max: float = np.inf) -> None:
        """The steps ``h`` the program is valid for: ``|h - step| <= rtol * step`` and
        ``h <= h_max`` (``rtol = inf``: any step up to ``h_max``)."""
        self._accept = (float(step), float(rtol), float(h_max))

    def put(self, off: int, values) -> None:
        """Write ``values`` (a matrix is written row-major) at ``off``."""
        a = np.ascontiguousarray(values, dtype=float).reshape(-1)
        self.block[off:off + a.size] = a

    def op(self, name: str, *fields: int) -> None:
        """Append the operation ``name`` with its fields (see the module docstring)."""
        if len(fields) > OP_WIDTH - 1:
            raise ValueError(f"{name}: {len(fields)} fields, at most {OP_WIDTH - 1}")
        self._ops.append([OPS[name], *(int(f) for f in fields)])

    def commit(self) -> None:
        """Make the program visible to the C binary."""
        ops = self._ops
        if len(ops) > MAX_OPS:
            raise ValueError(f"a program of {len(ops)} operations; at most {MAX_OPS}")
        rows = np.zeros((len(ops), OP_WIDTH), dtype=np.int64)
        for i, o in enumerate(ops):
            rows[i, :len(o)] = o
        self.code[CODE_HEADER:CODE_HEADER + rows.size] = rows.reshape(-1)
        self.block[STEP_RTOL], self.block[STEP_MAX] = self._accept[1:]
        self.block[STEP] = self._accept[0]
        self.code[1] = len(ops)
        self._ops = None

    def clear(self) -> None:
        """Withdraw the program."""
        self.code[1] = 0

    def stores(self) -> set[int]:
        """Indices of the value array that the program being built writes (STORE)."""
        out = set()
        for o in self._ops or []:
            if o[0] == OPS["STORE"]:
                out.update(range(o[1], o[1] + o[3]))
        return out


def accepts(block: np.ndarray, h: float) -> bool:
    """Whether the committed program's header accepts a step of ``h`` (as the C binary
    decides it).

    Parameters
    ----------
    block : numpy.ndarray
        The native block.
    h : float
        The step size.
    """
    step, rtol, h_max = (float(x) for x in block[STEP:STEP_MAX + 1])
    return (step > 0.0 and 0.0 < h <= h_max and np.isfinite(h)
            and abs(h - step) <= rtol * step)


def run_program(code: np.ndarray, block: np.ndarray, values: np.ndarray) -> None:
    """Run a committed program once, as the C binary does after setting the time and
    the step size (:data:`TIME`, :data:`H`).

    Parameters
    ----------
    code : numpy.ndarray
        The code array (int64).
    block : numpy.ndarray
        The native block, changed in place.
    values : numpy.ndarray
        The slave's value array, changed in place.
    """
    if int(code[0]) != CODE_VERSION:
        raise ValueError(f"code version {int(code[0])}, expected {CODE_VERSION}")
    W, V = block, values
    for i in range(int(code[1])):
        op, a, b, c, d, e = (int(x) for x in code[CODE_HEADER + i * OP_WIDTH:
                                                  CODE_HEADER + (i + 1) * OP_WIDTH])
        if op == OPS["COPY"]:
            W[a:a + c] = W[b:b + c].copy()
        elif op == OPS["LOAD"]:
            W[a:a + c] = V[b:b + c]
        elif op == OPS["STORE"]:
            V[a:a + c] = W[b:b + c]
        elif op == OPS["GEMV"]:
            W[a:a + d] = ordered_matvec(W[b:b + d * e].reshape(d, e), W[c:c + e])
        elif op == OPS["ADD"]:
            W[a:a + d] = W[b:b + d] + W[c:c + d]
        elif op == OPS["SUB"]:
            W[a:a + d] = W[b:b + d] - W[c:c + d]
        elif op == OPS["SCALE"]:
            W[a:a + c] = W[d] * W[b:b + c]
        elif op == OPS["TABLE"]:
            k = int(np.count_nonzero(W[TIME] >= W[b:b + c]))
            W[a:a + e] = W[d + k * e:d + (k + 1) * e]
        else:
            raise ValueError(f"unknown opcode {op} in operation {i}")
