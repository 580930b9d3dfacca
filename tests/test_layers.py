"""spgjax's modules import one way: no circle in the import graph, counting imports inside functions, and the
registry's "module:function" names as imports of every module that imports by name (importlib.import_module:
spgjax.build). Read from the source with ast; no JAX."""

import ast
import os
import re

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "spgjax")
TARGET = re.compile(r"(spgjax(?:\.\w+)+):\w+")


def modules() -> dict[str, str]:
    found = {}
    for folder, _, files in os.walk(ROOT):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                module = os.path.relpath(path, os.path.dirname(ROOT))[:-3].replace(os.sep, ".")
                found[module.removesuffix(".__init__")] = path
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the spgjax modules it imports (a package's __init__ only where the package itself is named)."""
    mods = modules()

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph, loaders, targets = {}, set(), set()
    for module, path in mods.items():
        package = module if path.endswith("__init__.py") else module.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(open(path).read())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package
                    for _ in range(node.level - 1):
                        parent = parent.rpartition(".")[0]
                    base = f"{parent}.{base}" if base else parent
                # "from spgjax import ops" names the module spgjax.ops; "from spgjax.x import f" names spgjax.x.
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            elif isinstance(node, ast.Attribute) and node.attr == "import_module":
                loaders.add(module)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and TARGET.fullmatch(node.value):
                targets.add(TARGET.fullmatch(node.value).group(1))  # data where it is written
            deps.update(m for m in map(known, names) if m and m != module)
        graph[module] = deps
    # A module that imports by name (the registry's "module:function" entries) imports every such target.
    for module in loaders:
        graph[module] |= {m for m in map(known, targets) if m and m != module}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_every_kind_of_import():
    graph = import_graph()
    assert "spgjax.config" in graph["spgjax.cli"]  # module level
    assert "spgjax.checkpoint" in graph["spgjax.runner"]  # inside a function
    assert "spgjax.agents.ppo" in graph["spgjax.build"]  # a registry's "module:function" name, imported by build
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle():
    graph = import_graph()
    found = circles(graph)
    described = ["; ".join(f"{m} -> {', '.join(sorted(d for d in graph[m] if d in c))}" for m in c) for c in found]
    assert not found, "import circles:\n" + "\n".join(described)
