"""The package's shape: no import cycle between modules, no module beyond about 500 lines."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "vine_plan"
MAX_LINES = 520
"""About 500 lines: the habit, with a little room for a docstring."""


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Module -> the vine_plan modules it imports, at module level or inside functions."""
    modules = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                base = node.module
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    deps.add(sub if sub in modules else base)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                return [*stack[stack.index(d) :], d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_cycle():
    """No chain of imports (module level or deferred into a function) leads a module back to itself."""
    graph = _imports()
    graph.pop("vine_plan", None)  # the public API re-exports everything and nothing imports it
    for deps in graph.values():
        deps.discard("vine_plan")
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_models_do_not_depend_on_planning_execution_or_the_cli():
    """The core (models/) imports only the robot types, the reader, errors and units."""
    graph = _imports()
    for name, deps in graph.items():
        if name.startswith("vine_plan.models"):
            bad = [d for d in deps if d.split(".")[1] in ("planning", "exec", "cli", "problems", "bench", "batch")]
            assert not bad, f"{name} imports {bad}"


def test_no_module_is_too_long():
    """Every module stays under about 500 lines."""
    long = {str(p.relative_to(PKG)): n for p in PKG.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


SHAPE_MODULES = {"models/objects.py", "models/shapes.py", "view/scene.py"}
"""Where an object shape is defined, solved and drawn (docs/layout.md, "What a change touches")."""
SHAPE_EXEMPT = {"plan/v1.py", "problems/family.py"}
"""Readers of schema 1 plan files (which hold only the old shapes) and the random test family."""
_SHAPE_BRANCH = re.compile(r"""shape["'\]]*\s*(==|!=|in)\s*[("']*(sphere|cylinder|box)""")


def _shape_branches(text: str) -> int:
    return len(_SHAPE_BRANCH.findall(text))


def test_an_object_shape_touches_at_most_three_modules():
    """Code that branches on an object's shape lives in the three modules docs/layout.md names."""
    where = {
        str(p.relative_to(PKG))
        for p in PKG.rglob("*.py")
        if _shape_branches(p.read_text(encoding="utf-8")) and str(p.relative_to(PKG)) not in SHAPE_EXEMPT
    }
    assert where <= SHAPE_MODULES, sorted(where - SHAPE_MODULES)
    assert len(SHAPE_MODULES) <= 3


def test_the_shape_count_sees_a_branch():
    assert _shape_branches('if obj.shape == "box":') == 1
    assert _shape_branches("if geo['shape'] == 'sphere':") == 1
    assert _shape_branches('if shape.kind == "box":') == 0
