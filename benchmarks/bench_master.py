r"""Benchmark of the master loop against the same FMI calls made by hand (ratios in one run).

Run: ``python benchmarks/bench_master.py [--fmus DIR] [--steps N]``. Prints the
wall time per macro step and the real-time factor at the controller step (0.25 ms) for

* the master (``cosim.run.master.Master``): its step loop, timed inside ``run``
  (loading and initialisation excluded), in its C loop;
* the master with its Python loop (``AVIS_COSIM_C_LOOP=0``);
* the C master (``benchmarks/c_master.c``, compiled here): a separate process that
  ``dlopen``\ s the same three FMUs and makes the master's calls, in its order, from
  a plain C loop (loading and initialisation excluded, timed with
  ``CLOCK_MONOTONIC``): the yardstick, ``master / C master``;
* (a) the floor: a bare loop of exactly the master's FMI calls through fmpy's
  low-level ctypes functions, with preallocated arrays;
* (b) a loop of fmpy's documented high-level calls (``getReal``/``setReal``
  with Python lists);
* (c) fmpy's ``simulate_ssp`` on the exported SSP, per step from two run
  lengths (it loads and initialises inside);
* (d) the monolithic numpy loop (``cosim.core.monolithic.sampled_loop``);
* (e) the floor (a) with every step in Python (``native_step = false`` on the three
  FMUs): the FMUs as they ran before their C binary ran linear steps natively;

and the ratios between them.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim import AvisModel, load_gains  # noqa: E402
from cosim.core.ground import Steps  # noqa: E402
from cosim.core.monolithic import sampled_loop  # noqa: E402
from cosim.core.parameters import CONTROLLER_STEP  # noqa: E402
from cosim.run.fmi import FmuInstance  # noqa: E402
from cosim.run.master import Master  # noqa: E402
from cosim.run.native_loop import DISABLE_ENV  # noqa: E402
from cosim.run.scenarios import scenario  # noqa: E402
from cosim.run.system import connections, feedthrough, step_order  # noqa: E402

H = CONTROLLER_STEP


def master_per_step(fmu_dir, n, c_loop=True):
    """Wall time of the master's step loop (loading and initialisation excluded)."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=n * H,
                    record=["plant.x"])
    m = Master(spec)
    old = os.environ.get(DISABLE_ENV)
    os.environ[DISABLE_ENV] = "1" if c_loop else "0"
    try:
        m.run()
    finally:
        if old is None:
            os.environ.pop(DISABLE_ENV, None)
        else:
            os.environ[DISABLE_ENV] = old
    assert m.loop_backend == ("c" if c_loop else "python"), m.loop_fallback
    return m.loop_seconds / n


def _c_master_binary(out_dir):
    """benchmarks/c_master.c compiled with the project's compiler discovery."""
    import subprocess

    import fmpy

    from cosim.fmu.gateway import c_compilers
    src = Path(__file__).resolve().parent / "c_master.c"
    exe = Path(out_dir) / "c_master"
    errors = []
    for cmd, _ in c_compilers():
        full = cmd + ["-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(exe),
                      str(src), "-ldl"]
        r = subprocess.run(full, capture_output=True, text=True)
        if r.returncode == 0:
            return exe
        errors.append(r.stderr[-500:])
    raise SystemExit(f"cannot compile {src}: {errors or 'no C compiler'}")


def c_master_plan(fmu_dir, n):
    """The C master's plan file text: the master's FMUs, start values and calls."""
    from cosim.run.exchange import input_groups
    from cosim.run.fmi import extracted
    from cosim.run.system import _inputs, _outputs
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=n * H)
    m = Master(spec)
    order = m.order
    offset, total, index = {}, 0, {}
    for name in order:
        offset[name] = total
        for j, v in enumerate(_outputs(m.mds[name])):
            index[f"{name}.{v.name}"] = total + j
        total += len(_outputs(m.mds[name]))
    vr_in = {k: {v.name: v.valueReference for v in _inputs(m.mds[k])} for k in order}
    early, late = input_groups(m.algorithm, order, m.connections, index, vr_in,
                               {k: feedthrough(m.mds[k]) for k in order})
    lines = [f"{len(order)} 1"]
    ispec = {i.name: i for i in spec.instances}
    for name in order:
        md, unzip = extracted(ispec[name].fmu)
        lib = Path(unzip) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        lines.append(f"{lib} {name} {md.guid} {(Path(unzip) / 'resources').as_uri()}")
    starts = []
    for i, name in enumerate(order):
        variables = {v.name: v for v in m.mds[name].modelVariables}
        for var, value in m.start_values[name].items():
            v = variables[var]
            kind = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B"}.get(
                v.type, "S")
            text = str(int(value)) if kind in "IB" else repr(float(value)) \
                if kind == "R" else str(value)
            assert text and " " not in text, (var, value)
            starts.append(f"{i} {kind} {v.valueReference} {text}")
    lines += [str(len(starts))] + starts
    calls = []
    for i, name in enumerate(order):
        def put(pairs, i=i):
            for src, _ in pairs:
                assert not isinstance(src, list), "the C master has no gains"
            if pairs:
                calls.append(f"S {i} {len(pairs)} " + " ".join(f"{vr} {src}" for src, vr
                                                                 in pairs))
        put(early[name])
        outs = [v.valueReference for v in _outputs(m.mds[name])]
        calls.append(f"G {i} {len(outs)} " + " ".join(map(str, outs)) + f" {offset[name]}")
    for i, name in enumerate(order):
        if late[name]:
            calls.append(f"S {i} {len(late[name])} " + " ".join(
                f"{vr} {src}" for src, vr in late[name]))
    lines += [f"{total} {len(calls)}"] + calls + [f"{spec.start!r} {H!r} {n}"]
    return "\n".join(lines) + "\n"


def c_master_per_step(exe, plan_file):
    """(C master) the plan run by benchmarks/c_master.c, in a process of its own."""
    import subprocess
    r = subprocess.run([str(exe), str(plan_file)], capture_output=True, text=True,
                       timeout=600)
    if r.returncode != 0:
        raise SystemExit(f"c_master failed: {r.stderr[-2000:]}")
    return float(r.stdout.split("us_per_step")[1].split()[0]) * 1e-6


def _open_three(fmu_dir, native=True):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=1.0)
    insts = [FmuInstance(Path(i.fmu), i.name, {**i.start_values, "native_step": native}
                         ).initialize() for i in spec.instances]
    m = Master(spec)
    return spec, m, {i.name: i for i in insts}


def floor_per_step(fmu_dir, n, high_level=False, native=True):
    """The master's FMI calls, in its order, by hand: (a) low level or (b) high level.

    Per step, in the dependency order: set the inputs that an output depends on and
    whose sources come earlier (none: the FMUs have no direct feedthrough), get the
    outputs; then set the remaining inputs, one call per instance; then doStep.
    """
    spec, m, insts = _open_three(fmu_dir, native)
    try:
        conns = connections(spec, m.mds)
        order = step_order(spec, m.mds, conns)
        pos = {name: i for i, name in enumerate(order)}
        outs = {k: [v.valueReference for v in i.md.modelVariables if v.causality == "output"]
                for k, i in insts.items()}

        fed = {k: feedthrough(i.md) for k, i in insts.items()}

        def group(early):
            g = {k: [] for k in insts}
            for s, sv, d, dv, _ in conns:
                if (dv in fed[d] and pos[s] < pos[d]) == early:
                    g[d].append((s, outs[s].index(insts[s].vars[sv].valueReference),
                                 insts[d].vars[dv].valueReference))
            return g

        early, late = group(True), group(False)
        if high_level:
            vals = {}
            t = time.perf_counter()
            for k in range(n):
                for name in order:
                    f = insts[name].fmu
                    if early[name]:
                        f.setReal([c[2] for c in early[name]],
                                  [vals[c[0]][c[1]] for c in early[name]])
                    vals[name] = f.getReal(outs[name])
                for name in order:
                    if late[name]:
                        insts[name].fmu.setReal([c[2] for c in late[name]],
                                                [vals[c[0]][c[1]] for c in late[name]])
                for name in order:
                    insts[name].fmu.doStep(k * H, H)
            return (time.perf_counter() - t) / n
        # one value array for all outputs, as the master has; inputs gathered with take
        offset, total = {}, 0
        for k in order:
            offset[k] = total
            total += len(outs[k])
        vals = np.zeros(total)
        c_out = {k: (ctypes.c_double * len(outs[k])).from_buffer(vals, offset[k] * 8)
                 for k in order}
        vr_out = {k: (ctypes.c_uint * len(v))(*v) for k, v in outs.items()}

        def buffers(g):
            out = {}
            for k, cs in g.items():
                if cs:
                    buf = (ctypes.c_double * len(cs))()
                    src = np.array([offset[c[0]] + c[1] for c in cs], dtype=np.intp)
                    out[k] = ((ctypes.c_uint * len(cs))(*[c[2] for c in cs]), len(cs), buf,
                              np.ctypeslib.as_array(buf), src)
            return out

        eb, lb = buffers(early), buffers(late)

        take = vals.take

        def fill(b):
            take(b[4], out=b[3])

        t = time.perf_counter()
        for k in range(n):
            for name in order:
                f = insts[name].fmu
                if name in eb:
                    b = eb[name]
                    fill(b)
                    f.fmi2SetReal(f.component, b[0], b[1], b[2])
                f.fmi2GetReal(f.component, vr_out[name], len(outs[name]), c_out[name])
            for name in order:
                if name in lb:
                    f, b = insts[name].fmu, lb[name]
                    fill(b)
                    f.fmi2SetReal(f.component, b[0], b[1], b[2])
            for name in order:
                f = insts[name].fmu
                f.fmi2DoStep(f.component, k * H, H, 1)
        return (time.perf_counter() - t) / n
    finally:
        for i in insts.values():
            i.close()


def ssp_per_step(fmu_dir, n):
    """(c) fmpy's own SSP master on the exported system (loading excluded by two lengths)."""
    import tempfile

    from fmpy.ssp.simulation import simulate_ssp

    from cosim.run.ssp import export_ssp, fmpy_parameter_set
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=n * H)
    with tempfile.TemporaryDirectory() as tmp:
        ssp = export_ssp(spec, Path(tmp) / "avis.ssp")
        ps = fmpy_parameter_set(ssp)

        def run(steps):
            t = time.perf_counter()
            simulate_ssp(str(ssp), stop_time=steps * H, step_size=H, parameter_set=ps)
            return time.perf_counter() - t
        t1, t2 = run(n // 4), run(n)
    return (t2 - t1) / (n - n // 4)


def monolithic_per_step(fmu_dir, n):
    g = load_gains(Path(fmu_dir) / "gains.json")["noninteracting"]
    t = time.perf_counter()
    sampled_loop(AvisModel(), g, Steps(), H, n)
    return (time.perf_counter() - t) / n


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fmus", type=Path, default=Path("build/fmus"),
                   help="folder with the four FMUs and gains.json (default build/fmus; "
                        "built if missing)")
    p.add_argument("--steps", type=int, default=4000, help="macro steps per run")
    p.add_argument("--repeat", type=int, default=5, help="repeats; the best is reported")
    a = p.parse_args(argv)
    if not (a.fmus / "AvisPlant.fmu").exists():
        from cosim.apps.fmus import build_fmus
        build_fmus(a.fmus)          # the design first: build_all needs a gains file
    n = a.steps
    tmp = tempfile.mkdtemp(prefix="bench_master_")
    exe = _c_master_binary(tmp)
    plan = Path(tmp) / "plan.txt"
    plan.write_text(c_master_plan(a.fmus, n))
    cases = {"master": lambda: master_per_step(a.fmus, n),
             "C master (benchmarks/c_master.c)": lambda: c_master_per_step(exe, plan),
             "master, Python loop": lambda: master_per_step(a.fmus, n, c_loop=False),
             "(a) floor, fmpy low-level calls": lambda: floor_per_step(a.fmus, n),
             "(b) fmpy high-level getReal/setReal":
                 lambda: floor_per_step(a.fmus, n, high_level=True),
             "(c) fmpy simulate_ssp": lambda: ssp_per_step(a.fmus, n),
             "(d) monolithic numpy loop": lambda: monolithic_per_step(a.fmus, n),
             "(e) floor, every step in Python": lambda: floor_per_step(a.fmus, n,
                                                                       native=False)}
    # interleaved repeats, best of each: the least disturbed measurement
    res = {k: float("inf") for k in cases}
    for _ in range(a.repeat):
        for k, f in cases.items():
            res[k] = min(res[k], f())
    print(f"three-FMU loop (ground, plant, noninteracting controller), h = {H:g} s, "
          f"{n} steps, best of {a.repeat}")
    for name, sec in res.items():
        print(f"  {name:40s} {sec * 1e6:8.1f} us/step   {H / sec:7.1f} x real time")
    m = res["master"]
    c = res["C master (benchmarks/c_master.c)"]
    print(f"  master / C master           = {m / c:.3f}   (target <= 2)")
    print(f"  Python loop / C loop        = {res['master, Python loop'] / m:.2f}")
    print(f"  master / floor (a)          = {m / res['(a) floor, fmpy low-level calls']:.3f}")
    print(f"  master / high-level (b)     = {m / res['(b) fmpy high-level getReal/setReal']:.3f}")
    print(f"  master / simulate_ssp (c)   = {m / res['(c) fmpy simulate_ssp']:.3f}")
    print(f"  master / monolithic (d)     = {m / res['(d) monolithic numpy loop']:.2f}")
    print(f"  Python floor (e) / master   = {res['(e) floor, every step in Python'] / m:.2f}")


if __name__ == "__main__":
    main()
