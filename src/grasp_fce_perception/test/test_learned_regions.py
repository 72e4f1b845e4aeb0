"""learned_regions: the net's input, the regions from its centres and offsets, the shipped model, bad models."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_fce_perception import learned_regions as lr

W, H = lr.INPUT_SIZE


def _two_clusters_output(split_col: int = 160) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A made-up net output: two centres (row 120, cols 100 and 220), every input pixel left of `split_col`
    pointing at the first, the rest at the second; the full-resolution foreground a band over both."""
    out = np.zeros((lr.OUTPUT_CHANNELS, H, W), np.float32)
    out[0] = -8.0
    out[0, 120, 100] = out[0, 120, 220] = 8.0
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float32)
    target_col = np.where(cols < split_col, 100.0, 220.0)
    out[1] = (target_col - cols) / lr.OFFSET_SCALE
    out[2] = (120.0 - rows) / lr.OFFSET_SCALE
    fg = np.zeros((4 * H, 4 * W), bool)
    fg[4 * 90:4 * 150, 4 * 60:4 * 260] = True
    share = np.zeros((H, W), np.float32)
    share[90:150, 60:260] = 1.0
    return out, fg, share


def test_each_pixel_joins_the_centre_its_offset_points_to_at_full_resolution():
    out, fg, share = _two_clusters_output(split_col=160)
    labels = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig())
    assert set(np.unique(labels)) == {0, 1, 2}
    assert not labels[~fg].any() and labels[fg].all()
    # the border lies where the offsets change sides: input column 160 = full column 640 (+- one input pixel)
    row = labels[4 * 120]
    left, right = row[4 * 60], row[4 * 259]
    assert left != right
    border = np.flatnonzero(row[4 * 60:4 * 260] != left)[0] + 4 * 60
    assert abs(border - 640) <= 4


def test_a_centre_with_too_few_pixels_is_dropped_and_its_pixels_join_the_other():
    out, fg, share = _two_clusters_output(split_col=70)       # 10 input columns x 60 rows point at the first
    cfg = lr.LearnedRegionsConfig(min_instance_px=601)
    labels = lr.regions_from_output(out, fg, share, cfg)
    assert set(np.unique(labels)) == {0, 1}
    assert labels[fg].all()
    kept = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(min_instance_px=600))
    assert set(np.unique(kept)) == {0, 1, 2}


def test_peaks_closer_than_the_spacing_are_one_centre():
    heat = np.full((H, W), -8.0, np.float32)
    heat[50, 50], heat[50, 56] = 8.0, 7.0
    mask = np.ones((H, W), bool)
    assert len(lr.centres(heat, mask, 0.3, 13)) == 1            # a 13 px window reaches 6 px either side
    assert len(lr.centres(heat, mask, 0.3, 5)) == 2
    assert len(lr.centres(heat, np.zeros_like(mask), 0.3, 13)) == 0     # off the foreground: none


def _stalk_output() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_two_clusters_output with a 4 px wide stalk (full resolution) leaving the right body, its offsets
    pointing at the left centre."""
    out, fg, share = _two_clusters_output(split_col=160)
    fg[4 * 120:4 * 120 + 4, 4 * 260:4 * 300] = True
    share[120, 260:300] = 1.0
    out[1, 115:125, 262:300] = (100.0 - np.arange(262, 300, dtype=np.float32)) / lr.OFFSET_SCALE
    return out, fg, share


def test_thin_parts_follow_the_body_they_leave():
    """A stalk (thin, full resolution) whose offsets point at the other centre still joins the body it
    leaves when thin_px is on."""
    out, fg, share = _stalk_output()
    stalk = (slice(4 * 120, 4 * 120 + 4), slice(4 * 270, 4 * 300))
    right_body = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig())[4 * 120, 4 * 250]
    without = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig())
    assert (without[stalk] != right_body).mean() > 0.5
    with_thin = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(thin_px=14))
    assert (with_thin[stalk] == with_thin[4 * 120, 4 * 250]).all()


def test_thin_parts_grow_the_same_on_the_uint8_and_the_float_path(monkeypatch):
    """Up to 255 centres the thin parts grow in uint8 images (label_fill.geodesic_voronoi's grow_labels_into),
    beyond on float32 (grow_wide_labels_into): the same growth rule, so the same labels. The float path forced
    on the stalk case of the test above gives its labels pixel for pixel."""
    from grasp_fce_perception import label_fill

    out, fg, share = _stalk_output()
    cfg = lr.LearnedRegionsConfig(thin_px=14)
    fast = lr.regions_from_output(out, fg, share, cfg)

    def float_growth(lab: np.ndarray, allowed: np.ndarray) -> None:
        grown = lab.astype(np.float32)
        label_fill.grow_wide_labels_into(grown, allowed > 0)
        lab[:] = grown.astype(lab.dtype)

    monkeypatch.setattr(label_fill, "grow_labels_into", float_growth)
    assert np.array_equal(lr.regions_from_output(out, fg, share, cfg), fast)
    assert len(np.unique(fast)) == 3


def _bridge_output() -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[slice, slice]]:
    """_two_clusters_output with a gap between the bodies (input columns 150-170) that a 4 px wide stalk
    (full resolution) bridges, touching both; its offsets point at the right centre (but where it leaves the left
    body)."""
    out, fg, share = _two_clusters_output(split_col=160)
    fg[:, 4 * 150:4 * 170] = False
    share[:, 150:170] = 0.0
    stalk = (slice(4 * 120, 4 * 120 + 4), slice(4 * 150, 4 * 170))
    fg[stalk] = True
    share[120, 150:170] = 1.0
    out[1, 115:125, 152:170] = (220.0 - np.arange(152, 170, dtype=np.float32)) / lr.OFFSET_SCALE
    return out, fg, share, stalk


def test_a_stalk_touching_two_bodies_goes_whole_to_the_one_its_offsets_point_to():
    """thin_rule "vote": the bridge joins the right body whole; "grow" cuts it between the two bodies."""
    out, fg, share, stalk = _bridge_output()
    grow = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(thin_px=14, thin_rule="grow"))
    left, right = grow[4 * 120, 4 * 100], grow[4 * 120, 4 * 220]
    assert left != right and 0.3 < (grow[stalk] == right).mean() < 0.7    # cut about in the middle
    vote = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(thin_px=14, thin_rule="vote"))
    assert (vote[stalk] == right).mean() > 0.95      # all but where the opening kept it as the left body's edge
    assert np.array_equal(vote > 0, fg) and np.array_equal(grow > 0, fg)
    body = fg.copy()
    body[stalk] = False
    assert np.array_equal(vote[body], grow[body])                     # the bodies are as before


def test_a_stalk_touching_one_body_is_the_same_with_either_rule():
    """The vote decides between bodies only: a stalk leaving one body grows from it under either rule."""
    out, fg, share = _stalk_output()
    grow = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(thin_px=14, thin_rule="grow"))
    vote = lr.regions_from_output(out, fg, share, lr.LearnedRegionsConfig(thin_px=14, thin_rule="vote"))
    assert np.array_equal(grow, vote)


def test_the_input_masks_colour_with_the_foreground_and_flags_unmatched_heights():
    rgb = np.full((4 * H, 4 * W, 3), 200, np.uint8)
    fg = np.zeros((4 * H, 4 * W), bool)
    fg[:, :4 * W // 2] = True
    heights = np.full((4 * H, 4 * W), 50.0, np.float32)
    heights[:4 * H // 2] = np.nan
    x, share = lr.net_input(rgb, heights, fg)
    assert x.shape == (lr.INPUT_CHANNELS, H, W) and x.dtype == np.float32
    assert np.allclose(x[:3, :, :W // 2], 200 / 255.0, atol=1e-3) and not x[:3, :, W // 2:].any()
    assert np.allclose(x[3, H // 2:], 0.5, atol=1e-3) and not x[3, :H // 2].any()
    assert x[4, H // 2:].all() and not x[4, :H // 2].any()
    assert np.array_equal(x[5], share) and share[:, :W // 2].all()
    x_none, _ = lr.net_input(rgb, None, fg)
    assert not x_none[3:5].any()


def test_the_shipped_model_loads_and_gives_one_map_per_output_channel():
    net = lr.load_region_net("")
    assert net.path == lr.DEFAULT_MODEL
    assert lr.load_region_net("") is net                           # loaded once
    out = net.predict(np.zeros((lr.INPUT_CHANNELS, H, W), np.float32))
    assert out.shape == (lr.OUTPUT_CHANNELS, H, W) and np.isfinite(out).all()


def test_a_missing_or_broken_model_file_is_refused_with_its_path(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        lr.RegionNet(tmp_path / "none.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(ValueError, match=r"bad\.onnx.*cannot read it as ONNX"):
        lr.RegionNet(bad)


@pytest.mark.parametrize("field, value", [("centre_threshold", 0.0), ("centre_threshold", 1.0),
                                          ("centre_spacing_px", 0), ("foreground_share", 1.0),
                                          ("min_instance_px", 0), ("thin_px", -1), ("thin_rule", "nearest")])
def test_config_values_out_of_range_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        lr.LearnedRegionsConfig(**{field: value}).validate()


def test_the_parameters_refuse_a_learned_segmentation_without_a_readable_model(tmp_path):
    from grasp_fce_perception.perception_params import check_params, perception_config

    cfg = perception_config({"segmentation.method": "learned"})
    assert cfg.segmenter == "learned" and cfg.learned.model == ""
    with pytest.raises(ValueError, match=r"learned segmentation model .*none\.onnx: no such file"):
        perception_config({"segmentation.method": "learned", "segmentation.learned_model": str(tmp_path / "none.onnx")})
    assert perception_config({"segmentation.learned_model": str(tmp_path / "none.onnx")}).segmenter == "classical"
    assert check_params({"segmentation.method": "neural"})
