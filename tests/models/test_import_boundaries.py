"""Import boundaries: the models import no simulator, and the package's layers import downwards only.

The import graph is read from the source with ``ast`` (nothing is imported): every
``import aloha_gpa.x.y`` and ``from aloha_gpa.x import y`` anywhere in a module (function-level
imports too) is an edge to the module file it names, where ``y`` counts as the submodule
``aloha_gpa.x.y`` when that file exists. Imports under ``if TYPE_CHECKING:`` are not edges (they
never run). A package's ``__init__`` importing its own submodules is an ordinary edge; the implicit
import of a module's parent packages is not (every module would then depend on the root).
"""

import ast
import itertools
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import aloha_gpa

PACKAGE = "aloha_gpa"
SOURCE = Path(aloha_gpa.__file__).resolve().parent


def test_importing_the_models_imports_no_simulator_and_no_data_pipeline():
    script = textwrap.dedent(
        """
        import sys
        import aloha_gpa.models

        def offends(name):
            root = name.partition(".")[0]
            return (
                root in ("mujoco", "dm_control")
                or name.startswith("aloha_gpa.envs.aloha")
                or name == "aloha_gpa.data"
                or name.startswith("aloha_gpa.data.")
            )

        print("\\n".join(sorted(name for name in sys.modules if offends(name))))
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    offenders = result.stdout.split()
    assert offenders == [], f"`import aloha_gpa.models` imported: {', '.join(offenders)}"


def module_files(root: Path | None = None, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (packages by their __init__)."""
    root = SOURCE if root is None else root
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


def is_type_checking(test: ast.expr) -> bool:
    """``TYPE_CHECKING`` or ``typing.TYPE_CHECKING``."""
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def import_nodes(tree: ast.AST):
    """Every Import / ImportFrom node that can run (not under ``if TYPE_CHECKING:``), with its line."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
            continue
        if isinstance(node, ast.If) and is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def absolute_base(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a ``from ... import`` names (relative imports resolved)."""
    if node.level == 0:
        return node.module or ""
    parts = module.split(".")
    package = parts if is_package else parts[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def imported_modules(node, module: str, is_package: bool, modules: dict[str, Path]) -> list[str]:
    """The package's module files an import statement names."""
    targets = []
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = absolute_base(node, module, is_package)
        names = [
            f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names
        ]
    for name in names:
        if name != PACKAGE and not name.startswith(PACKAGE + "."):
            continue
        while name not in modules:  # `import aloha_gpa.x.attr`-like names: the deepest module file
            name = name.rpartition(".")[0]
        targets.append(name)
    return targets


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module: first line importing it}."""
    modules = module_files()
    graph = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        edges = {}
        for node in import_nodes(tree):
            for target in imported_modules(node, module, is_package, modules):
                if target != module:
                    edges[target] = min(edges.get(target, node.lineno), node.lineno)
        graph[module] = edges
    return graph


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle (as a closed path) through each strongly connected component that has one."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []

    def connect(node):  # Tarjan's algorithm; the graph is a few dozen modules deep at most
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph[node]:
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(set(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return sorted(cycle_in(graph, component) for component in components)


def cycle_in(graph: dict[str, dict[str, int]], component: set[str]) -> list[str]:
    """A closed path inside a strongly connected component, from its first module by name."""
    start = min(component)
    parents, frontier = {start: None}, [start]
    while frontier:  # breadth-first: the shortest way back to start
        following = []
        for node in frontier:
            for target in sorted(graph[node]):
                if target == start:
                    path = [node]
                    while parents[path[-1]] is not None:
                        path.append(parents[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if target in component and target not in parents:
                    parents[target] = node
                    following.append(target)
        frontier = following
    raise AssertionError(f"no cycle in {sorted(component)}")


def describe(graph, cycle: list[str]) -> str:
    steps = [f"{a} (line {graph[a][b]})" for a, b in itertools.pairwise(cycle)]
    return " -> ".join([*steps, cycle[-1]])


def test_the_graph_helpers_find_cycles_and_submodules(tmp_path):
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {"e": 5}, "e": {}}
    assert find_cycles(graph) == [["a", "b", "c", "a"]]
    assert find_cycles({**graph, "e": {"d": 6}}) == [["a", "b", "c", "a"], ["d", "e", "d"]]
    assert describe(graph, ["a", "b", "c", "a"]) == "a (line 1) -> b (line 2) -> c (line 3) -> a"
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("from pkg import sub\n")
    (package / "sub" / "__init__.py").write_text("from pkg.sub.leaf import x\n")
    (package / "sub" / "leaf.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg\n"
        "def f():\n    from .. import sub\n    import pkg.sub.leaf.x\n"
    )
    modules = module_files(tmp_path / "pkg", "pkg")
    assert set(modules) == {"pkg", "pkg.sub", "pkg.sub.leaf"}
    tree = ast.parse(modules["pkg.sub.leaf"].read_text())
    nodes = list(import_nodes(tree))
    assert len(nodes) == 3  # the TYPE_CHECKING import is left out
    from_parent = next(n for n in nodes if isinstance(n, ast.ImportFrom) and n.level == 2)
    assert absolute_base(from_parent, "pkg.sub.leaf", False) == "pkg"


def test_the_package_import_graph_has_no_cycle():
    graph = import_graph()
    assert {"aloha_gpa", "aloha_gpa.models.chunk.act", "aloha_gpa.envs.aloha.physics"} <= set(graph)
    assert (
        "aloha_gpa.data.chunk.schema" in graph["aloha_gpa.data.chunk.episode"]
    )  # `from aloha_gpa.data.chunk import schema`
    assert (
        "aloha_gpa.data.chunk.dataset" in graph["aloha_gpa.data"]
    )  # a package's __init__ and its submodules
    cycles = find_cycles(graph)
    assert cycles == [], "import cycles:\n" + "\n".join(describe(graph, cycle) for cycle in cycles)


LAYERS = {
    "envs": ("data", "models", "training", "evaluation", "cli"),
    "data": ("models", "training", "evaluation", "cli"),
    "models": ("data", "envs.aloha", "training", "evaluation", "cli"),
    "training": ("cli",),
    "evaluation": ("cli",),
}
"""Subpackage -> the subpackages none of its modules may import from."""


def within(module: str, package: str) -> bool:
    name = f"{PACKAGE}.{package}"
    return module == name or module.startswith(name + ".")


@pytest.mark.parametrize("layer", list(LAYERS))
def test_layers_import_downwards_only(layer):
    graph = import_graph()
    members = [module for module in graph if within(module, layer)]
    assert members, f"no modules in {PACKAGE}.{layer}"
    violations = [
        f"{module} imports {target} (line {line})"
        for module in members
        for target, line in sorted(graph[module].items())
        if any(within(target, forbidden) for forbidden in LAYERS[layer])
    ]
    assert violations == [], f"{PACKAGE}.{layer} must not import from {LAYERS[layer]}:\n" + "\n".join(
        violations
    )


FAMILY_ROOMS = {"chunk": ("keyframe", "envs.panda"), "keyframe": ("chunk", "envs.aloha")}
"""Family -> what its rooms (``<layer>.<family>``) must not import: the other family's rooms and suite."""


def family_of_module(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[2] in FAMILY_ROOMS else None


@pytest.mark.parametrize("family", list(FAMILY_ROOMS))
def test_a_familys_rooms_import_nothing_of_the_other_family(family):
    graph = import_graph()
    members = [module for module in graph if family_of_module(module) == family]
    layers = {module.split(".")[1] for module in members}
    assert {"data", "models", "training", "evaluation"} <= layers, f"{family} rooms found only in {layers}"
    other, suite = FAMILY_ROOMS[family]
    violations = [
        f"{module} imports {target} (line {line})"
        for module in members
        for target, line in sorted(graph[module].items())
        if family_of_module(target) == other or within(target, suite)
    ]
    message = f"the {family} rooms must not import the {other} family:\n"
    assert violations == [], message + "\n".join(violations)
