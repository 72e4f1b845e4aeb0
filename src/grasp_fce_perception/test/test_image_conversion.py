"""Image message checks and conversions, on plain objects shaped like the messages (no ROS)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from grasp_fce_perception.image_conversion import (
    ImageFormatError,
    camera_from_info,
    colour_problem,
    fill_image,
    image_to_rgb,
)


def _img(rgb, encoding="rgb8", pad=0):
    h, w, c = rgb.shape
    rows = np.zeros((h, w * c + pad), np.uint8)
    rows[:, : w * c] = rgb.reshape(h, w * c)
    return SimpleNamespace(height=h, width=w, encoding=encoding, step=w * c + pad, data=rows.tobytes(), is_bigendian=0)


def test_rgb8_round_trip_with_row_padding():
    rgb = np.random.default_rng(0).integers(0, 255, (6, 5, 3), dtype=np.uint8)
    assert np.array_equal(image_to_rgb(_img(rgb, pad=7)), rgb)
    msg = fill_image(SimpleNamespace(), rgb)
    assert msg.step == 15 and msg.encoding == "rgb8"
    assert np.array_equal(image_to_rgb(msg), rgb)


def test_bgr8_and_mono8_are_converted():
    rgb = np.random.default_rng(1).integers(0, 255, (4, 4, 3), dtype=np.uint8)
    assert np.array_equal(image_to_rgb(_img(rgb[:, :, ::-1].copy(), "bgr8")), rgb)
    mono = rgb[:, :, :1].copy()
    out = image_to_rgb(_img(mono, "mono8"))
    assert out.shape == (4, 4, 3) and np.array_equal(out[:, :, 2], mono[:, :, 0])


@pytest.mark.parametrize(("change", "match"), [
    ({"encoding": "32FC1"}, "unsupported encoding"),
    ({"data": b""}, "empty"),
    ({"step": 5}, "step 5 is smaller"),
    ({"height": 7}, "step \\* height"),
    ({"width": 0}, "empty image"),
])
def test_malformed_images_are_refused_with_the_reason(change, match):
    msg = _img(np.zeros((6, 5, 3), np.uint8))
    for k, v in change.items():
        setattr(msg, k, v)
    with pytest.raises(ImageFormatError, match=match):
        image_to_rgb(msg)


def _info(**kw):
    base = dict(width=640, height=480, k=[500.0, 0, 320, 0, 500, 240, 0, 0, 1], d=[0.0] * 5,
                r=[1.0, 0, 0, 0, 1, 0, 0, 0, 1], p=[500.0, 0, 320, -45.0, 0, 500, 240, 0, 0, 0, 1, 0],
                distortion_model="plumb_bob", header=SimpleNamespace(frame_id="stereo_right_optical"))
    base.update(kw)
    return SimpleNamespace(**base)


def test_camera_info_to_pinhole():
    cam = camera_from_info(_info())
    assert cam.fx == 500.0 and cam.tx == -45.0 and cam.width == 640
    assert cam.frame_id == "stereo_right_optical"


@pytest.mark.parametrize(("change", "match"), [({"k": [0.0] * 9}, "uncalibrated"), ({"width": 0}, "image size"),
                                               ({"p": [0.0] * 12}, "P is missing"),
                                               ({"d": [0.0, float("nan"), 0.0, 0.0, 0.0]}, r"D\[1\] is nan"),
                                               ({"k": [500.0, 0, float("inf"), 0, 500, 240, 0, 0, 1]},
                                                r"K\[2\] is inf"),
                                               ({"r": [1.0, 0, 0, 0, float("nan"), 0, 0, 0, 1]}, r"R\[4\]")])
def test_bad_camera_info_is_refused(change, match):
    with pytest.raises(ImageFormatError, match=match):
        camera_from_info(_info(**change))


def test_mono8_is_named_as_colourless():
    """mono8 converts, but segmentation by colour finds nothing in it: the node warns instead."""
    grey = np.zeros((4, 4, 1), np.uint8)
    assert "mono8 image has no colour" in colour_problem(_img(grey, "mono8"))
    assert colour_problem(_img(np.zeros((4, 4, 3), np.uint8), "rgb8")) is None
