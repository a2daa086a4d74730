"""Benchmark of the master loop against the same FMI calls made by hand (ratios in one run).

Run: ``python benchmarks/bench_master.py [--fmus DIR] [--steps N]``. Prints the
wall time per macro step and the real-time factor at the controller step (0.25 ms) for

* the master (``cosim.run.master.Master``): its step loop, timed inside ``run``
  (loading and initialisation excluded);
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
import sys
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
from cosim.run.scenarios import scenario  # noqa: E402
from cosim.run.system import connections, feedthrough, step_order  # noqa: E402

H = CONTROLLER_STEP


def master_per_step(fmu_dir, n):
    """Wall time of the master's step loop (loading and initialisation excluded)."""
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=n * H,
                    record=["plant.x"])
    m = Master(spec)
    m.run()
    return m.loop_seconds / n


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
    cases = {"master": lambda: master_per_step(a.fmus, n),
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
    print(f"  master / floor (a)          = {m / res['(a) floor, fmpy low-level calls']:.3f}")
    print(f"  master / high-level (b)     = {m / res['(b) fmpy high-level getReal/setReal']:.3f}")
    print(f"  master / simulate_ssp (c)   = {m / res['(c) fmpy simulate_ssp']:.3f}")
    print(f"  master / monolithic (d)     = {m / res['(d) monolithic numpy loop']:.2f}")
    print(f"  Python floor (e) / master   = {res['(e) floor, every step in Python'] / m:.2f}")


if __name__ == "__main__":
    main()
