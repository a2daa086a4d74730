"""The package's layers: every import runs downward (core < design < fmu < run < apps < cli)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cosim"
RANK = {"core": 0, "design": 1, "fmu": 2, "run": 3, "apps": 4, "cli": 5, "__main__": 5}


def _layer(parts: tuple[str, ...]) -> str | None:
    """The layer of a module path inside cosim, e.g. ('run', 'master') -> 'run'."""
    return parts[0] if parts and parts[0] in RANK else None


def _imports(path: Path):
    """``(line, target parts)`` of every cosim import in a file, function bodies too."""
    rel = path.relative_to(PACKAGE).with_suffix("").parts
    here = rel[:-1]
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1] if node.level > 1 else here
                mod = tuple(node.module.split(".")) if node.module else ()
                targets = [base + mod] if node.module else [base + (a.name,) for a in
                                                           node.names]
            elif node.module and node.module.split(".")[0] == "cosim":
                targets = [tuple(node.module.split(".")[1:])]
            else:
                continue
            for t in targets:
                yield node.lineno, t
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "cosim":
                    yield node.lineno, tuple(a.name.split(".")[1:])


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("").parts
        if rel[0] in ("_fmu_src",) or rel == ("__init__",):
            continue       # the package's lazy top-level names may point anywhere
        yield path, rel


def test_every_module_is_in_a_layer():
    loose = [str(rel) for _, rel in _modules() if _layer(rel) is None]
    assert loose == [], f"modules outside the layers: {loose}"


@pytest.mark.parametrize("path, rel", list(_modules()), ids=lambda x: "/".join(x)
                         if isinstance(x, tuple) else "")
def test_imports_run_downward(path, rel):
    own = RANK[_layer(rel)]
    upward = [(line, ".".join(t)) for line, t in _imports(path)
              if _layer(t) is not None and RANK[_layer(t)] > own]
    assert upward == [], f"{path.relative_to(PACKAGE.parent)} imports upward: {upward}"


def test_the_check_sees_an_upward_import(tmp_path):
    """The test itself: a core module that imports the master is caught."""
    bad = PACKAGE / "core" / "_upward_probe.py"
    bad.write_text("def f():\n    from ..run.master import Master\n    return Master\n")
    try:
        rel = bad.relative_to(PACKAGE).with_suffix("").parts
        found = [t for _, t in _imports(bad)]
        assert ("run", "master") in found and RANK[_layer(rel)] < RANK["run"]
    finally:
        bad.unlink()


def _module_graph():
    """Module -> the cosim modules it imports (function bodies too), by dotted name."""
    names = {".".join(rel) for _, rel in _modules()}
    graph = {}
    for path, rel in _modules():
        deps = set()
        for _, t in _imports(path):
            for k in range(len(t), 0, -1):       # `from .x import name`: the module x
                if ".".join(t[:k]) in names:
                    deps.add(".".join(t[:k]))
                    break
        graph[".".join(rel)] = deps - {".".join(rel)}
    return graph


def _cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    graph = _module_graph()
    assert "fmu.gateway" in graph["fmu.build"]          # the graph sees the imports
    assert _cycles(graph) == []


def test_the_circle_check_sees_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


ROOT = PACKAGE.parent
# rooms a maintainer can read whole: Python files, the FMU shells, the C units
SIZE_LIMITS = [("cosim/**/*.py", 400), ("tests/**/*.py", 400), ("benchmarks/**/*.py", 400),
               ("build_fmus.py", 400), ("fmu_src/*.py", 120), ("fmu_src/gateway/*.c", 800)]


def _oversized(root: Path, limits) -> list[str]:
    out = []
    for pattern, limit in limits:
        for path in sorted(root.glob(pattern)):
            if ".venv" in path.parts or "_fmu_src" in path.parts:
                continue
            n = len(path.read_text(errors="replace").splitlines())
            if n > limit:
                out.append(f"{path.relative_to(root)}: {n} lines > {limit}")
    return out


def test_no_file_passes_its_size_limit():
    assert _oversized(ROOT, SIZE_LIMITS) == []


def test_the_size_check_sees_a_long_file(tmp_path):
    (tmp_path / "fmu_src").mkdir()
    (tmp_path / "fmu_src" / "shell.py").write_text("x = 1\n" * 121)
    (tmp_path / "fmu_src" / "ok.py").write_text("x = 1\n" * 120)
    assert _oversized(tmp_path, [("fmu_src/*.py", 120)]) == ["fmu_src/shell.py: 121 lines > 120"]
