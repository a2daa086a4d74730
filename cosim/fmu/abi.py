"""The contract between the slaves and the FMUs' C binary, in one place; the C header comes from it.

Everything the two sides must agree on is defined here and nowhere else: the slots
of the flag array, the bits of the fast-input mask, the header of the native block,
the code array's format, and every operation of a step program with its fields and
the rules its operands obey. :func:`c_header` writes these as ``avis_abi.h``, which
the build generates next to the C sources before compiling them
(:func:`cosim.fmu.gateway.compile_gateway`), so the C side cannot drift from this
module; :data:`ABI` (a digest of the whole contract) is compiled into the binary and
compared with the slave's at the handshake, so a binary and a slave of different
contracts never share memory. ``tests/test_abi.py`` checks the compiled header
against this module.

Adding an operation: one entry in :data:`OPS` (its opcode, fields and operands), its
numpy semantics in :data:`cosim.fmu.native.SEMANTICS`, and its ``case`` in
``fmu_src/gateway/program_run.c``; the checkers of both sides read the operands from
here. Adding a flag or a header slot: one name in :data:`FLAGS` or :data:`HEADER_SLOTS`.
"""

from __future__ import annotations

import hashlib
import json
from typing import NamedTuple

__all__ = ["ABI", "TIME_RTOL", "FLAGS", "N_FLAGS", "FLAG_STALE", "FLAG_ERRORS", "FLAG_NATIVE",
           "FLAG_NATIVE_STEPS", "FLAG_READER", "FAST_INPUT", "FAST_STALES", "HEADER_SLOTS",
           "HEADER", "TIME", "STEP", "STEP_RTOL", "STEP_MAX", "H", "ROW", "ROWS",
           "START_BEFORE", "END_BEFORE", "STREAM_OPS", "CODE_VERSION",
           "CODE_HEADER", "OP_WIDTH", "MAX_OPS", "Operand", "Op", "OPS", "OP_BY_NAME",
           "OP_BY_CODE", "BUFFERS", "c_header"]

#: A communication point within this of the instance's time (relative to the time or the
#: step, whichever is larger) is the same point: hosts accumulate times in floating point.
TIME_RTOL = 1e-9

#: Slots of the flag array (int64) that the slave and the binary share, in order.
FLAGS = (
    ("STALE", "the outputs must be computed in Python before a read"),
    ("ERRORS", "the slave's count of refusals so far: the call fails when it moves"),
    ("NATIVE", "a step program is published"),
    ("NATIVE_STEPS", "steps the binary ran natively, counted for diagnostics"),
    ("READER", "the binary holds the slave's buffers: a published program has a reader"),
)
N_FLAGS = len(FLAGS)
FLAG_STALE, FLAG_ERRORS, FLAG_NATIVE, FLAG_NATIVE_STEPS, FLAG_READER = range(N_FLAGS)

#: Bits of the fast-input mask (uint8 per value reference): the binary may set the Real
#: input itself; setting it makes the outputs stale (an output depends on it).
FAST_INPUT, FAST_STALES = 1, 2

#: Slots of the native block's header (doubles before the first region): the instance's
#: time, the steps the program accepts (the step it was built for, the relative
#: tolerance around it, the largest step, the times before which it runs), the size of
#: the step being run, and the program's stream: the row of the current point and the
#: rows filled (a stream is a block of rows, one per point, that Python fills ahead).
HEADER_SLOTS = (
    ("TIME", "the instance's time (the binary writes t + h before it runs a program)"),
    ("STEP", "the step the program was built for (0: no program)"),
    ("STEP_RTOL", "a step h is accepted when |h - STEP| <= STEP_RTOL * STEP ..."),
    ("STEP_MAX", "... and h <= STEP_MAX ..."),
    ("H", "the size of the step being run (the binary writes it)"),
    ("ROW", "the stream's row of the current point (the binary adds 1 before it runs)"),
    ("ROWS", "rows of the stream filled: a step needs row ROW + 1 < ROWS"),
    ("START_BEFORE", "... and a start time t < START_BEFORE ..."),
    ("END_BEFORE", "... and t + h < END_BEFORE (inf: no limit)"),
)
HEADER = len(HEADER_SLOTS)
TIME, STEP, STEP_RTOL, STEP_MAX, H, ROW, ROWS, START_BEFORE, END_BEFORE = range(HEADER)

#: Version of the code array's format.
CODE_VERSION = 3
#: Header of the code array: the version and the number of operations.
CODE_HEADER = 2
#: int64 fields per operation: the opcode and up to five fields.
OP_WIDTH = 6
#: Operations the slaves' code arrays hold.
MAX_OPS = 32


class Operand(NamedTuple):
    """One array range an operation reads or writes.

    Parameters
    ----------
    space : str
        ``"W"``, the native block, or ``"V"``, the value array.
    write : bool
        The operation's destination (one per operation).
    offset : int
        Field (1 to 5) holding its first element.
    size : tuple of (int, int)
        Its length: the product of ``field + plus`` over the pairs (empty: 1 element).
    overlap : str
        For a source in the destination's space: ``"any"`` (copied as by memmove),
        ``"apart"`` (shares no element with the destination) or ``"elementwise"``
        (the destination itself, or apart from it).
    """

    space: str
    write: bool
    offset: int
    size: tuple = ()
    overlap: str = "apart"


class Op(NamedTuple):
    """An operation of a step program.

    Parameters
    ----------
    name : str
        Its name (``GEMV``), in programs, messages and the C enum (``OP_GEMV``).
    code : int
        Its opcode.
    fields : tuple of str
        The names of its fields 1, 2, ...; fields past them must be 0.
    operands : tuple of Operand
        The ranges it reads and writes, the destination first.
    effect : str
        What it does, for the documentation.
    """

    name: str
    code: int
    fields: tuple
    operands: tuple
    effect: str


def _w(offset, *size):
    return Operand("W", True, offset, size)


def _r(offset, *size, overlap="apart", space="W"):
    return Operand(space, False, offset, size, overlap)


#: The operations (``W`` the block, ``V`` the value array, offsets are element indices).
OPS = (
    Op("COPY", 1, ("dst", "src", "n"), (_w(1, (3, 0)), _r(2, (3, 0), overlap="any")),
       "W[dst:dst+n] = W[src:src+n]"),
    Op("LOAD", 2, ("dst", "v", "n"), (_w(1, (3, 0)), _r(2, (3, 0), space="V")),
       "W[dst:dst+n] = V[v:v+n]"),
    Op("STORE", 3, ("v", "src", "n"), (Operand("V", True, 1, ((3, 0),)), _r(2, (3, 0))),
       "V[v:v+n] = W[src:src+n]"),
    Op("GEMV", 4, ("dst", "mat", "src", "rows", "cols"),
       (_w(1, (4, 0)), _r(2, (4, 0), (5, 0)), _r(3, (5, 0))),
       "W[dst:dst+rows] = M @ W[src:src+cols], M row-major at W[mat], every row summed "
       "left to right (ordered_matvec)"),
    Op("ADD", 5, ("dst", "a", "b", "n"),
       (_w(1, (4, 0)), _r(2, (4, 0), overlap="elementwise"),
        _r(3, (4, 0), overlap="elementwise")),
       "W[dst:dst+n] = W[a:a+n] + W[b:b+n]"),
    Op("SUB", 6, ("dst", "a", "b", "n"),
       (_w(1, (4, 0)), _r(2, (4, 0), overlap="elementwise"),
        _r(3, (4, 0), overlap="elementwise")),
       "W[dst:dst+n] = W[a:a+n] - W[b:b+n]"),
    Op("SCALE", 7, ("dst", "src", "n", "s"),
       (_w(1, (3, 0)), _r(2, (3, 0), overlap="elementwise"), _r(4)),
       "W[dst:dst+n] = W[s] * W[src:src+n]"),
    Op("TABLE", 8, ("dst", "thr", "m", "rows", "n"),
       (_w(1, (5, 0)), _r(2, (3, 0)), _r(4, (3, 1), (5, 0))),
       "k = #{j < m : W[TIME] >= W[thr+j]}, W[dst:dst+n] = W[rows+k*n : rows+(k+1)*n]"),
    Op("MUL", 9, ("dst", "a", "b", "n"),
       (_w(1, (4, 0)), _r(2, (4, 0), overlap="elementwise"),
        _r(3, (4, 0), overlap="elementwise")),
       "W[dst:dst+n] = W[a:a+n] * W[b:b+n]"),
    Op("CLIP", 10, ("dst", "src", "n", "lo", "hi"),
       (_w(1, (3, 0)), _r(2, (3, 0), overlap="elementwise"), _r(4), _r(5)),
       "W[dst:dst+n] = numpy.clip(W[src:src+n], W[lo], W[hi]): x, unless x is not NaN and "
       "not x > lo: lo; then that, unless it is not NaN and not < hi: hi"),
    Op("SELECT", 11, ("dst", "mask", "src", "n"),
       (_w(1, (4, 0)), _r(2, (4, 0)), _r(3, (4, 0), overlap="elementwise")),
       "W[dst+i] = W[src+i] where W[mask+i] != 0 (NaN included), for i < n"),
    Op("STREAM", 12, ("dst", "rows", "n", "cap"),
       (_w(1, (3, 0)), _r(2, (4, 0), (3, 0))),
       "k = W[ROW], W[dst:dst+n] = W[rows+k*n : rows+(k+1)*n] (a step needs k < cap)"),
    Op("STREAM_AT", 13, ("dst", "keys", "rows", "n", "cap"),
       (_w(1, (4, 0)), _r(2, (5, 0)), _r(3, (5, 0), (4, 0))),
       "k = W[ROW], W[dst:dst+n] = W[rows+k*n : rows+(k+1)*n] (a step needs k < cap and "
       "W[keys+k] == t + h, the time after the step)"),
)
OP_BY_NAME = {op.name: op for op in OPS}
OP_BY_CODE = {op.code: op for op in OPS}
#: The operations that read row ``k = ROW + 1`` of a stream (the binary advances ``ROW``
#: first), by name: the field of their row count and the field of their keys (or None). A
#: step runs natively only when that row is filled (``k < ROWS``) and among the operation's
#: rows (``k < cap``), and, with keys, keyed by the time after the step (``W[keys + k] ==
#: t + h``); otherwise Python takes the step (and refills the stream).
STREAM_OPS = {"STREAM": ("cap", None), "STREAM_AT": ("cap", "keys")}

#: The arrays a slave hands the binary (``_gateway_buffers``), in order, with their
#: buffer-protocol format and access.
BUFFERS = (
    ("values", "d", "w", "the Real variables"),
    ("index", "q", "r", "value reference -> index in values, or -1"),
    ("fast_in", "B", "r", "value reference -> FAST_* bits"),
    ("flags", "q", "w", "the FLAG_* slots"),
    ("block", "d", "w", "the native block: header, state, workspace, step maps"),
    ("code", "q", "r", "the code array of the published program"),
)


def _contract() -> dict:
    return {"time_rtol": TIME_RTOL, "flags": [n for n, _ in FLAGS],
            "fast": [FAST_INPUT, FAST_STALES], "header": [n for n, _ in HEADER_SLOTS],
            "code": [CODE_VERSION, CODE_HEADER, OP_WIDTH, MAX_OPS],
            "streams": sorted([k, list(v)] for k, v in STREAM_OPS.items()),
            "ops": [[op.name, op.code, list(op.fields),
                     [[o.space, o.write, o.offset, [list(s) for s in o.size], o.overlap]
                      for o in op.operands]] for op in OPS],
            "buffers": [[n, f, a] for n, f, a, _ in BUFFERS]}


#: The contract's name and digest: the binary refuses a slave of another contract.
ABI = "avis-abi-" + hashlib.sha256(json.dumps(_contract(), sort_keys=True).encode()
                                  ).hexdigest()[:16]

_OVERLAP = {"any": "AVIS_ANY", "apart": "AVIS_APART", "elementwise": "AVIS_ELEMENTWISE"}


def _operand_c(o: Operand) -> str:
    sizes = list(o.size) + [(0, 0)] * (2 - len(o.size))   # unused factors
    return (f"{{'{o.space}', {int(o.write)}, {o.offset}, {len(o.size)}, "
            f"{{{sizes[0][0]}, {sizes[1][0]}}}, {{{sizes[0][1]}, {sizes[1][1]}}}, "
            f"{_OVERLAP[o.overlap]}}}")


def c_header() -> str:
    """The C definitions of this contract: ``avis_abi.h``, generated at build time."""
    if any(len(o.size) > 2 for op in OPS for o in op.operands) or \
            max(len(op.operands) for op in OPS) > 4:
        raise ValueError("the C operand table holds at most 4 operands of 2 size factors")
    lines = ["/* Generated from cosim/fmu/abi.py by the build: do not edit. */",
             "#ifndef AVIS_ABI_H", "#define AVIS_ABI_H", "",
             f'#define AVIS_ABI "{ABI}"', f"#define TIME_RTOL {TIME_RTOL!r}", ""]
    lines += [f"#define FLAG_{n} {i}      /* {d} */" for i, (n, d) in enumerate(FLAGS)]
    lines += [f"#define N_FLAGS {N_FLAGS}", f"#define FAST_INPUT {FAST_INPUT}",
              f"#define FAST_STALES {FAST_STALES}", ""]
    lines += [f"#define NATIVE_{n} {i}      /* {d} */" for i, (n, d) in enumerate(HEADER_SLOTS)]
    lines += [f"#define NATIVE_HEADER {HEADER}", f"#define CODE_VERSION {CODE_VERSION}",
              f"#define CODE_HEADER {CODE_HEADER}", f"#define OP_WIDTH {OP_WIDTH}",
              f"#define MAX_OPS {MAX_OPS}", ""]
    lines += ["enum {"] + [f"    OP_{op.name} = {op.code},      /* {op.effect} */"
                           for op in OPS] + ["};", ""]
    lines += [f"#define BUFFER_{n.upper()} {i}" for i, (n, *_) in enumerate(BUFFERS)]
    lines += [f"#define N_BUFFERS {len(BUFFERS)}",
              "static const char *const BUFFER_NAME[N_BUFFERS] = {"
              + ", ".join(f'"{n}"' for n, *_ in BUFFERS) + "};",
              "static const char BUFFER_FORMAT[N_BUFFERS] = {"
              + ", ".join(f"'{f}'" for _, f, *_ in BUFFERS) + "};",
              "static const int BUFFER_WRITABLE[N_BUFFERS] = {"
              + ", ".join("1" if a == "w" else "0" for _, _, a, _ in BUFFERS) + "};", ""]
    lines += ["enum { AVIS_ANY, AVIS_APART, AVIS_ELEMENTWISE };",
              "typedef struct {",
              "    char space;            /* 'W' the block, 'V' the value array */",
              "    int write;             /* the destination */",
              "    int offset;            /* field of its first element */",
              "    int n_size;            /* factors of its length: field + plus */",
              "    int size_field[2], size_plus[2];",
              "    int overlap;           /* AVIS_*, for a source in the destination's space */",
              "} AvisOperand;",
              "typedef struct {",
              "    long long code;",
              "    const char *name;",
              "    int n_fields;",
              "    const char *field[OP_WIDTH - 1];",
              "    int n_operands;",
              "    AvisOperand operand[4];",
              "    int stream_cap, stream_keys;   /* fields of a stream's rows and keys, or 0 */",
              "} AvisOp;",
              f"#define N_OPS {len(OPS)}",
              "static const AvisOp AVIS_OPS[N_OPS] = {"]
    for op in OPS:
        fields = ", ".join(f'"{f}"' for f in op.fields)
        operands = ", ".join(_operand_c(o) for o in op.operands)
        cap, keys = STREAM_OPS.get(op.name, (None, None))
        stream = [op.fields.index(f) + 1 if f else 0 for f in (cap, keys)]
        lines.append(f'    {{{op.code}, "{op.name}", {len(op.fields)}, {{{fields}}}, '
                     f"{len(op.operands)}, {{{operands}}}, {stream[0]}, {stream[1]}}},")
    lines += ["};", "", "#endif", ""]
    return "\n".join(lines)


if __name__ == "__main__":       # python -m cosim.fmu.abi > avis_abi.h
    print(c_header(), end="")
