"""preview_images writes the PNG set of docs/images from the current renderer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp_fce_robot_sim.preview_images import label_colours, main, supporting_cluster, write_previews
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, generate_batch


def test_previews_are_written_and_show_what_they_say(tmp_path):
    paths = write_previews(tmp_path, seed=3, resolution=(160, 120), preview_width=80)
    names = {p.name for p in paths}
    assert names == {f"pair_{f}.png" for f in FAMILIES} | {
        "left_mixed_full.png", "truth_label_depth_mixed.png", "pick_before_after.png"}
    for p in paths:
        img = cv2.imread(str(p))
        assert img is not None, p
        assert img.shape == ((120, 160, 3) if p.name == "left_mixed_full.png" else (60, 166, 3)), p.name
    pick = cv2.imread(str(tmp_path / "pick_before_after.png")).astype(int)
    assert np.abs(pick[:, :80] - pick[:, 86:]).mean() > 1.0  # the pick changed the picture


def test_label_colours_one_colour_per_cluster_and_black_belt():
    label = np.array([[0, 1, 2], [3, 3, 0]], dtype=np.uint16)
    rgb = label_colours(label)
    assert (rgb[label == 0] == 0).all()
    colours = {tuple(rgb[label == i][0]) for i in (1, 2, 3)}
    assert len(colours) == 3 and (0, 0, 0) not in colours


def test_supporting_cluster_has_something_on_it():
    world = generate_batch("position_constraints", 3, 1)
    cid = supporting_cluster(world)
    assert cid is not None and world.supported_by_me(cid)


def test_cli_refuses_bad_resolution(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "x"), "--resolution", "12x"])
    assert exc.value.code == 2
    assert "must look like 1280x960" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
