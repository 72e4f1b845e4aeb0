"""Hierarchical tree model without a cross (article section 2.2.1, Figure 2 and Figure 7).

The tree comes from configuration: every internal factor (a "subtree") names its
children in a fixed order together with the pairwise comparison matrix over
them; the leaves carry the measured factor values in the configured leaf order
and an effect of +1 (higher value = grasp earlier) or -1. The constructor
refuses anything that is not a tree (a factor with two parents, a cycle, an
unreachable factor), naming the offending factor, because the bottom-up
evaluation (Eq 15-17) and the forward weights (Eq 11-13) are only defined on a tree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from grasp_fce_evaluator.ahp import validate_comparison_matrix


class ModelError(ValueError):
    """The configured model is not a valid hierarchy or has invalid matrices."""


@dataclass(frozen=True)
class Subtree:
    """One internal factor with its children (in matrix order) and comparison matrix."""

    name: str
    children: tuple[str, ...]
    matrix: np.ndarray
    rationale: str = ""


@dataclass(frozen=True)
class HierarchyModel:
    """A validated tree: root, subtrees in top-down order, leaves in model order, effects."""

    root: str
    leaves: tuple[str, ...]
    effects: np.ndarray
    subtrees: dict[str, Subtree]
    parent: dict[str, str] = field(default_factory=dict)
    resolution: np.ndarray | None = None   # per leaf, Eq 4's "equal" span (relative_factors); None = defaults

    @property
    def categories(self) -> tuple[str, ...]:
        """The root's children (the article's e11..e14)."""
        return self.subtrees[self.root].children

    def is_leaf(self, name: str) -> bool:
        return name not in self.subtrees

    def top_down(self) -> list[str]:
        """Subtree names, every parent before its children (breadth first from the root)."""
        order, queue = [], [self.root]
        while queue:
            name = queue.pop(0)
            if name in self.subtrees:
                order.append(name)
                queue.extend(self.subtrees[name].children)
        return order

    def bottom_up(self) -> list[str]:
        """Subtree names, every child subtree before its parent (for Eq 15-17)."""
        return list(reversed(self.top_down()))

    def leaves_under(self, name: str) -> list[str]:
        """Leaves below `name`, in model leaf order."""
        if self.is_leaf(name):
            return [name]
        below: set[str] = set()
        stack = [name]
        while stack:
            node = stack.pop()
            if self.is_leaf(node):
                below.add(node)
            else:
                stack.extend(self.subtrees[node].children)
        return [leaf for leaf in self.leaves if leaf in below]

    def category_of(self, leaf: str) -> str:
        """The root child above `leaf`."""
        node = leaf
        while self.parent.get(node) not in (None, self.root):
            node = self.parent[node]
        return node


def build_hierarchy(
    root: str,
    leaves: Sequence[str],
    effects: Sequence[float],
    subtrees: Mapping[str, tuple[Sequence[str], Sequence[float] | np.ndarray, str]],
    reciprocal_tolerance: float = 1e-3,
    resolution: Sequence[float] | None = None,
) -> HierarchyModel:
    """Validate and build a tree model.

    `subtrees` maps an internal factor's name to (children, comparison matrix
    flattened row-major or square, rationale). Raises ModelError naming the factor
    that breaks the tree property or the matrix that is malformed.
    """
    leaves = tuple(str(leaf) for leaf in leaves)
    if not leaves:
        raise ModelError("model has no leaves")
    duplicates = sorted({leaf for leaf in leaves if leaves.count(leaf) > 1})
    if duplicates:
        raise ModelError(f"leaf {duplicates[0]!r} is listed more than once in the leaf order")
    if len(effects) != len(leaves):
        raise ModelError(f"{len(effects)} effects given for {len(leaves)} leaves")
    effect_array = np.asarray(effects, dtype=float)
    for leaf, effect in zip(leaves, effect_array, strict=True):
        if effect not in (1.0, -1.0):
            raise ModelError(f"effect of leaf {leaf!r} is {effect:g}; it must be +1 or -1")
    if root not in subtrees:
        raise ModelError(f"root {root!r} has no subtree entry (children and matrix)")

    parent: dict[str, str] = {}
    for name, (children, _matrix, _rationale) in subtrees.items():
        if name in leaves:
            raise ModelError(f"factor {name!r} is both a leaf and a subtree with children")
        if len(children) == 0:
            raise ModelError(f"subtree {name!r} has no children")
        seen: set[str] = set()
        for child in children:
            if child in seen:
                raise ModelError(f"factor {child!r} is listed twice among the children of {name!r}")
            seen.add(child)
            if child == root:
                raise ModelError(f"factor {root!r} is the root but is listed as a child of {name!r} (cycle)")
            if child in parent:
                raise ModelError(
                    f"factor {child!r} has two parents ({parent[child]!r} and {name!r}): "
                    "the tree must not have a cross"
                )
            parent[child] = name
            if child not in subtrees and child not in leaves:
                raise ModelError(f"factor {child!r} (child of {name!r}) is neither a subtree nor a leaf")

    # Cycles and unreachable factors: every factor must reach the root going up.
    for name in list(subtrees) + list(leaves):
        if name == root:
            continue
        visited = [name]
        node = name
        while node != root:
            if node not in parent:
                raise ModelError(f"factor {name!r} is not connected to the root {root!r}")
            node = parent[node]
            if node in visited:
                raise ModelError(f"factor {node!r} lies on a cycle ({' -> '.join([*visited, node])})")
            visited.append(node)

    built: dict[str, Subtree] = {}
    for name, (children, matrix, rationale) in subtrees.items():
        square = validate_comparison_matrix(
            matrix, subtree=name, children=tuple(children), reciprocal_tolerance=reciprocal_tolerance
        )
        built[name] = Subtree(name, tuple(str(c) for c in children), square, str(rationale))
    res = None
    if resolution is not None:
        res = np.asarray(resolution, dtype=float)
        if res.shape != (len(leaves),):
            raise ModelError(f"model.resolution has {res.size} values for {len(leaves)} leaves")
        bad = np.flatnonzero(~(np.isfinite(res) & (res >= 0.0)))
        if bad.size:
            raise ModelError(f"model.resolution of leaf {leaves[bad[0]]!r} is {res[bad[0]]:g}; "
                             "it must be a finite number >= 0")
    model = HierarchyModel(root, leaves, effect_array, built, parent)
    # keep dict order top-down for reports
    ordered = {name: built[name] for name in model.top_down()}
    return HierarchyModel(root, leaves, effect_array, ordered, parent, res)
