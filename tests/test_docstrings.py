"""Every public function and class documents each of its parameters (numpydoc), the way
python-control's docstring test does: a ``Parameters`` section (or ``Attributes``, for
a data class) naming every parameter of the signature."""

import importlib
import inspect
import pkgutil

import pytest

LAYERS = ("core", "design", "fmu", "run", "apps")


def _public():
    mods = [importlib.import_module("cosim.cli")]
    for layer in LAYERS:
        pkg = importlib.import_module(f"cosim.{layer}")
        mods += [importlib.import_module(f"cosim.{layer}.{m.name}")
                 for m in pkgutil.iter_modules(pkg.__path__)]
    for mod in mods:
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and \
                    getattr(obj, "__module__", "") == mod.__name__:
                yield f"{mod.__name__}.{name}", obj


def _parameters(obj) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [n for n, p in sig.parameters.items() if n not in ("self", "cls")
            and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _documented(doc: str) -> set[str]:
    """Names listed in the Parameters, Other Parameters or Attributes sections."""
    names, inside = set(), False
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        underlined = i + 1 < len(lines) and lines[i + 1].strip() and \
            set(lines[i + 1].strip()) == {"-"}
        if underlined and not line.startswith(" "):
            inside = line.strip() in ("Parameters", "Other Parameters", "Attributes")
            continue
        if inside and line and not line.startswith(" ") and set(line.strip()) != {"-"}:
            spec = line.split(" : ")[0]
            names |= {n.strip().strip("*") for n in spec.split(",")}
    return names


PUBLIC = sorted(_public())


def test_the_public_api_is_found():
    assert len(PUBLIC) > 100


@pytest.mark.parametrize("name, obj", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_parameters_are_documented(name, obj):
    doc = inspect.getdoc(obj)
    assert doc, f"{name} has no docstring"
    missing = [p for p in _parameters(obj) if p not in _documented(doc)]
    assert not missing, f"{name}: parameters {missing} are not in its Parameters section"


def test_the_check_reads_numpydoc():
    doc = ("Summary.\n\nParameters\n----------\na, b : float\n    Things.\nc : int\n\n"
           "Returns\n-------\nx : float\n    Not a parameter.\n")
    assert _documented(doc) == {"a", "b", "c"}
