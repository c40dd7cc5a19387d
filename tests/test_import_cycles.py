"""The modules of hompc import each other without cycles.

Every ``import`` and ``from ... import`` statement of every module counts, at
module level or inside a function (a lazy import still ties two modules
together for a reader). An edge goes from the importing module to:

* ``import hompc.a.b``: ``hompc.a.b``;
* ``from hompc.a import name``: ``hompc.a.name`` if that is a module, else
  ``hompc.a`` (for a package, its ``__init__``).

Importing a module also runs its parents' ``__init__`` files; that is not an
edge here, or every package whose ``__init__`` imports its own submodules
would be a cycle. The rule that follows: a submodule imports what it needs
from the module that defines it, not from its package's ``__init__``
(``from hompc.hqp import solve_hierarchical``, not ``from hompc import
solve_hierarchical``, inside a module that ``hompc/__init__.py`` imports).

Names built at run time (``importlib.import_module(f"hompc.backends.{name}")``
in the registries of backends, scenarios and figures) are not imports a reader
follows, and are not edges.
"""

import ast
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent / "hompc"


def module_files(package_dir: Path = PACKAGE_DIR) -> dict[str, Path]:
    """``{"hompc.x.y": path}`` for every ``.py`` file of the package (``__init__`` names its package)."""
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _resolve_from(node: ast.ImportFrom, module: str, is_package: bool) -> str | None:
    """The absolute module a ``from X import ...`` reads from (relative imports included)."""
    if node.level == 0:
        return node.module
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _target(name: str, modules: dict) -> str | None:
    """``name`` itself if it is a hompc module, else its longest prefix that is one (None outside hompc)."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def import_graph(package_dir: Path = PACKAGE_DIR) -> dict[str, dict[str, int]]:
    """``{importer: {imported: line of the first such import}}`` over the modules of the package."""
    modules = module_files(package_dir)
    graph: dict[str, dict[str, int]] = {}
    for module, path in modules.items():
        edges: dict[str, int] = {}
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [_target(alias.name, modules) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                source = _resolve_from(node, module, is_package)
                if source is None or _target(source, modules) is None:
                    continue
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.append(sub if sub in modules else _target(source, modules))
            for target in targets:
                if target is not None and target != module:
                    edges.setdefault(target, node.lineno)
        graph[module] = edges
    return graph


def _strongly_connected(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Tarjan's components with more than one module (the graph is small: recursion is fine)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def _cycle_in(component: list[str], graph: dict[str, dict[str, int]]) -> list[str]:
    """A shortest cycle through the component's first module, staying inside the component (BFS)."""
    start, inside = component[0], set(component)
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w in inside and w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle found in the component {component}")


def describe(cycle: list[str], graph: dict[str, dict[str, int]], files: dict[str, Path]) -> str:
    """``a -> b -> a`` and, for each edge, the file and line of the import."""
    root = PACKAGE_DIR.parent
    steps = [f"    {a} -> {b}  ({files[a].relative_to(root)}:{graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
    return " -> ".join(cycle) + "\n" + "\n".join(steps)


def test_the_graph_follows_the_rules_above(tmp_path):
    """On a small package: lazy and relative imports count, ``from package import name`` resolves."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from pkg.core import thing\n")
    (pkg / "core.py").write_text("import os\nthing = 1\n")
    (pkg / "user.py").write_text("from pkg import thing, sub\n\ndef f():\n    import pkg.sub.leaf\n")
    (pkg / "sub" / "__init__.py").write_text("from .leaf import g\n")
    (pkg / "sub" / "leaf.py").write_text("from .. import core\nfrom . import g\n")
    graph = import_graph(pkg)
    assert graph == {
        "pkg": {"pkg.core": 1},
        "pkg.core": {},
        "pkg.user": {"pkg": 1, "pkg.sub": 1, "pkg.sub.leaf": 4},
        "pkg.sub": {"pkg.sub.leaf": 1},
        "pkg.sub.leaf": {"pkg.core": 1, "pkg.sub": 2},
    }
    (cycle,) = [_cycle_in(c, graph) for c in _strongly_connected(graph)]
    assert cycle == ["pkg.sub", "pkg.sub.leaf", "pkg.sub"]


def test_no_import_cycles_between_hompc_modules():
    graph = import_graph()
    files = module_files()
    components = _strongly_connected(graph)
    message = "\n".join(
        describe(_cycle_in(c, graph), graph, files) + f"\n    (modules tied together: {', '.join(c)})"
        for c in components
    )
    assert not components, f"{len(components)} group(s) of hompc modules import each other in a cycle:\n{message}"
