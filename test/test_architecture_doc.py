"""The module map in docs/architecture.md names every module, and no package imports itself in a circle."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("grasp_fce_common", "grasp_fce_evaluator", "grasp_fce_perception", "grasp_fce_robot_sim")


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        base = ROOT / "src" / package / package
        for f in base.rglob("*.py"):
            if f.name == "__init__.py" or f.name.startswith("_"):
                continue
            out[f"{package}.{f.relative_to(base).with_suffix('').as_posix().replace('/', '.')}"] = f
    return out


def test_every_module_is_in_the_module_map():
    text = (ROOT / "docs" / "architecture.md").read_text()
    missing = [name for name in _modules()
               if f"`{name.split('.', 1)[1].replace('.', '/')}`" not in text]
    assert not missing, f"docs/architecture.md's module map lacks {missing}"


def test_no_import_cycle_between_modules():
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module in modules:
                    deps.add(node.module)
                for alias in node.names:      # from pkg.sub import module
                    if f"{node.module}.{alias.name}" in modules:
                        deps.add(f"{node.module}.{alias.name}")
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in modules}
        graph[name] = deps - {name}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in graph[n]:
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(m):], m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n)
