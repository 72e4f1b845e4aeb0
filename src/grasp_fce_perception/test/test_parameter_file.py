"""The shared ROS parameter-file lookup used by the camera, gripper and world loaders."""

from grasp_fce_perception.parameter_file import find_parameter_block, flatten


def test_flatten_names_nested_keys_like_ros():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}


def test_bare_block_and_node_sections():
    assert find_parameter_block({"camera": {"w": 1}}, "camera") == {"w": 1}
    doc = {"/other": {"ros__parameters": {"x": 1}}, "/**": {"ros__parameters": {"camera": {"w": 2}}}}
    assert find_parameter_block(doc, "camera") == {"w": 2}
    assert find_parameter_block(doc, "camera", ["/other"]) is None
    assert find_parameter_block(doc, "gripper") is None
    assert find_parameter_block(["not", "a", "mapping"], "camera") is None
    assert find_parameter_block({"/n": {"ros__parameters": "broken"}}, "camera") is None


def test_find_config_prefers_grasp_fce_root(tmp_path, monkeypatch):
    from grasp_fce_perception.parameter_file import find_config

    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "camera.yaml").write_text("camera: {}\n")
    monkeypatch.setenv("GRASP_FCE_ROOT", str(tmp_path))
    assert find_config("camera.yaml", "grasp_fce_robot_sim") == tmp_path / "config" / "camera.yaml"
    monkeypatch.delenv("GRASP_FCE_ROOT")
    found = find_config("camera.yaml", "grasp_fce_robot_sim")  # the checkout's, above the module
    assert found is not None and found.parent.name == "config" and found != tmp_path / "config" / "camera.yaml"
    assert find_config("no_such_file.yaml", "grasp_fce_robot_sim") is None
