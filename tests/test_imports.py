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
