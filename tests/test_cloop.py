"""The master's C loop against its Python loop, over fake FMUs made of ctypes callbacks.

The fakes are C-callable FMI functions written in Python: their outputs depend on
their inputs, their state and the time, so any difference in a value passed, an order
of calls or a time shows in the recorded rows, which must be equal bit for bit.
"""

import ctypes
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.run import native_loop
from cosim.run.exchange import Call, Plan, build_plan
from cosim.run.native_loop import NativeLoop, loop_library
from cosim.run.pacing import Recorder
from cosim.run.stepping import Fail, Stepper
from cosim.run.system import SystemSpec

GET = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                       ctypes.c_size_t, ctypes.POINTER(ctypes.c_double))
SET = GET
STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                        ctypes.c_int)


class Fake:
    """An FMU of ``n_out`` outputs and ``n_in`` inputs behind C function pointers;
    ``fail_at`` = (function, call count): that call returns fmi2Error (3)."""

    def __init__(self, name, n_out, n_in, seed, fail_at=None):
        self.name, self.n_out, self.n_in = name, n_out, n_in
        self.state = float(seed)
        self.inputs = [0.0] * n_in
        self.calls = {"get": 0, "set": 0, "step": 0}
        self.fail_at = fail_at
        self.comp = ctypes.c_void_p(1000 + seed)
        self.getReal, self.setReal, self.doStep = GET(self._get), SET(self._set), \
            STEP(self._step)
        self.inst = self

    def _bad(self, what):
        self.calls[what] += 1
        return self.fail_at is not None and self.fail_at == (what, self.calls[what])

    def _get(self, comp, vr, n, out):
        if self._bad("get"):
            return 3
        for i in range(n):
            out[i] = math.sin(self.state * (vr[i] + 1)) * 10.0 ** (vr[i] % 5 - 2)
        return 0

    def _set(self, comp, vr, n, vals):
        if self._bad("set"):
            return 3
        for i in range(n):
            self.inputs[vr[i] - 100] = vals[i]
        return 1 if vals[0] > 0.9 else 0          # fmi2Warning is no failure

    def _step(self, comp, t, h, no_prior):
        if self._bad("step"):
            return 3
        # a chaotic map: one bit of difference in a value set grows into the outputs
        self.state = math.sin(3.9 * self.state + sum(v * (i + 1) for i, v in
                                                     enumerate(self.inputs)) + t)
        return 0


def _system(fail_at=None, delays=None, every=1):
    """Three fakes: plain, gained (several terms per input) and delayed connections."""
    fakes = [Fake("a", 3, 2, 1), Fake("b", 4, 3, 2), Fake("c", 2, 2, 3, fail_at)]
    offset = {"a": 0, "b": 3, "c": 7}
    out_vrs = {"a": [0, 1, 2], "b": [0, 1, 2, 3], "c": [0, 1]}
    late = {"a": [(3, 100), ([(7, 0.5), (8, -1.25)], 101)],
            "b": [(0, 100), (1, 101), ([(2, 3.0), (0, 1e-3), (2, 0.1)], 102)],
            "c": [([(4, 1.5), (5, 2.0), (6, 1 / 3)], 100), (2, 101)]}
    early = {n: [] for n in offset}
    slots = {f.name: f for f in fakes}
    vals = np.zeros(9)
    plan = build_plan(["a", "b", "c"], slots, early, late, out_vrs, offset, vals,
                      delays or {})
    n_steps = 97
    spec = SystemSpec([], step=1e-3, stop=0.25 + n_steps * 1e-3, start=0.25)
    index = {f"v{i}": i for i in range(9)}
    rec = Recorder(list(index), index, spec.n_steps, every)
    return spec, plan, vals, rec, slots, fakes


def _run(native, **kw):
    spec, plan, vals, rec, slots, fakes = _system(**kw)
    lib, why = loop_library()
    assert lib is not None, why
    nl = NativeLoop(lib, plan, vals, rec.idx, rec.every, spec.start, spec.step,
                    spec.n_steps) if native else None
    at = [None, 0, spec.start]
    err = None
    try:
        Stepper(spec, plan, vals, rec, slots, at, nl).run()
    except Fail as f:
        err = (f.function, f.status, f.slot.name, f.k, f.t)
    return rec.rows_so_far().copy(), err, [f.calls for f in fakes]


@pytest.mark.parametrize("kw", [{}, {"delays": {"a": 2, "c": 1}}, {"every": 7},
                                {"delays": {"b": 3}, "every": 4}])
def test_c_loop_equals_python_loop_bit_for_bit(kw):
    """Plain, delayed and gained inputs (several terms, summed left to right), records
    every step or every 4th or 7th (97 steps: the last point unrecorded)."""
    c, err_c, calls_c = _run(True, **kw)
    p, err_p, calls_p = _run(False, **kw)
    assert err_c is None and err_p is None
    assert c.shape == (97 // kw.get("every", 1) + 1, 10)
    np.testing.assert_array_equal(c.view(np.int64), p.view(np.int64))
    assert calls_c == calls_p
    np.testing.assert_array_equal(c[:, 0], 0.25 + np.arange(len(c)) * kw.get("every", 1)
                                  * 1e-3)
    assert np.ptp(c[:, 1:], axis=0).min() > 0           # every output moves


@pytest.mark.parametrize("fail_at", [("get", 40), ("set", 61), ("step", 33)])
def test_c_loop_failure_names_the_call_step_and_time(fail_at):
    """A status above fmi2Warning stops both loops at the same call, with the same rows."""
    c, err_c, calls_c = _run(True, fail_at=fail_at, every=3)
    p, err_p, calls_p = _run(False, fail_at=fail_at, every=3)
    name = {"get": "fmi2GetReal", "set": "fmi2SetReal", "step": "fmi2DoStep"}[fail_at[0]]
    assert err_c == err_p and err_c[0] == name and err_c[1] == 3 and err_c[2] == "c"
    k = err_c[3]
    assert k == fail_at[1] - 1 and err_c[4] == 0.25 + k * 1e-3
    assert len(c) == (k - 1) // 3 + 1 + (name == "fmi2DoStep" and k % 3 == 0)
    np.testing.assert_array_equal(c, p)
    assert calls_c == calls_p


def test_unsupported_plans_are_refused():
    """A Python function in place of an FMU's C function, or an input manipulator the C
    loop does not know, is a TypeError (the master then runs the Python loop)."""
    spec, plan, vals, rec, slots, fakes = _system()
    lib, _ = loop_library()
    args = (vals, rec.idx, 1, spec.start, spec.step, spec.n_steps)
    bad = plan.writes[0]._replace(src=[1, 2])
    with pytest.raises(TypeError, match="an input manipulator the C loop does not serve"):
        NativeLoop(lib, Plan(plan.reads, [bad], plan.steps), *args)
    wrapped = plan.reads[0]._replace(fn=lambda *a: 0)
    with pytest.raises(TypeError, match="is not a C function"):
        NativeLoop(lib, Plan([wrapped], [], plan.steps), *args)
    assert isinstance(plan.reads[0], Call)


def test_compiled_once_under_a_lock(tmp_path):
    """Two processes starting on an empty cache at once: both get the loop, one library
    is built, no temporary is left."""
    code = ("from cosim.run.native_loop import loop_library\n"
            "lib, why = loop_library()\nprint(lib is not None, why)")
    env = {**__import__("os").environ, "AVIS_COSIM_CACHE": str(tmp_path)}
    env.pop("AVIS_COSIM_C_LOOP", None)
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert all(o[0].startswith("True") for o in outs), outs
    files = sorted(p.name for p in (tmp_path / "cloop").iterdir())
    assert len([f for f in files if f.endswith(".so")]) == 1, files
    assert not [f for f in files if "tmp" in f], files


def test_no_compiler_and_switch_fall_back(tmp_path, monkeypatch):
    """No compiler (an empty cache, compiler discovery finds none) or the switch
    ``AVIS_COSIM_C_LOOP=0``: no loop, and the reason says why."""
    import cosim.fmu.gateway as gateway
    monkeypatch.setenv("AVIS_COSIM_CACHE", str(tmp_path))
    monkeypatch.setattr(gateway, "c_compilers", lambda: [])
    native_loop._library.cache_clear()
    try:
        lib, why = loop_library()
        assert lib is None and "no C compiler" in why
        monkeypatch.setenv("AVIS_COSIM_C_LOOP", "0")
        lib, why = loop_library()
        assert lib is None and "switched off by AVIS_COSIM_C_LOOP=0" in why
    finally:
        native_loop._library.cache_clear()
