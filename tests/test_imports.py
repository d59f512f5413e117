"""
The package's modules import each other without a circle.

Every import at a module's top level counts, those under ``if TYPE_CHECKING:`` too (a type-only circle still ties
two modules together); imports inside functions are the package's way of loading a heavy or optional module late
and are not counted. ``from sb3_tedqn.x import y`` is an edge to ``sb3_tedqn.x.y`` where that is a module of its
own, else to ``sb3_tedqn.x``.
"""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_tedqn"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def top_level_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    found: list[ast.Import | ast.ImportFrom] = []
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        elif isinstance(node, ast.If | ast.Try):  # `if TYPE_CHECKING:` and `try: import x / except ImportError`
            for child in ast.walk(node):
                if isinstance(child, ast.Import | ast.ImportFrom):
                    found.append(child)
    return found


def import_graph(modules: dict[str, str]) -> dict[str, set[str]]:
    """{module: the package's modules it imports at its top level}, from {module name: source}."""
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, source in modules.items():
        for node in top_level_imports(ast.parse(source)):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                assert node.level == 0, f"{name}: a relative import; the package imports by absolute names"
                base = node.module or ""
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle of the graph as a list of modules (the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (circle := visit(nxt)):
                return circle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (circle := visit(start)):
            return circle
    return None


def package_modules() -> dict[str, str]:
    return {module_name(path): path.read_text() for path in sorted(PACKAGE.rglob("*.py"))}


def test_the_package_has_no_import_circle():
    modules = package_modules()
    graph = import_graph(modules)
    assert len(graph) > 30 and graph["sb3_tedqn.tedqn"], "the package's modules were not found"
    assert "sb3_tedqn.buffer_choice" in graph["sb3_tedqn.tedqn"]
    assert find_circle(graph) is None, " -> ".join(find_circle(graph) or [])


def test_a_type_only_import_back_is_found():
    """Control: the circle this test was written for (a module that imports the algorithm under TYPE_CHECKING
    while the algorithm imports it) is reported."""
    modules = {
        "pkg": "",
        "pkg.algo": "from pkg.choice import choose\n",
        "pkg.choice": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.algo import Algo\n",
    }
    assert find_circle(import_graph(modules)) == ["pkg.algo", "pkg.choice", "pkg.algo"]
    modules["pkg.choice"] = "def choose():\n    from pkg.algo import Algo\n"  # inside a function: not counted
    assert find_circle(import_graph(modules)) is None


def test_the_algorithm_module_and_the_performance_page_keep_room():
    """tedqn.py holds the algorithm (new machinery goes in a module of its own): under 400 lines with room to
    spare; docs/performance.md keeps its conclusions (the detail lives in benchmarks/results/): under 10,000
    characters."""
    root = Path(__file__).resolve().parents[1]
    lines = len((root / "sb3_tedqn" / "tedqn.py").read_text().splitlines())
    assert lines <= 370, f"sb3_tedqn/tedqn.py has {lines} lines: move what is not the algorithm into a module"
    characters = len((root / "docs" / "performance.md").read_text())
    assert characters < 10_000, f"docs/performance.md has {characters} characters: move the detail out"
