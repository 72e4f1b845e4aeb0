"""Belt colours of the world (world.belt_colour): the renderer draws the belt in the world's colour."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import generate_batch, load_world_config
from grasp_fce_robot_sim.world.shading import BELT_COLOURS


@pytest.fixture(scope="module")
def renderer():
    cam = StereoCameraModel.load(find_config("camera.yaml", "grasp_fce_robot_sim")).scaled(320, 240)
    return StereoRenderer(cam, RenderOptions(noise=False, lighting_variation=False, render_right=False))


def _belt_chromaticity(frame) -> np.ndarray:
    belt = frame.left[frame.label_left == 0].astype(float)
    belt = belt[belt.max(axis=1) > 40]
    rgb = np.median(belt, axis=0)
    return rgb / rgb.sum()


def _nearest_belt(chrom: np.ndarray) -> str:
    """The belt colour whose chromaticity is nearest (lamp colour and shading shift it a little)."""
    return min(BELT_COLOURS, key=lambda n: float(np.linalg.norm(
        chrom - np.asarray(BELT_COLOURS[n], float) / sum(BELT_COLOURS[n]))))


@pytest.mark.parametrize("name", ["green", "blue", "white"])
def test_the_belt_is_drawn_in_the_world_colour(renderer, name):
    grey = renderer.render(generate_batch("stalk_features", 3, 1))
    coloured = renderer.render(generate_batch("stalk_features", 3, 1, config={"belt_colour": name}))
    if name == "white":   # grey and white share a chromaticity: white is the brighter one
        assert _nearest_belt(_belt_chromaticity(coloured)) in ("grey", "white")
        assert np.median(coloured.left[coloured.label_left == 0]) > 1.8 * np.median(grey.left[grey.label_left == 0])
    else:
        assert _nearest_belt(_belt_chromaticity(coloured)) == name
    # same world, same clusters: only the belt changed
    assert np.array_equal(grey.label_left, coloured.label_left)
    assert np.abs(grey.left.astype(int) - coloured.left.astype(int)).mean() > 5


def test_options_colour_overrides_the_world_and_unknown_names_are_refused(renderer):
    cam = renderer.camera
    fixed = StereoRenderer(cam, RenderOptions(noise=False, lighting_variation=False, render_right=False,
                                              belt_srgb=BELT_COLOURS["blue"]))
    frame = fixed.render(generate_batch("stalk_features", 3, 1, config={"belt_colour": "green"}))
    assert _nearest_belt(_belt_chromaticity(frame)) == "blue"
    with pytest.raises(ValueError, match="belt_colour 'purple'"):
        load_world_config({"belt_colour": "purple"})
