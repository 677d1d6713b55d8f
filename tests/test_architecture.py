"""The package's shape, checked mechanically from the source (issue 19, "Mechanically"):

* PyBullet is imported only by ``fingers_marl/world.py`` and the scene builders in
  ``fingers_marl/scenes/``, so a second physics engine could stand in for them (DESIGN.md, "How data
  flows");
* no two of the project's modules import each other, directly or through others, and no two of its
  parts (the subpackages and the top-level modules: ``world``, ``scenes``, ``agents``, ...) do;
* no function or method is longer than 80 lines;
* the spec tables import nothing above them, and the finger law loads without the evaluation
  package or the simulator (what runs on a robot's finger).

Everything is read with ``ast`` (nothing is imported), so a broken module fails its own tests, not
these.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

PACKAGE = "fingers_marl"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE
#: the modules that may talk to PyBullet (DESIGN.md: "PyBullet calls stay inside world and the
#: scene builders")
PYBULLET_OWNERS = ("fingers_marl.world", "fingers_marl.scenes")
MAX_FUNCTION_LINES = 80


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, tuple[Path, ast.Module]]:
    return {_module_name(path): (path, ast.parse(path.read_text(), filename=str(path)))
            for path in sorted(ROOT.rglob("*.py"))}


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(node: ast.AST, *, type_checking: bool = True) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement under ``node``, a function's own included; without
    ``type_checking``, not those under ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.Import | ast.ImportFrom):
            yield child
        elif not type_checking and isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.orelse:
                yield from _imports(ast.Module(body=[stmt], type_ignores=[]), type_checking=False)
        else:
            yield from _imports(child, type_checking=type_checking)


def _imported_names(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The absolute module names one import statement names (``from a import b``: ``a`` and, if it
    is a module, ``a.b``)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        package = module.split(".")
        is_package = MODULES.get(module, (Path(),))[0].name == "__init__.py"
        base = package if is_package else package[:-1]
        base = base[:len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    submodules = [f"{source}.{alias.name}" for alias in node.names]
    return [source] + [name for name in submodules if name in MODULES]


def import_graph() -> dict[str, set[str]]:
    """The project's module import graph: module -> the project's modules its imports load.

    Importing ``a.b.c`` runs the ``__init__`` of ``a.b`` too, so that is an edge as well, except for
    the importer's own packages (they are initialised before the importer runs) and the top-level
    package (``fingers_marl/__init__.py`` imports nothing at import time: ``parallel_env`` loads
    the env when called).

    Left out: imports under ``if TYPE_CHECKING:``, which never run and only name types for a
    checker. Kept: imports inside a function. They run later, so they cannot break an import, but
    they are dependencies all the same, and moving an import into a function is the usual way to
    hide a cycle rather than remove it (agents.inference and agents.predictors).
    """
    graph: dict[str, set[str]] = {}
    for module, (_, tree) in MODULES.items():
        own = {".".join(module.split(".")[:i]) for i in range(1, module.count(".") + 2)}
        edges: set[str] = set()
        for node in _imports(tree, type_checking=False):
            for name in _imported_names(module, node):
                parts = name.split(".")
                for i in range(2, len(parts) + 1):
                    target = ".".join(parts[:i])
                    if target in MODULES and target not in own:
                        edges.add(target)
        graph[module] = edges
    return graph


def strongly_connected_components(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative); components of more than one module, or a module importing
    itself, are import cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                components.append(sorted(component))
    return components


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    return [c for c in strongly_connected_components(graph) if len(c) > 1 or c[0] in graph[c[0]]]


def test_the_cycle_finder_finds_a_cycle_through_a_third_module() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert sorted(_cycles(graph)) == [["a", "b", "c"], ["e"]]


def test_only_the_world_and_the_scene_builders_import_pybullet() -> None:
    """Any import counts, a function's own included: each is a PyBullet call outside the world."""
    offenders = {}
    for module, (path, tree) in MODULES.items():
        if module.startswith(PYBULLET_OWNERS):
            continue
        lines = [node.lineno for node in _imports(tree)
                 for name in _imported_names(module, node) if name.split(".")[0].startswith("pybullet")]
        if lines:
            offenders[str(path.relative_to(ROOT.parent))] = lines
    assert not offenders, f"pybullet imported outside {PYBULLET_OWNERS} (file: lines): {offenders}"


def _part(module: str) -> str:
    """The part of the project a module belongs to: its subpackage, or itself at the top level."""
    return ".".join(module.split(".")[:2])


def test_no_import_cycle_between_the_projects_modules() -> None:
    cycles = _cycles(import_graph())
    assert not cycles, f"import cycles (strongly connected modules): {cycles}"


def test_no_import_cycle_between_the_projects_parts() -> None:
    """The layers of DESIGN.md ("one direction, no back and forth"): world under scenes' builders,
    sensors and scenes under the env, the env under evaluation and the bridge; a cycle of whole
    parts (world.py importing scenes' specs while scenes' builders import the world) ties their
    modules together even where no two modules form a cycle."""
    parts: dict[str, set[str]] = {}
    for module, targets in import_graph().items():
        parts.setdefault(_part(module), set()).update(_part(t) for t in targets if _part(t) != _part(module))
    cycles = _cycles(parts)
    assert not cycles, f"import cycles between the project's parts: {cycles}"


Function = ast.FunctionDef | ast.AsyncFunctionDef


def _functions(tree: ast.AST, prefix: str = "") -> Iterator[tuple[str, Function]]:
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield prefix + node.name, node
            yield from _functions(node, f"{prefix}{node.name}.")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, f"{prefix}{node.name}.")
        else:
            yield from _functions(node, prefix)


def test_no_function_is_longer_than_80_lines() -> None:
    """From its ``def`` line to its last line, docstring and comments included."""
    long = {f"{path.relative_to(ROOT.parent)}::{name}": node.end_lineno - node.lineno + 1
            for module, (path, tree) in MODULES.items() for name, node in _functions(tree)
            if node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES}
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


#: what the spec tables may import of the project: they are the bottom floor
SPEC_MAY_IMPORT = ("fingers_marl.errors", "fingers_marl.constants", "fingers_marl.spec")


def test_the_specs_import_nothing_above_them() -> None:
    graph = import_graph()
    above = {module: sorted(t for t in targets if not t.startswith(SPEC_MAY_IMPORT))
             for module, targets in graph.items() if module.startswith("fingers_marl.spec")}
    assert not any(above.values()), above


def test_the_finger_law_loads_without_the_evaluation_or_the_simulator() -> None:
    """What runs on a robot's finger: no h5py, no tqdm, no PyBullet, no evaluation package."""
    code = ("import sys, fingers_marl.agents.slip_control; print(sorted(m for m in ('h5py', 'tqdm', "
            "'pybullet', 'fingers_marl.evaluation', 'fingers_marl.world') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
