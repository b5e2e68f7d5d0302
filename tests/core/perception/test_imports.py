"""glamr_core.perception's import graph: no cycle, and no library module imports a CLI module."""

from __future__ import annotations

import ast

from glamr_core.paths import repo_root

PACKAGE = repo_root() / "glamr_core" / "perception"
# modules with a command line (``main``): they may import the others, never the reverse
CLI_MODULES = {"cli", "bench", "gt_tool"}


def _graph() -> dict[str, set[str]]:
    """Module -> the perception modules it imports anywhere (function-level imports too)."""
    names = {p.stem for p in PACKAGE.glob("*.py")}
    out: dict[str, set[str]] = {}
    for p in PACKAGE.glob("*.py"):
        deps: set[str] = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module == "glamr_core.perception":
                    deps |= {a.name for a in node.names if a.name in names}
                elif node.module.startswith("glamr_core.perception."):
                    deps.add(node.module.split(".")[2])
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("glamr_core.perception."):
                        deps.add(a.name.split(".")[2])
        out[p.stem] = deps - {p.stem}
    return out


def test_no_import_cycle_in_perception() -> None:
    graph = _graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            assert state.get(d) != 1, "import cycle: " + " -> ".join([*path, m, d])
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_library_modules_import_no_cli_module() -> None:
    bad = {
        m: sorted(deps & CLI_MODULES)
        for m, deps in _graph().items()
        if m not in CLI_MODULES and deps & CLI_MODULES
    }
    assert not bad, f"library modules importing a CLI module: {bad}"
