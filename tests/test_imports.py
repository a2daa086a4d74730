"""The package's top level is lazy: running a co-simulation does not load the LMI stack."""

import subprocess
import sys

import pytest

import cosim


@pytest.mark.parametrize("module", ["cosim.run.master", "cosim.apps.sweep", "cosim.apps.bench",
                                    "cosim.run.scenarios", "cosim.run.ssp"])
def test_runtime_modules_do_not_import_the_design_stack(module):
    code = (f"import sys, {module}; "
            "print(sorted(m for m in ('cvxpy', 'control', 'slycot', 'clarabel', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_top_level_names_resolve_and_unknown_ones_fail():
    for name in cosim.__all__:
        assert getattr(cosim, name) is not None
    assert cosim.AvisModel.__module__ == "cosim.core.model"
    with pytest.raises(AttributeError, match=r"module 'cosim' has no attribute 'nope'"):
        cosim.nope  # noqa: B018
    assert "design_all" in dir(cosim)


HEAVY = ("cvxpy", "control", "slycot", "clarabel", "scipy.signal", "matplotlib")


def _loaded_by(argv, cwd) -> tuple[int, list[str], str]:
    """Run the command line in a fresh process; return its exit code and the heavy
    modules loaded by its end."""
    code = ("import sys\nfrom cosim.cli import main\ncode = main(sys.argv[1:])\n"
            f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
            "sys.exit(code)")
    r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                       timeout=600, cwd=cwd)
    [line] = [ln for ln in r.stdout.splitlines() if ln.startswith("HEAVY ")]
    return r.returncode, eval(line[6:]), r.stderr


@pytest.mark.integration
@pytest.mark.parametrize("path, allowed", [
    ("simulate", ()), ("simulate --plot", ("matplotlib",)), ("sweep --no-plot", ()),
    ("sweep", ("matplotlib",)), ("bench --print-interface", ()), ("bench misfit", ()),
    ("simulate usage error", ()),
])
def test_each_command_path_loads_only_what_it_uses(fmu_dir, tmp_path, path, allowed):
    """simulate, sweep and bench load no LMI stack, python-control, scipy.signal or
    matplotlib, unless a plot is asked for (sweep draws its spread figure by default,
    after the runs; --no-plot skips it)."""
    f = ["--fmus", str(fmu_dir)]
    argv = {
        "simulate": ["simulate", "paper-steps", "--stop", "0.01", *f, "--out", "r.csv"],
        "simulate --plot": ["simulate", "paper-steps", "--stop", "0.01", *f, "--out", "r.csv",
                            "--plot", "r.png"],
        "sweep --no-plot": ["sweep", "--vary", "plant.m=288", "--stop", "1.01", "--scheduler",
                            "serial", "--no-plot", *f, "--out", "s"],
        "sweep": ["sweep", "--vary", "plant.m=288", "--stop", "1.01", "--scheduler", "serial",
                  *f, "--out", "s"],
        "bench --print-interface": ["bench", "--print-interface"],
        "bench misfit": ["bench", str(fmu_dir / "AvisPlant.fmu"), *f, "--out", "b"],
        "simulate usage error": ["simulate", "paper-steps", "--controller", "bogus", *f],
    }[path]
    code, heavy, err = _loaded_by(argv, tmp_path)
    assert code == (2 if path in ("bench misfit", "simulate usage error") else 0), err
    assert set(heavy) <= set(allowed), heavy
    if path in ("simulate --plot", "sweep"):
        assert heavy == ["matplotlib"]         # the check sees matplotlib when it is there


@pytest.mark.integration
def test_importtime_of_simulate_shows_no_heavy_module(fmu_dir, tmp_path):
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "cosim", "simulate",
                        "paper-steps", "--stop", "0.01", "--fmus", str(fmu_dir), "--out",
                        str(tmp_path / "r.csv")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    modules = {ln.split("|")[-1].strip() for ln in r.stderr.splitlines()
               if ln.startswith("import time:")}
    assert "cosim.run.master" in modules          # the listing is the real one
    top = {m.split(".")[0] for m in modules}
    assert not top & {"cvxpy", "control", "slycot", "clarabel", "matplotlib"}, top
    assert "scipy.signal" not in modules
