"""The one parameter-file reader: which section applies, in which order, and what is refused."""

from __future__ import annotations

import pytest

from grasp_fce_common.parameter_file import (
    ParameterFileError,
    flatten,
    load_yaml,
    nest,
    node_parameters,
    parameter_block,
    read_node_parameters,
    section_matches,
)


def test_flatten_and_nest_are_inverse():
    tree = {"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}
    assert flatten(tree) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}
    assert nest(flatten(tree)) == tree


def test_flatten_of_a_self_referencing_mapping_is_refused_not_a_recursion_error():
    loop: dict = {"method": "improved_fce"}
    loop["loop"] = loop
    with pytest.raises(ParameterFileError, match="nested deeper"):
        flatten(loop)


@pytest.mark.parametrize(("key", "fqn", "expected"), [
    ("/**", "/evaluator_node", True),
    ("/**", "/line2/evaluator_node", True),
    ("/evaluator_node", "/evaluator_node", True),
    ("evaluator_node", "/evaluator_node", True),          # no leading slash: absolute, as rcl reads it
    ("/evaluator_node", "/line2/evaluator_node", False),  # a plain name does not follow the node into a namespace
    ("/**/evaluator_node", "/line2/evaluator_node", True),
    ("/**/evaluator_node", "/evaluator_node", True),
    ("/line2/*", "/line2/evaluator_node", True),
    ("/line2/*", "/line3/evaluator_node", False),
    ("/*/evaluator_node", "/a/b/evaluator_node", False),
    ("/perception_node", "/evaluator_node", False),
])
def test_section_matching_follows_rcl_wildcards(key, fqn, expected):
    assert section_matches(key, fqn) is expected


def test_sections_apply_in_file_order_later_overriding_earlier():
    doc = {
        "/**": {"ros__parameters": {"method": "improved_fce", "sigma": 0.5}},
        "/evaluator_node": {"ros__parameters": {"method": "existing_fce"}},
        "/perception_node": {"ros__parameters": {"method": "wrong node"}},
        "/**/evaluator_node": {"ros__parameters": {"sigma": 0.7}},
    }
    got = node_parameters(doc, "evaluator_node")
    assert got.values == {"method": "existing_fce", "sigma": 0.7}
    assert [s.split(": ")[1] for s in got.sections] == ["/**", "/evaluator_node", "/**/evaluator_node"]
    assert got.own_names == {"method", "sigma"}          # sigma also from /**/evaluator_node, not only /**
    ns = node_parameters(doc, "evaluator_node", "/line2")
    assert ns.values == {"method": "improved_fce", "sigma": 0.7}


def test_later_files_override_earlier_ones(tmp_path):
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("/**:\n  ros__parameters:\n    gripper: {finger_width_mm: 8.0, finger_length_mm: 40.0}\n")
    b.write_text("/robot_sim_node:\n  ros__parameters:\n    gripper: {finger_width_mm: 9.5}\n")
    got = read_node_parameters([a, b], "robot_sim_node")
    assert got.values == {"gripper.finger_width_mm": 9.5, "gripper.finger_length_mm": 40.0}
    assert got.own_names == {"gripper.finger_width_mm"}   # the /** file's names are not the node's own
    assert got.block("gripper") == {"finger_width_mm": 9.5, "finger_length_mm": 40.0}
    assert len(got.own_sections) == 1


def test_parameter_block_reads_a_shared_block_from_a_file_or_a_bare_document(tmp_path):
    f = tmp_path / "camera.yaml"
    f.write_text("/**:\n  ros__parameters:\n    camera:\n      width: 1280\n")
    assert parameter_block(f, "camera") == {"width": 1280}
    assert parameter_block({"camera": {"width": 640}}, "camera") == {"width": 640}
    assert parameter_block(f, "gripper") is None
    assert parameter_block({"/n": {"ros__parameters": {"camera": {"width": 1}}}}, "camera", "other") is None


@pytest.mark.parametrize(("text", "reason"), [
    ("/**: &p\n  ros__parameters: {a: 1}\n", "anchor &p refused"),
    ("a: &x [1, 2]\nb: *x\n", "anchor &x refused"),
    ("/**:\n  ros__parameters: [1, 2\n", "not valid YAML at line"),
    ("/**:\n  ros__parameters:\n" + "".join("  " * (i + 2) + f"k{i}:\n" for i in range(40)) + "  " * 42 + "v: 1\n",
     "nested deeper than"),
])
def test_bad_files_are_refused_with_the_file_and_line(tmp_path, text, reason):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ParameterFileError, match=reason) as info:
        load_yaml(f)
    assert str(f) in str(info.value)


def test_billion_laughs_is_refused_quickly(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 8)]
    f = tmp_path / "laughs.yaml"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterFileError, match="refused"):
        load_yaml(f)


def test_missing_file_and_not_a_parameter_file(tmp_path):
    with pytest.raises(ParameterFileError, match="cannot read"):
        load_yaml(tmp_path / "nope.yaml")
    with pytest.raises(ParameterFileError, match="no 'ros__parameters' section"):
        node_parameters({"model": {"root": "e1"}}, "evaluator_node")
    bare = node_parameters({"model": {"root": "e1"}}, "evaluator_node", allow_bare=True)
    assert bare.values == {"model.root": "e1"}
    with pytest.raises(ParameterFileError, match="needs a 'ros__parameters' mapping"):
        node_parameters({"/**": {"ros__parameters": [1]}, "/x": {"ros__parameters": {}}}, "x")


def test_find_config_prefers_grasp_fce_root(tmp_path, monkeypatch):
    from grasp_fce_common.parameter_file import find_config

    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "camera.yaml").write_text("camera: {}\n")
    monkeypatch.setenv("GRASP_FCE_ROOT", str(tmp_path))
    assert find_config("camera.yaml", "grasp_fce_robot_sim") == tmp_path / "config" / "camera.yaml"
    monkeypatch.delenv("GRASP_FCE_ROOT")
    found = find_config("camera.yaml", "grasp_fce_robot_sim")  # the checkout's, above the module
    assert found is not None and found.parent.name == "config" and found != tmp_path / "config" / "camera.yaml"
    assert find_config("no_such_file.yaml", "grasp_fce_robot_sim") is None
