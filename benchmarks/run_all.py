r"""The three ratios of the performance issue, measured side by side in one run.

Run: ``python benchmarks/run_all.py [--fmus DIR] [--steps N] [--repeat R] [--runs R]
[--before DIR] [--no-foreign]``. Over the same three FMUs (ground, plant, noninteracting
controller) at the controller step, with every case interleaved in each repeat and the
best repeat of each reported:

1. **master / C master**: the master's step loop (``cosim.run.master.Master``, its C
   loop, loading and initialisation excluded) against ``benchmarks/c_master.c`` making
   the same calls (see ``bench_master.py``), per macro step; target <= 2;
2. **VC per step / ideal steps per step**: the master's per-step cost on the ``vc``
   floor and on ``paper-steps`` (ideal ground steps), each by the difference of two stop
   times (``N`` and ``N/4`` steps), so that the runs' fixed costs cancel; target <= 1.5.
   ``N`` is 400 000 by default (100 s), so that the shorter run holds every start cost:
   the source's first blocks (1024, 2048, 4096 rows, then 8192 at a time), and the
   tenth of a second for which OpenBLAS's worker threads spin after the plant's
   discretisation at the first step, taking a core that the source's thread then
   shares. Runs within that tenth (``--steps`` of some 40 000) measure the VC floor's
   thread against that spin: 1.3 to 1.8 here, where a process with one OpenBLAS
   thread gives 1.1 to 1.3 at the same length;
3. **sweep per run / C master's 28 000 steps**: a serial sweep of 7 s Fig. 4 runs
   (``run_chunk``, as ``cosim sweep`` runs a chunk: the FMUs loaded once, then per run
   ``fmi2Reset``, start values, initialisation, 28 000 steps, metrics) against the C
   master's cost of those 28 000 steps: its loop alone (the strict figure) and its whole
   process (start, loading, initialisation and the loop: what a fresh run costs in C);
   target <= 4.

Also: the per-run fixed cost of the three FMUs (``fmi2Reset``, the start values of a
sweep run and the initialisation; with ``--before DIR``, the same with FMUs built before
reset in place, which create their slaves again) and, unless ``--no-foreign``, the
per-step cost of libcosim (C++, ``simulate_until``) and ecos (a Python loop of
``sim.step``) on the exported SSP of the same system, each by the difference of two
stop times. No figure here is a test: the tests assert the numbers, not the times.
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_master import _c_master_binary, c_master_per_step, c_master_plan  # noqa: E402

from cosim.core.parameters import CONTROLLER_STEP  # noqa: E402
from cosim.run.master import Master  # noqa: E402
from cosim.run.scenarios import scenario  # noqa: E402

H = CONTROLLER_STEP
#: Steps of a 7 s Fig. 4 run.
FIG4_STEPS = 28_000


def loop_times(fmu_dir, name, n, **kw):
    """``(wall, cpu)``: the master's step loop for ``n`` steps of scenario ``name`` [s],
    and the process's CPU time of the whole run (every thread; loading included).

    Parameters
    ----------
    fmu_dir : Path
        The FMUs.
    name : str
        The scenario.
    n : int
        Steps.
    **kw
        More scenario options.
    """
    spec = scenario(name, fmu_dir, "noninteracting", step=H, stop=n * H,
                    record=["plant.x"], **kw)
    m = Master(spec)
    cpu = time.process_time()
    m.run()
    cpu = time.process_time() - cpu
    assert m.loop_backend == "c", m.loop_fallback
    return m.loop_seconds, cpu


def per_step(fmu_dir, name, n, cpu=False, **kw):
    """The master's cost of scenario ``name`` at two stop times, ``n // 4`` and ``n``
    steps [s]: wall time of the step loop, or (``cpu``) the process's CPU time, every
    thread. ``main`` keeps the best of each over the repeats, then divides their
    difference by the steps between them (the best of the differences would keep the
    noisiest repeat: a short run slowed down by the machine's load).

    Parameters
    ----------
    fmu_dir : Path
        The FMUs.
    name : str
        The scenario.
    n : int
        Steps of the longer run (the shorter one has ``n // 4``).
    cpu : bool
        CPU time instead of wall time.
    **kw
        More scenario options.
    """
    k = 1 if cpu else 0
    return np.array([loop_times(fmu_dir, name, n // 4, **kw)[k],
                     loop_times(fmu_dir, name, n, **kw)[k]])


def c_master_process(exe, plan_file):
    """Wall time of the C master's whole process (start, loading, the loop) [s].

    Parameters
    ----------
    exe, plan_file : Path
        The compiled C master and its plan.
    """
    t = time.perf_counter()
    subprocess.run([str(exe), str(plan_file)], check=True, capture_output=True)
    return time.perf_counter() - t


def sweep_per_run(fmu_dir, runs, stop=7.0):
    """Wall time per run of a serial sweep of ``runs`` Fig. 4 runs [s] (one
    ``run_chunk``: the FMUs loaded once, every run reset, set up, stepped and measured).

    Parameters
    ----------
    fmu_dir : Path
        The FMUs.
    runs : int
        Runs.
    stop : float
        Each run's length [s].
    """
    from cosim.apps.sweep import SweepSpec, expand_runs, run_chunk
    spec = SweepSpec("paper-steps", ["noninteracting"],
                     sample={"plant.m": ("uniform", 250.0, 350.0)}, runs=runs, seed=0,
                     scenario_kwargs={"stop": stop})
    chunk = expand_runs(spec)
    t = time.perf_counter()
    rows = run_chunk(chunk, spec, str(fmu_dir))
    wall = time.perf_counter() - t
    assert len(rows) == runs and all(r["status"] == "ok" for r in rows), rows
    return wall / runs


def fixed_cost(fmu_dir, runs=20):
    """Per run: ``fmi2Reset`` of the three FMUs, a sweep run's start values (the plate's
    mass), initialisation [s], from instances that already ran once.

    Parameters
    ----------
    fmu_dir : Path
        The FMUs.
    runs : int
        Resets timed.
    """
    from cosim.run.fmi import FmuInstance
    names = {"ground": "GroundVibration", "plant": "AvisPlant",
             "controller": "NoninteractingController"}
    insts = [FmuInstance(Path(fmu_dir) / f"{f}.fmu", n) for n, f in names.items()]
    try:
        for i in insts:
            i.initialize()
            i.fmu.doStep(0.0, H)
        t = time.perf_counter()
        for k in range(runs):
            for i in insts:
                i.fmu.reset()
                i.start_values = {"m": 250.0 + k} if i.name == "plant" else {}
                i.initialize()
        return (time.perf_counter() - t) / runs
    finally:
        for i in insts:
            i.close()


def _ssp(fmu_dir, folder):
    from cosim.run.ssp import export_ssp
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=H, stop=7.0)
    return export_ssp(spec, Path(folder) / "avis.ssp")


def libcosim_per_step(ssp, n):
    """libcosim's ``simulate_until`` per step, from two stop times [s].

    Parameters
    ----------
    ssp : Path
        The exported system.
    n : int
        Steps of the longer run.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)

    def run(steps):
        ex = CosimExecution.from_ssp_file(str(ssp))
        t = time.perf_counter()
        assert ex.simulate_until(int(round(steps * H * 1e9)))
        return time.perf_counter() - t
    short = run(n // 4)
    return (run(n) - short) / (n - n // 4)


def ecos_per_step(ssp, n):
    """ecos, a Python loop of ``sim.step``, per step, from two stop times [s].

    Parameters
    ----------
    ssp : Path
        The exported system.
    n : int
        Steps of the longer run.
    """
    tbb = Path(sys.prefix) / "lib" / "libtbb.so.12"
    if tbb.exists():
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
    from ecospy import EcosSimulation

    def run(steps):
        with EcosSimulation(ssp_path=str(ssp), step_size=H) as sim:
            sim.init()
            t = time.perf_counter()
            for _ in range(steps):
                sim.step()
            wall = time.perf_counter() - t
            sim.terminate()
        return wall
    short = run(n // 4)
    return (run(n) - short) / (n - n // 4)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fmus", type=Path, default=Path("build/fmus"),
                   help="folder with the four FMUs and gains.json (default build/fmus; "
                        "built if missing)")
    p.add_argument("--steps", type=int, default=400_000,
                   help="macro steps of the longer run of each per-step figure (default "
                        "400000; the shorter has a quarter, past every start cost)")
    p.add_argument("--repeat", type=int, default=3, help="repeats; the best is reported")
    p.add_argument("--runs", type=int, default=8, help="runs of the serial sweep")
    p.add_argument("--before", type=Path, default=None,
                   help="a folder of FMUs built before reset in place: their fixed cost "
                        "per run, for comparison")
    p.add_argument("--no-foreign", action="store_true",
                   help="skip libcosim and ecos")
    a = p.parse_args(argv)
    if not (a.fmus / "AvisPlant.fmu").exists():
        from cosim.apps.fmus import build_fmus
        build_fmus(a.fmus)
    n = a.steps
    tmp = Path(tempfile.mkdtemp(prefix="bench_all_"))
    exe = _c_master_binary(tmp)
    plan, plan28 = tmp / "plan.txt", tmp / "plan28.txt"
    plan.write_text(c_master_plan(a.fmus, n))
    plan28.write_text(c_master_plan(a.fmus, FIG4_STEPS))
    cases = {
        "master": lambda: loop_times(a.fmus, "paper-steps", n)[0] / n,
        "C master": lambda: c_master_per_step(exe, plan),
        "master, ideal steps (by difference)": lambda: per_step(a.fmus, "paper-steps", n),
        "master, vc floor (by difference)": lambda: per_step(a.fmus, "vc", n),
        "CPU, ideal steps (by difference)": lambda: per_step(a.fmus, "paper-steps", n, True),
        "CPU, vc floor (by difference, every thread)": lambda: per_step(a.fmus, "vc", n,
                                                                         True),
        "C master, 28 000 steps, loop": lambda: c_master_per_step(exe, plan28) * FIG4_STEPS,
        "C master, 28 000 steps, process": lambda: c_master_process(exe, plan28),
        "sweep, serial, per 7 s run": lambda: sweep_per_run(a.fmus, a.runs),
        "fixed cost per run (3 FMUs)": lambda: fixed_cost(a.fmus),
    }
    if a.before is not None:
        cases["fixed cost per run, before"] = lambda: fixed_cost(a.before)
    if not a.no_foreign:
        ssp = _ssp(a.fmus, tmp)
        cases["libcosim (C++), per step"] = lambda: libcosim_per_step(ssp, n)
        cases["ecos (Python loop of sim.step), per step"] = lambda: ecos_per_step(ssp, n)
    res = {k: float("inf") for k in cases}
    for _ in range(a.repeat):                 # interleaved, best of each
        for k, f in cases.items():
            res[k] = np.minimum(res[k], f())
    for k, v in res.items():                  # the two stop times' best: the difference
        if np.ndim(v):
            res[k] = float(v[1] - v[0]) / (n - n // 4)
    print(f"three FMUs (ground, plant, noninteracting controller), h = {H:g} s, "
          f"{n} steps, best of {a.repeat}")
    for k, sec in res.items():
        unit = (f"{sec * 1e3:9.2f} ms" if k.startswith(("C master, 28", "sweep", "fixed"))
                else f"{sec * 1e6:9.2f} us/step")
        print(f"  {k:44s} {unit}")
    m, c = res["master"], res["C master"]
    vc, ideal = res["master, vc floor (by difference)"], res["master, ideal steps (by difference)"]
    sw = res["sweep, serial, per 7 s run"]
    print(f"  1. master / C master                          = {m / c:6.3f}   (target <= 2)")
    print(f"  2. VC per step / ideal steps per step         = {vc / ideal:6.3f}   "
          "(target <= 1.5)")
    cpu_ratio = (res["CPU, vc floor (by difference, every thread)"]
                 / res["CPU, ideal steps (by difference)"])
    print(f"     CPU: VC per step / ideal steps per step    = {cpu_ratio:6.3f}"
          "   (the VC floor's blocks are evaluated in a thread, on the other core)")
    print(f"  3. sweep per run / C master's 28 000 steps    = "
          f"{sw / res['C master, 28 000 steps, loop']:6.3f}   (loop alone; target <= 4)")
    print(f"     sweep per run / C master process, 28 000   = "
          f"{sw / res['C master, 28 000 steps, process']:6.3f}   (start included)")
    print(f"  fixed cost per run: {res['fixed cost per run (3 FMUs)'] * 1e3:.2f} ms "
          "(target <= 2 ms)")


if __name__ == "__main__":
    main()
