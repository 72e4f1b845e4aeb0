"""The perception modules import without cycles (issue 8: cluster_segmentation <-> contour_split)."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "grasp_fce_perception"


def _imports(path: Path) -> set[str]:
    """grasp_fce_perception modules a file imports, anywhere in it (function-level imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grasp_fce_perception."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("grasp_fce_perception.")}
    return out


def test_no_import_cycle_among_perception_modules():
    graph = {p.stem: _imports(p) for p in PKG.glob("*.py")}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, path: list[str]) -> bool:
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                cycle.extend([*path, m, n])
                return True
            if state.get(n) is None and visit(n, [*path, m]):
                return True
        state[m] = 2
        return False

    for m in sorted(graph):
        if state.get(m) is None and visit(m, []):
            break
    assert not cycle, " -> ".join(cycle)


def test_label_fill_is_shared_not_borrowed():
    assert "cluster_segmentation" not in _imports(PKG / "contour_split.py")
    assert "label_fill" in _imports(PKG / "contour_split.py")
