"""No import circle in the core and FMU layers (fmu.build and fmu.gateway imported each other)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cosim"


def _module(path: Path) -> tuple:
    rel = path.relative_to(PACKAGE).with_suffix("").parts
    return rel[:-1] if rel[-1] == "__init__" else rel


def _graph() -> dict:
    """``{module: {modules it imports}}`` over cosim's modules, function bodies too."""
    mods = {_module(p): p for p in PACKAGE.rglob("*.py") if "_fmu_src" not in p.parts}
    graph = {}
    for mod, path in mods.items():
        pkg = mod if path.name == "__init__.py" else mod[:-1]
        out = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[:len(pkg) - node.level + 1]
                elif node.module and node.module.split(".")[0] == "cosim":
                    base = ()
                else:
                    continue
                name = tuple((node.module or "").split(".")) if node.module else ()
                if not node.level:
                    name = name[1:]
                target = base + name
                for alias in node.names:       # from . import x: the submodule x
                    out.add(target + (alias.name,) if target + (alias.name,) in mods
                            else target)
            elif isinstance(node, ast.Import):
                out.update(tuple(a.name.split(".")[1:]) for a in node.names
                           if a.name.split(".")[0] == "cosim")
        graph[mod] = {t for t in out if t in mods and t != mod}
    return graph


def _circles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                comp.append(".".join(w))
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_core_and_fmu_layers_have_no_import_circle():
    graph = _graph()
    assert ("fmu", "gateway") in graph[("fmu", "build")]     # the graph sees imports
    ours = {m: {t for t in deps if t[0] in ("core", "fmu")} for m, deps in graph.items()
            if m[:1] in (("core",), ("fmu",))}
    assert _circles(ours) == []


def test_the_check_sees_a_circle():
    graph = {("a",): {("b",)}, ("b",): {("c",)}, ("c",): {("a",)}, ("d",): {("a",)}}
    assert _circles(graph) == [["a", "b", "c"]]
