"""The tree model: the article's default, refusal of crosses and cycles, and the M(.,+) identity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grasp_fce_evaluator.ahp import local_weights
from grasp_fce_evaluator.composition import evaluate_tree
from grasp_fce_evaluator.evaluator import global_weights
from grasp_fce_evaluator.hierarchy import ModelError, build_hierarchy
from grasp_fce_evaluator.membership import membership_rows


def test_default_model_is_the_articles(evaluator):
    model = evaluator.model
    assert model.categories == ("e11", "e12", "e13", "e14")
    second_layer = [c for cat in model.categories for c in model.subtrees[cat].children]
    assert second_layer == ["e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29", "e210", "e211"]
    assert len(model.leaves) == 16 and model.leaves[-1] == "theta211"
    assert model.subtrees["e210"].children == ("x210", "y210", "z210")
    assert all(sub.rationale for sub in model.subtrees.values())
    weights = evaluator.factor_weights
    assert sum(weights[leaf] for leaf in model.leaves) == pytest.approx(1.0)
    assert sum(weights[c] for c in second_layer) == pytest.approx(1.0)  # Eq 13: every layer sums to 1


ONE = [1.0]
TWO = [1.0, 1.0, 1.0, 1.0]


def test_cross_is_refused_naming_the_factor():
    with pytest.raises(ModelError, match=r"'c' has two parents \('a' and 'b'\)"):
        build_hierarchy("r", ["c", "d"], [1, 1], {"r": (["a", "b"], TWO, ""), "a": (["c"], ONE, ""),
                                                  "b": (["c", "d"], TWO, "")})


def test_cycle_is_refused_naming_the_factor():
    with pytest.raises(ModelError, match="cycle"):
        build_hierarchy("r", ["d"], [1], {"r": (["d"], ONE, ""), "a": (["b"], ONE, ""), "b": (["a"], ONE, "")})
    with pytest.raises(ModelError, match="'r' is the root"):
        build_hierarchy("r", ["d"], [1], {"r": (["a"], ONE, ""), "a": (["r"], ONE, "")})


@pytest.mark.parametrize(
    ("leaves", "effects", "subtrees", "match"),
    [
        (["a", "b"], [1, 1], {"r": (["a"], ONE, "")}, "'b' is not connected"),
        (["a"], [1], {"r": (["a", "z"], TWO, "")}, "'z'.*neither a subtree nor a leaf"),
        (["a"], [0], {"r": (["a"], ONE, "")}, "must be \\+1 or -1"),
        (["a"], [1, 1], {"r": (["a"], ONE, "")}, "2 effects given for 1 leaves"),
        (["a", "a"], [1, 1], {"r": (["a"], ONE, "")}, "listed more than once"),
    ],
)
def test_invalid_models_are_refused(leaves, effects, subtrees, match):
    with pytest.raises(ModelError, match=match):
        build_hierarchy("r", leaves, effects, subtrees)


@st.composite
def random_tree_and_frame(draw):
    """A random tree (depth <= 4), consistent random matrices, and random memberships."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    counter = [0]
    subtrees, leaves = {}, []

    def grow(name, depth):
        k = draw(st.integers(1, 4))
        children = []
        for _ in range(k):
            counter[0] += 1
            child = f"n{counter[0]}"
            if depth < 3 and draw(st.booleans()):
                grow(child, depth + 1)
            else:
                leaves.append(child)
            children.append(child)
        w = rng.uniform(0.2, 3.0, k)
        noise = np.exp(rng.normal(0, 0.1, (k, k)))
        a = np.ones((k, k))
        for i in range(k):
            for j in range(i + 1, k):
                a[i, j] = w[i] / w[j] * noise[i, j]
                a[j, i] = 1 / a[i, j]
        subtrees[name] = (children, a.ravel(), "")

    grow("root", 0)
    model = build_hierarchy("root", leaves, [1] * len(leaves), subtrees)
    b = draw(st.integers(1, 6))
    n_grades = draw(st.integers(1, 6))
    u = rng.uniform(0, 1, (b, len(leaves)))
    return model, membership_rows(u, n_grades, draw(st.sampled_from(["triangular", "gaussian"])))


@settings(max_examples=60, deadline=None)
@given(random_tree_and_frame(), st.sampled_from(["geometric_mean", "eigenvector"]))
def test_hierarchical_equals_flat_with_global_weights(case, method):
    model, rows = case
    local = {name: local_weights(sub.matrix, method) for name, sub in model.subtrees.items()}
    j = evaluate_tree(model, local, rows, "weighted_average")[model.root]
    g = global_weights(model, local)
    flat = np.einsum("l,bln->bn", np.array([g[leaf] for leaf in model.leaves]), rows)
    assert np.allclose(j, flat, atol=1e-12)
    assert np.allclose(j.sum(axis=1), 1.0)


def test_a_deeper_tree_from_configuration_keys_evaluates_end_to_end():
    """Any depth from the flat configuration keys (here three layers below the root), through FceEvaluator."""
    from grasp_fce_evaluator.evaluator import FceEvaluator
    from grasp_fce_evaluator.relative_factors import desirability
    from grasp_fce_evaluator.settings import settings_from_mapping

    flat = {
        "model.root": "r", "model.leaves": ["l0", "l1", "l2", "l3"], "model.effects": [1, -1, 1, -1],
        "model.subtrees": ["r", "a", "b"],
        "model.r.children": ["a", "l3"], "model.r.matrix": [1.0, 3.0, 1 / 3, 1.0],
        "model.a.children": ["b", "l2"], "model.a.matrix": [1.0, 1.0, 1.0, 1.0],
        "model.b.children": ["l0", "l1"], "model.b.matrix": [1.0, 4.0, 0.25, 1.0],
        "baseline.criteria": ["c"], "baseline.criteria_matrix": [1.0],
        "baseline.c.leaves": ["l0", "l1", "l2", "l3"], "baseline.c.matrix": [1.0] * 16,
        "baseline.range_low": [0.0] * 4, "baseline.range_high": [10.0] * 4,
    }
    evaluator = FceEvaluator.from_parameters(flat, settings_from_mapping({}))
    g = evaluator.factor_weights
    assert g["l0"] == pytest.approx(0.75 * 0.5 * 0.8) and g["l3"] == pytest.approx(0.25)
    assert evaluator.model.category_of("l0") == "a" and evaluator.model.categories == ("a", "l3")
    values = np.random.default_rng(4).uniform(0, 10, (6, 4))
    result = evaluator.evaluate(values)
    u = desirability(result.relative, evaluator.model.effects)
    assert np.allclose(result.scores, u @ evaluator.leaf_weights)
    assert sorted(result.priorities.tolist()) == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ModelError, match="pose_leaves names 'x211', which is not a model leaf"):
        FceEvaluator.from_parameters(flat, settings_from_mapping({"pose_difference": "magnitude"}))
    magnitude = settings_from_mapping({"pose_difference": "magnitude", "pose_leaves": ["l3"]})
    assert FceEvaluator.from_parameters(flat, magnitude).evaluate(values).order.shape == (6,)
    flat["model.b.children"] = ["l0", "l2"]  # l2 now has two parents: a cross
    with pytest.raises(ModelError, match="'l2' has two parents"):
        FceEvaluator.from_parameters(flat, settings_from_mapping({}))
