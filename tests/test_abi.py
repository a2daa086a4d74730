"""One source for the Python-C contract: the generated header, and the C programs' numpy twins."""

import ctypes
import json
import re

import numpy as np
import pytest

from cosim.fmu import abi
from cosim.fmu.abi import CODE_HEADER, HEADER, MAX_OPS, OP_WIDTH
from cosim.fmu.gateway import ABI_HEADER, GATEWAY_DIR, compile_c, gateway_sources
from cosim.fmu.native import SEMANTICS, check_program, ready, run_program

from .test_fmu_programs import MALFORMED, malformed_code


def _dump_source() -> str:
    """A C function that prints the contract as the compiled C holds it (after the
    preprocessor), as JSON: every constant, the enum, the buffer and operand tables."""
    flags = ", ".join(f'\\"{n}\\": %d' for n, _ in abi.FLAGS)
    slots = ", ".join(f'\\"{n}\\": %d' for n, _ in abi.HEADER_SLOTS)
    enum = ", ".join(f'\\"{op.name}\\": %d' for op in abi.OPS)
    return f"""
#include <stdio.h>
#include "avis_abi.h"
#define PUT(...) k += (size_t)snprintf(out + k, k < n ? n - k : 0, __VA_ARGS__)
int avis_dump(char *out, size_t n)
{{
    size_t k = 0;
    int i, j, f;
    PUT("{{\\"abi\\": \\"%s\\", \\"time_rtol\\": %.17g, ", AVIS_ABI, TIME_RTOL);
    PUT("\\"flags\\": {{{flags}}}, ", {", ".join(f"FLAG_{n}" for n, _ in abi.FLAGS)});
    PUT("\\"n_flags\\": %d, \\"fast\\": [%d, %d], ", N_FLAGS, FAST_INPUT, FAST_STALES);
    PUT("\\"header\\": {{{slots}}}, ", {", ".join(f"NATIVE_{n}" for n, _ in abi.HEADER_SLOTS)});
    PUT("\\"n_header\\": %d, \\"code\\": [%d, %d, %d, %d], ", NATIVE_HEADER, CODE_VERSION,
        CODE_HEADER, OP_WIDTH, MAX_OPS);
    PUT("\\"enum\\": {{{enum}}}, ", {", ".join(f"OP_{op.name}" for op in abi.OPS)});
    PUT("\\"buffers\\": [");
    for (i = 0; i < N_BUFFERS; i++)
        PUT("%s[\\"%s\\", \\"%c\\", %d]", i ? ", " : "", BUFFER_NAME[i], BUFFER_FORMAT[i],
            BUFFER_WRITABLE[i]);
    PUT("], \\"ops\\": [");
    for (i = 0; i < N_OPS; i++) {{
        const AvisOp *op = &AVIS_OPS[i];
        PUT("%s[\\"%s\\", %lld, [", i ? ", " : "", op->name, op->code);
        for (j = 0; j < op->n_fields; j++) PUT("%s\\"%s\\"", j ? ", " : "", op->field[j]);
        PUT("], [");
        for (j = 0; j < op->n_operands; j++) {{
            const AvisOperand *o = &op->operand[j];
            PUT("%s[\\"%c\\", %d, %d, [", j ? ", " : "", o->space, o->write, o->offset);
            for (f = 0; f < o->n_size; f++)
                PUT("%s[%d, %d]", f ? ", " : "", o->size_field[f], o->size_plus[f]);
            PUT("], %d]", o->overlap);
        }}
        PUT("]]");
    }}
    PUT("]}}");
    return (int)k;
}}
"""


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    """The binary's checker and interpreter (program_check.c, program_run.c), compiled with
    the generated header and a dump of the contract, loaded with ctypes."""
    folder = tmp_path_factory.mktemp("clib")
    (folder / "abi_dump.c").write_text(_dump_source())
    lib = compile_c([GATEWAY_DIR / "program_check.c", GATEWAY_DIR / "program_run.c",
                     folder / "abi_dump.c"], folder / "programs.so", ["-Werror"])
    assert lib is not None
    c = ctypes.CDLL(str(lib))
    i64, f64 = ctypes.POINTER(ctypes.c_longlong), ctypes.POINTER(ctypes.c_double)
    c.avis_check_program.argtypes = [i64, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t,
                                     ctypes.c_char_p, ctypes.c_size_t]
    c.avis_run_program.argtypes = [i64, f64, f64, ctypes.c_double, ctypes.c_double]
    c.avis_program_ready.argtypes = [i64, f64, ctypes.c_double, ctypes.c_double]
    c.avis_dump.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    c.header = (folder / ABI_HEADER).read_text()
    return c


def _c_check(c, code, nw, nv):
    msg = ctypes.create_string_buffer(600)
    code = np.ascontiguousarray(code, dtype=np.int64)
    ok = c.avis_check_program(code.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
                              code.size, nw, nv, msg, len(msg))
    return None if ok else msg.value.decode()


def test_the_compiled_header_is_generated_from_the_python_module(clib):
    assert clib.header == abi.c_header()
    hand = []
    for path in sorted(GATEWAY_DIR.iterdir()):
        text = path.read_text()
        hand += [f"{path.name}: {m}" for m in re.findall(
            r"#define\s+(?:FLAG_|NATIVE_|CODE_|OP_WIDTH|MAX_OPS|FAST_|TIME_RTOL|AVIS_ABI)\w*"
            r"|OP_[A-Z]+\s*=\s*\d", text)]
    assert hand == [], "the contract is defined by hand in C: " + "; ".join(hand)
    assert not (GATEWAY_DIR / ABI_HEADER).exists()          # generated at build time only


def test_the_c_side_sees_the_python_contract(clib):
    """What the compiled C holds, printed by C: every constant, opcode and operand rule."""
    buf = ctypes.create_string_buffer(20000)
    assert clib.avis_dump(buf, len(buf)) < len(buf)
    got = json.loads(buf.value.decode())
    overlap = {"any": 0, "apart": 1, "elementwise": 2}
    assert got == {
        "abi": abi.ABI, "time_rtol": abi.TIME_RTOL,
        "flags": {n: i for i, (n, _) in enumerate(abi.FLAGS)}, "n_flags": abi.N_FLAGS,
        "fast": [abi.FAST_INPUT, abi.FAST_STALES],
        "header": {n: i for i, (n, _) in enumerate(abi.HEADER_SLOTS)}, "n_header": HEADER,
        "code": [abi.CODE_VERSION, CODE_HEADER, OP_WIDTH, MAX_OPS],
        "enum": {op.name: op.code for op in abi.OPS},
        "buffers": [[n, f, int(a == "w")] for n, f, a, _ in abi.BUFFERS],
        "ops": [[op.name, op.code, list(op.fields),
                 [[o.space, int(o.write), o.offset, [list(x) for x in o.size],
                   overlap[o.overlap]] for o in op.operands]] for op in abi.OPS]}
    # and the slaves' own names for them are the module's
    assert (abi.FLAG_STALE, abi.FLAG_READER, abi.TIME, abi.H) == (
        got["flags"]["STALE"], got["flags"]["READER"], got["header"]["TIME"],
        got["header"]["H"])


def test_every_operation_has_its_semantics_on_both_sides():
    run_c = (GATEWAY_DIR / "program_run.c").read_text()
    cases = set(re.findall(r"case OP_([A-Z_]+):", run_c))
    assert cases == set(abi.OP_BY_NAME), cases ^ set(abi.OP_BY_NAME)
    assert set(SEMANTICS) == set(abi.OP_BY_CODE)
    assert len(abi.OP_BY_CODE) == len(abi.OPS) and 0 not in abi.OP_BY_CODE
    for op in abi.OPS:                       # the destination first, one per operation
        assert op.operands[0].write and not any(o.write for o in op.operands[1:]), op.name
        assert all(1 <= o.offset <= len(op.fields) for o in op.operands), op.name


@pytest.mark.parametrize("name", list(MALFORMED))
def test_the_c_checker_refuses_each_malformed_program_with_the_python_message(clib, name):
    code, nw, nv = malformed_code(name)
    msg = _c_check(clib, code, nw, nv)
    assert msg is not None and msg == check_program(code, nw, nv)
    assert re.fullmatch(MALFORMED[name][2], msg), msg


def _random_code(rng, n_ops, nw, nv):
    """Rows of known and unknown opcodes with fields near the arrays' edges."""
    code = np.zeros(CODE_HEADER + MAX_OPS * OP_WIDTH, dtype=np.int64)
    code[0], code[1] = abi.CODE_VERSION, n_ops
    edges = np.array([0, 1, 2, HEADER - 1, HEADER, nv - 1, nv, nw // 2, nw - 1, nw, nw + 1,
                      -1, 2**31, 2**62, -2**63, 2**63 - 1])
    for i in range(n_ops):
        row = code[CODE_HEADER + i * OP_WIDTH:CODE_HEADER + (i + 1) * OP_WIDTH]
        op = abi.OPS[rng.integers(len(abi.OPS))]
        row[0] = op.code if rng.random() < 0.95 else rng.integers(-3, 12)
        for k in range(1, len(op.fields) + 1):
            row[k] = rng.choice(edges) if rng.random() < 0.3 else rng.integers(0, 12)
        if op.name in abi.STREAM_OPS and rng.random() < 0.6:    # rows clear of dst
            row[1:len(op.fields) + 1] = [rng.integers(HEADER, HEADER + 8)] + [
                rng.integers(30, 40) for _ in op.fields[1:-2]] + [rng.integers(0, 4),
                                                                  rng.integers(0, 5)]
        if rng.random() < 0.05:
            row[OP_WIDTH - 1] = 1
    return code


def test_the_two_checkers_agree_on_random_programs(clib):
    """Fields at and past every edge, sizes that overflow int64, unknown opcodes, bad
    counts and versions: the same verdict and the same message on both sides."""
    rng = np.random.default_rng(26)
    kinds = set()
    for k in range(4000):
        nw, nv = int(rng.integers(HEADER, 40)), int(rng.integers(0, 20))
        code = _random_code(rng, int(rng.integers(1, 4)), nw, nv)
        if k % 97 == 0:
            code[1] = rng.choice([0, -1, MAX_OPS + 1, 2**40])
        if k % 89 == 0:
            code[0] = 1
        py_msg = check_program(code, nw, nv)
        assert _c_check(clib, code, nw, nv) == py_msg, (k, code[:CODE_HEADER + 3 * OP_WIDTH])
        kinds.add(None if py_msg is None else re.sub(r"-?\d+|\(\w+\)|\w+ =|\w+ overlaps",
                                                     "_", py_msg))
    assert None in kinds and len(kinds) >= 9, kinds    # accepted ones, and every refusal


def _run_stepwise(code, W, V):
    """The numpy semantics, one operation at a time: whether every value a STORE wrote was
    finite when it was stored (what the C returns)."""
    finite = True
    for r in code[CODE_HEADER:].reshape(-1, OP_WIDTH)[:code[1]]:
        o = [int(x) for x in r]
        if o[0] == abi.OP_BY_NAME["STORE"].code:
            finite &= bool(np.isfinite(W[o[2]:o[2] + o[3]]).all())
        SEMANTICS[o[0]](W, V, *o[1:])
    return finite


def _stream_header(rng, code, W, t, h):
    """A header that accepts a step of ``h`` from ``t``, a stream cursor near its rows, and
    the keys of STREAM_AT operations mostly at ``t + h``."""
    W[abi.STEP], W[abi.STEP_RTOL], W[abi.STEP_MAX] = h, 0.0, np.inf
    W[abi.START_BEFORE] = W[abi.END_BEFORE] = np.inf
    W[abi.ROW] = rng.choice([-1.0, 0.0, 1.0, 2.0, 0.5, np.nan])
    W[abi.ROWS] = float(rng.integers(0, 5))
    k = W[abi.ROW] + 1.0
    at = abi.OP_BY_NAME["STREAM_AT"].code
    for r in code[CODE_HEADER:].reshape(-1, OP_WIDTH)[:code[1]]:
        if r[0] == at and np.isfinite(k) and 0 <= k < r[5] and k == int(k) and \
                HEADER <= r[2] + int(k) < W.size and rng.random() < 0.8:
            W[r[2] + int(k)] = t + h


def test_the_two_interpreters_agree_bit_for_bit_on_random_programs(clib):
    """Random valid programs (random fields the checker accepts) over data of mixed
    magnitude, NaN and inf included, with stream cursors in and out of their rows: the same
    readiness, then the same block, values and finite flag."""
    rng = np.random.default_rng(27)
    i64, f64 = ctypes.POINTER(ctypes.c_longlong), ctypes.POINTER(ctypes.c_double)
    ran, flags, readies = set(), set(), set()
    for k in range(4000):
        nw, nv = 60, 16
        code = _random_code(rng, int(rng.integers(1, 6)), nw, nv)
        if check_program(code, nw, nv) is not None:
            continue
        W = rng.standard_normal(nw) * 10.0 ** rng.integers(-200, 200, nw)
        V = rng.standard_normal(nv) * 10.0 ** rng.integers(-200, 200, nv)
        if k % 5 == 0:
            W[rng.integers(HEADER, nw)] = rng.choice([np.nan, np.inf, -np.inf])
        h, t = float(rng.uniform(1e-5, 1.0)), float(rng.uniform(0.0, 10.0))
        _stream_header(rng, code, W, t, h)
        is_ready = ready(code, W, t, h)
        assert bool(clib.avis_program_ready(code.ctypes.data_as(i64), W.ctypes.data_as(f64),
                                            t, h)) == is_ready, k
        readies.add(is_ready)
        if not is_ready:
            continue
        Wc, Vc, Wp, Vp = W.copy(), V.copy(), W.copy(), V.copy()
        finite = clib.avis_run_program(code.ctypes.data_as(i64), Wc.ctypes.data_as(f64),
                                       Vc.ctypes.data_as(f64), h, t + h)
        Wr, Vr = Wp.copy(), Vp.copy()
        Wp[abi.H], Wp[abi.TIME] = h, t + h
        Wp[abi.ROW] += 1.0
        with np.errstate(all="ignore"):            # overflow is part of the test
            expect = _run_stepwise(code, Wp, Vp)
            assert run_program(code, Wr, Vr, h, t + h) == expect
        assert Wc.tobytes() == Wp.tobytes() == Wr.tobytes(), k
        assert Vc.tobytes() == Vp.tobytes() == Vr.tobytes(), k
        assert bool(finite) == expect, k
        flags.add(expect)
        ran.update(int(r[0]) for r in code[CODE_HEADER:].reshape(-1, OP_WIDTH)[:code[1]])
    assert ran == set(abi.OP_BY_CODE) and flags == {True, False}, (ran, flags)
    assert readies == {True, False}


def test_the_binary_carries_this_contract_and_exports_fmi2_alone(tmp_path):
    """The digest of this module is compiled into the binary the build puts in the FMUs
    (the handshake compares it with the slave's), and the units' functions stay inside."""
    import subprocess

    from cosim.fmu.gateway import compile_gateway
    lib = compile_gateway()
    assert lib is not None and abi.ABI.encode() in lib.read_bytes()
    # the same sources give the same bytes, wherever they are compiled (no build folder
    # in the binary): install_gateway tells the current binary by them
    again = compile_c(gateway_sources(), tmp_path / "again" / "gateway.so",
                      ["-fvisibility=hidden"])
    assert again.read_bytes() == lib.read_bytes()
    assert [p.name for p in gateway_sources()] == sorted(
        ["fmi2_calls.c", "fmi2_instance.c", "program_check.c", "program_run.c",
         "python_calls.c", "python_start.c"])
    out = subprocess.run(["objdump", "-T", str(lib)], capture_output=True, text=True,
                         check=True).stdout
    exported = {line.split()[-1] for line in out.splitlines()
                if " .text" in line and "DF" in line}
    assert exported and all(name.startswith("fmi2") for name in exported), exported
    assert len(exported) == 34                    # the FMI 2.0 co-simulation functions
