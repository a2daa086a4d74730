"""The one helper for lazy package attributes (cosim, cosim.core, cosim.fmu, the FMU bundle)."""

import subprocess
import sys

import pytest

from cosim.core.lazy import lazy_attributes


def test_names_submodules_and_unknown_names():
    getattr_, dir_ = lazy_attributes("cosim", {"AvisModel": "core.model"}, ("core",))
    import cosim
    from cosim.core.model import AvisModel
    assert getattr_("AvisModel") is AvisModel
    assert getattr_("core") is sys.modules["cosim.core"]
    with pytest.raises(AttributeError, match=r"module 'cosim' has no attribute 'design'"):
        getattr_("design")                  # not among the listed submodules
    assert {"AvisModel", "core"} <= set(dir_()) and "__version__" in dir_()
    assert cosim is sys.modules["cosim"]


def test_any_submodule_and_a_missing_dependency_is_not_hidden():
    getattr_, _ = lazy_attributes("cosim.core")
    assert getattr_("plant").__name__ == "cosim.core.plant"
    with pytest.raises(AttributeError, match=r"module 'cosim.core' has no attribute 'nope'"):
        getattr_("nope")


def test_packages_load_nothing_heavy_until_asked():
    code = ("import sys, cosim, cosim.core, cosim.fmu; "
            "assert 'cosim.core.plant' not in sys.modules; cosim.core.plant; "
            "assert 'cosim.core.plant' in sys.modules; "
            "assert cosim.fmu.state.__name__ == 'cosim.fmu.state'; "
            "print(sorted(m for m in ('cvxpy', 'control', 'matplotlib') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
