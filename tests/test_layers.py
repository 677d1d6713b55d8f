"""The package's layers: no import circle, the specs at the bottom, PyBullet behind the world.

Read from the source (imports inside functions included), so a new edge fails here before it
becomes a circle someone has to untangle.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "fingers_marl"
#: the modules that may import the simulator: the world and the scene builders (DESIGN: a second
#: physics engine would be another world)
PYBULLET_OWNERS = ("fingers_marl.world", "fingers_marl.scenes.")
#: what the spec tables may import of the project
SPEC_MAY_IMPORT = ("fingers_marl.errors", "fingers_marl.constants", "fingers_marl.spec")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Module -> every module it imports (the package's own and third-party), anywhere in its file."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                found |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names}
        out[_module_name(path)] = found
    return out


IMPORTS = _imports()


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (node -> nodes it imports), or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                return path + [target]
            if target not in state and (found := visit(target, path + [target])):
                return found
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node, [node])):
            return found
    return None


def test_no_module_imports_itself_through_others() -> None:
    graph = {m: {t for t in targets if t in IMPORTS and t != m} for m, targets in IMPORTS.items()}
    assert _circle(graph) is None, " -> ".join(_circle(graph))


def test_no_package_imports_itself_through_others() -> None:
    """Between the package's parts (``fingers_marl.scenes``, ``fingers_marl.world``, ...): the root
    ``fingers_marl`` makes the envs on demand and is left out."""
    def part(module: str) -> str:
        return ".".join(module.split(".")[:2])

    graph: dict[str, set[str]] = {}
    for module, targets in IMPORTS.items():
        for target in targets:
            if target in IMPORTS and "." in module and "." in target and part(module) != part(target):
                graph.setdefault(part(module), set()).add(part(target))
    assert _circle(graph) is None, " -> ".join(_circle(graph))


def test_specs_import_nothing_above_them() -> None:
    for module, targets in IMPORTS.items():
        if module.startswith("fingers_marl.spec"):
            own = {t for t in targets if t.startswith("fingers_marl")}
            assert all(t.startswith(SPEC_MAY_IMPORT) for t in own), (module, sorted(own))


def test_only_the_world_and_the_scene_builders_import_pybullet() -> None:
    users = sorted(m for m, targets in IMPORTS.items() if "pybullet" in targets)
    assert all(m.startswith(PYBULLET_OWNERS) for m in users), users


def test_the_finger_law_loads_without_the_evaluation_or_the_simulator() -> None:
    """What runs on a robot's finger: no h5py, no tqdm, no PyBullet, no evaluation package."""
    code = ("import sys, fingers_marl.agents.slip_control; print(sorted(m for m in ('h5py', 'tqdm', "
            "'pybullet', 'fingers_marl.evaluation', 'fingers_marl.world') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
