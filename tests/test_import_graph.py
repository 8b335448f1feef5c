"""The package has no import cycle, counting imports inside functions too (read from the source's AST).

A cycle that only works because one side imports inside a function is still a cycle: the two modules cannot
be understood, tested or moved apart. Imports of the package root ``rsd`` (which imports ``rsd._core`` and
exposes the lazy ``rsd.train`` / ``rsd.load``) count as edges into ``rsd`` itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "rsd"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    # The compiled core (described by its stub) imports nothing of the package: a leaf.
    leaves = {module_name(p) for p in PACKAGE.rglob("*.pyi")}
    graph: dict[str, set[str]] = {m: set() for m in [*modules, *leaves]}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" for a in node.names] + [base]
            else:
                continue
            for target in targets:
                while target and target not in graph:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
                    break
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path [a, b, …, a], or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "rsd.training.trainer" in graph and "rsd.agent" in graph["rsd.training.trainer"]  # the graph was read
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle or [])


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """``graph`` with every subpackage (``rsd.training``, ``rsd.evaluation``, …) as one node; the package root's
    own modules (``rsd.config``, ``rsd.agent``, …) stay nodes of their own."""
    packages = {p.parent.relative_to(PACKAGE.parent).as_posix().replace("/", ".")
                for p in PACKAGE.rglob("__init__.py") if p.parent != PACKAGE}
    top = {m.split(".")[0] + "." + m.split(".")[1] for m in packages}

    def node(module: str) -> str:
        parts = module.split(".")
        prefix = ".".join(parts[:2])
        return prefix if prefix in top else module

    out: dict[str, set[str]] = {}
    for source, targets in graph.items():
        out.setdefault(node(source), set()).update(node(t) for t in targets if node(t) != node(source))
    for targets in list(out.values()):
        for t in targets:
            out.setdefault(t, set())
    return out


def test_no_subpackage_imports_a_subpackage_that_imports_it():
    """Read at the level of the folders that show the design: training uses evaluation and the envs' collector,
    evaluation uses the collector, never training; and so for every pair, through any chain."""
    graph = package_graph(import_graph())
    assert {"rsd.training", "rsd.evaluation", "rsd.envs"} <= graph["rsd.training"] | {"rsd.training"}
    assert "rsd.envs" in graph["rsd.evaluation"]
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle or [])


def test_the_cycle_finder_finds_a_function_level_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
