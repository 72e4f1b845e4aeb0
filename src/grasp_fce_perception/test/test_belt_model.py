"""Belt appearance model (belt_model.py): clusters are foreground on grey, green, blue and white belts."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_scene import SynthCluster, render

from grasp_fce_perception.belt_model import (
    BeltModel,
    dominant_colour,
    estimate_belt_model,
    foreground_saturation,
    learn_belt_model,
)
from grasp_fce_perception.cluster_segmentation import SegmentationConfig, segment_clusters

BELTS = {"grey": (84, 89, 87), "green": (48, 112, 66), "blue": (40, 78, 150), "white": (214, 216, 210)}
W, H = 480, 360


def _scene(belt_rgb: tuple[int, int, int], seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Two synthetic clusters on a belt of the given colour (textured, with shading and a steel guard band)."""
    clusters = [SynthCluster((150, 190), (60, 40), -20, stalk_length=55),
                SynthCluster((340, 180), (55, 38), 95, stalk_length=50)]
    labels = np.zeros((H, W), np.int32)
    img = render(clusters, size=(W, H), seed=seed, labels_out=labels)
    rng = np.random.default_rng(seed)
    lum = 1.0 + 0.08 * rng.standard_normal((H, W, 1))            # texture, stains
    lum *= np.linspace(0.8, 1.05, W)[None, :, None]              # lamp fall-off
    belt = np.clip(np.asarray(belt_rgb, float)[None, None, :] * lum, 0, 255)
    belt[:24] = 150.0 + 6.0 * rng.standard_normal((24, W, 1))    # brushed-steel side guard (neutral)
    out = np.where((labels > 0)[..., None], img, belt).astype(np.uint8)
    return out, labels > 0


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.mark.parametrize("name", sorted(BELTS))
def test_clusters_are_the_foreground_on_every_belt(name):
    img, truth = _scene(BELTS[name])
    belt = estimate_belt_model(img)
    assert belt.source == "frame"
    # the belt's chromaticity (the lamp's fall-off scales its brightness across the image)
    ref = np.asarray(BELTS[name], float)
    assert np.allclose(belt.rgb / belt.rgb.sum(), ref / ref.sum(), atol=0.01)
    fg = segment_clusters(img, SegmentationConfig(min_cluster_area_px=500), belt).foreground
    assert _iou(fg, truth) > 0.85, f"{name} belt: foreground IoU {_iou(fg, truth):.2f}"
    assert not fg[:24].any(), "the steel guard became foreground"


@pytest.mark.parametrize("name", ["green", "blue"])
def test_plain_saturation_fails_on_a_coloured_belt(name):
    """Why the model exists: the article's S alone makes most of a green or blue belt foreground."""
    img, truth = _scene(BELTS[name])
    fg = segment_clusters(img, SegmentationConfig(min_cluster_area_px=500)).foreground
    assert fg[~truth].mean() > 0.3


def test_foreground_score_is_plain_s_for_a_neutral_belt():
    img, _ = _scene(BELTS["grey"])
    import cv2

    s = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[:, :, 1]
    assert np.array_equal(foreground_saturation(img, BeltModel(rgb=(128, 128, 128), source="parameter")), s)
    assert np.array_equal(foreground_saturation(img, None), s)


@pytest.mark.parametrize("name", ["green", "blue"])
def test_shadows_and_guard_mixtures_of_a_coloured_belt_are_background(name):
    """A shadow scales linear light; in sRGB that shifts the chromaticity (the weak channel drops
    faster), so the belt test works in linear light. Mixtures with the neutral steel are background."""
    from grasp_fce_perception.belt_model import srgb_to_linear

    belt = np.asarray(BELTS[name], float)

    def to_srgb(lin):
        lin = np.clip(lin, 0, 1)
        return np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055) * 255.0

    lit = srgb_to_linear(belt)
    shades = [to_srgb(lit * k) for k in (1.0, 0.6, 0.35, 0.2)]
    steel = srgb_to_linear(np.array([150.0, 152.0, 155.0]))
    mixes = [to_srgb(a * lit + (1 - a) * steel) for a in (0.25, 0.5, 0.75)]
    img = np.array([shades + mixes], np.float64).round().astype(np.uint8)
    score = foreground_saturation(img, BeltModel(rgb=belt, source="parameter"))
    assert score.max() <= 20, score
    # the same shadows judged in sRGB chromaticity would look like a colour of their own
    srgb_chroma = img[0, :4] / img[0, :4].sum(axis=1, keepdims=True)
    assert np.ptp(srgb_chroma[:, 0]) > 0.02
    # while berries and stalks stay foreground
    colours = np.array([[[193, 192, 116], [108, 121, 57], [150, 160, 80]]], np.uint8)
    assert foreground_saturation(colours, BeltModel(rgb=belt, source="parameter")).min() >= 45


def test_learned_model_from_empty_belt_frames():
    rng = np.random.default_rng(5)
    frames = [np.clip(np.asarray(BELTS["green"], float) * (1 + 0.05 * rng.standard_normal((H, W, 1))),
                      0, 255).astype(np.uint8) for _ in range(3)]
    model = learn_belt_model(frames)
    assert model.source == "learned"
    assert np.allclose(model.rgb, BELTS["green"], atol=3.0)
    assert model.share > 0.9
    with pytest.raises(ValueError, match="at least one frame"):
        learn_belt_model([])


def test_a_frame_that_is_mostly_cluster_falls_back_to_a_neutral_belt():
    """The dominant colour is the belt only when it covers enough of the image."""
    img = np.empty((H, W, 3), np.uint8)
    rng = np.random.default_rng(2)
    # ten colour patches, none covering 30 % of the image
    for k in range(10):
        img[:, k * W // 10:(k + 1) * W // 10] = rng.integers(60, 220, 3)
    _, share = dominant_colour(img)
    assert share < 0.3
    model = estimate_belt_model(img, min_share=0.3)
    assert model.source == "neutral" and model.is_neutral


@pytest.mark.parametrize("bad", [(0, 10, 10), (10, float("nan"), 10), (300, 10, 10)])
def test_belt_colour_is_validated(bad):
    with pytest.raises(ValueError, match="belt colour"):
        BeltModel(rgb=bad, source="parameter")


def test_score_lookup_is_the_table_of_the_quantised_colour():
    """The remap lookup gives every pixel its quantised colour's table entry (64 levels per channel)."""
    from grasp_fce_perception import belt_model

    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    img[0, :4] = [[0, 0, 0], [255, 255, 255], [255, 0, 0], [0, 3, 252]]
    belt_model._TABLES.clear()
    score = foreground_saturation(img, BeltModel(rgb=BELTS["green"], source="parameter"))
    (table,) = belt_model._TABLES.values()
    q = (img >> 2).astype(np.int64)
    assert np.array_equal(score, table[(q[:, :, 0] << 12) | (q[:, :, 1] << 6) | q[:, :, 2]])


def _dashed_stalk_score() -> np.ndarray:
    """A foreground score: a berry blob (120), a thin stalk off it whose score dips below the threshold
    every few pixels (60 / 30: a stalk dimmed by a coloured belt), and a weak blob (30) touching nothing."""
    s = np.zeros((120, 200), np.uint8)
    s[40:80, 10:60] = 120
    for u in range(60, 180):
        s[58:61, u] = 60 if (u // 6) % 2 == 0 else 30
    s[10:20, 150:160] = 30
    return s


def test_hysteresis_keeps_a_dashed_stalk_connected_on_a_coloured_belt():
    """segmentation.hysteresis_ratio: the stalk's dips (30 > 0.5 x 45) join it to the blob; the weak blob that
    touches no strong pixel stays background; on a grey belt (coloured_belt False) the single threshold
    leaves the stalk in dashes."""
    from grasp_fce_perception.cluster_segmentation import foreground_mask

    s = _dashed_stalk_score()
    cfg = SegmentationConfig(threshold="fixed", s_threshold=45, close_px=0, open_px=0, hysteresis_ratio=0.5)
    fg = foreground_mask(s, cfg, coloured_belt=True)
    assert fg[58:61, 60:180].all()
    assert not fg[10:20, 150:160].any()
    plain = foreground_mask(s, cfg, coloured_belt=False)
    assert plain[58:61, 60:66].all() and not plain[58:61, 66:72].any()
    assert np.array_equal(foreground_mask(s, SegmentationConfig(threshold="fixed", s_threshold=45, close_px=0,
                                                                 open_px=0, hysteresis_ratio=1.0), True), plain)


def _thin_stalk_on_blue() -> np.ndarray:
    """RGB: a blue belt, a yellow-green berry blob, and a brown stalk 2 px wide leaving it for 100 px
    (the stalk's score is high on its own pixels; a 5 x 5 median window holds at most 10 of them)."""
    img = np.empty((100, 220, 3), np.uint8)
    img[:] = BELTS["blue"]
    img[30:70, 10:60] = (190, 200, 120)
    img[49:51, 60:160] = (111, 96, 67)
    return img


def test_hysteresis_unfiltered_keeps_a_thin_stalk_the_median_erases():
    """segmentation.hysteresis_unfiltered: the 5 px median erases a 2 px stalk over the blue belt, so with
    the weak level read on the filtered score only the blob is foreground; read on the score before the
    median too, the stalk is foreground up to its tip, joined to the blob, and the belt stays background."""
    belt = BeltModel(rgb=BELTS["blue"], source="parameter")
    img = _thin_stalk_on_blue()
    kw = dict(pre_blur_sigma=0.0, median_ksize=5, threshold="fixed", s_threshold=40, close_px=0, open_px=0,
              min_cluster_area_px=100, split="none")
    off = segment_clusters(img, SegmentationConfig(**kw, hysteresis_unfiltered=False), belt)
    on = segment_clusters(img, SegmentationConfig(**kw, hysteresis_unfiltered=True), belt)
    assert off.foreground[30:70, 12:58].all() and not off.foreground[49:51, 70:160].any()
    assert on.foreground[49:51, 60:160].all()
    assert len(on.regions) == 1 and on.labels[50, 155] == on.labels[50, 30] > 0
    assert not on.foreground[:, 162:].any() and not on.foreground[:25].any()
    # only where the hysteresis applies: on a grey belt's single threshold the option changes nothing
    grey = BeltModel(rgb=BELTS["grey"], source="parameter")
    grey_img = img.copy()
    grey_img[(img == BELTS["blue"]).all(axis=2)] = BELTS["grey"]
    assert np.array_equal(segment_clusters(grey_img, SegmentationConfig(**kw, hysteresis_unfiltered=False),
                                           grey).foreground,
                          segment_clusters(grey_img, SegmentationConfig(**kw, hysteresis_unfiltered=True),
                                           grey).foreground)


def test_hysteresis_unblurred_keeps_a_stalk_the_pre_blur_mixes_into_the_belt():
    """segmentation.hysteresis_unblurred: with the 1 px pre-blur a 2 px brown stalk mixes with the blue belt to
    almost neutral (background) before the median, so the unfiltered weak level alone loses all of it; read on
    the score without the pre-blur too, the stalk is foreground along its whole length; the belt stays background."""
    belt = BeltModel(rgb=BELTS["blue"], source="parameter")
    img = _thin_stalk_on_blue()
    kw = dict(pre_blur_sigma=1.0, median_ksize=5, threshold="fixed", s_threshold=40, close_px=0, open_px=0,
              min_cluster_area_px=100, split="none", hysteresis_unfiltered=True)
    blurred_only = segment_clusters(img, SegmentationConfig(**kw), belt)
    sharp_too = segment_clusters(img, SegmentationConfig(**kw, hysteresis_unblurred=True), belt)
    assert not blurred_only.foreground[49:51, 70:160].any()
    assert sharp_too.foreground[49:51, 60:160].any(axis=0).all()
    assert len(sharp_too.regions) == 1 and sharp_too.labels[50, 155] == sharp_too.labels[50, 30] > 0
    assert not sharp_too.foreground[:, 164:].any() and not sharp_too.foreground[:25].any()


def test_hysteresis_equals_the_whole_image_labelling():
    """_with_hysteresis labels weak pixels in the strong pixels' box and grows it where a kept weak component
    reaches a side: the result must equal the plain whole-image rule (weak components that hold a strong
    pixel), here for a weak line running 300 px past the box, a weak spiral, and random speckle."""
    import cv2

    from grasp_fce_perception.cluster_segmentation import _with_hysteresis

    rng = np.random.default_rng(5)
    s = (rng.random((240, 400)) < 0.3).astype(np.uint8) * 30          # weak speckle (30 > 0.5 x 45)
    s[100:120, 20:40] = 120                                             # strong blob
    s[110:112, 40:390] = 30                                             # a weak stalk running on to the right
    for k in range(0, 600, 1):                                          # a weak spiral round the blob
        r = 20 + k * 0.15
        a = k * 0.05
        s[int(np.clip(110 + r * np.sin(a), 0, 239)), int(np.clip(30 + r * np.cos(a), 0, 399))] = 30
    for unfiltered in (None, s // 2 + 25 * (rng.random(s.shape) < 0.1).astype(np.uint8)):
        weak = s > 22.5 if unfiltered is None else (s > 22.5) | (unfiltered > 22.5)
        n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
        keep = np.zeros(n, bool)
        keep[lab[s > 45]] = True
        keep[0] = False
        got = _with_hysteresis(s, 45, 0.5, unfiltered)
        assert np.array_equal(got, keep[lab])
        assert got[110:112, 40:390].all()


def test_hysteresis_applies_by_the_belt_colour_saturation():
    """The gate (HSV S >= 0.5): the blue belt is coloured; the green (0.40, measured worse with it) and the
    world's grey belt (0.08) are not."""
    gate = SegmentationConfig().hysteresis_belt_saturation
    assert BeltModel(rgb=BELTS["blue"], source="parameter").saturation >= gate
    assert BeltModel(rgb=(70, 117, 83), source="parameter").saturation < gate
    assert BeltModel(rgb=(86, 93, 93), source="parameter").saturation < gate
    with pytest.raises(ValueError, match="hysteresis_ratio"):
        SegmentationConfig(hysteresis_ratio=0.0).validate()


def test_every_segmentation_parameter_reaches_the_segmentation_config():
    """A declared segmentation.* parameter that perception_config dropped would be accepted and then ignored
    (the node and bench_line --set would run the dataclass default): each one set to another valid value
    must change the built SegmentationConfig's field of the same name."""
    from grasp_fce_perception.learned_regions import DEFAULT_MODEL
    from grasp_fce_perception.perception_params import PARAMS, perception_config

    # the learned segmentation's parameters live beside SegmentationConfig (PerceptionConfig, its learned part)
    beside = {"segmentation.method": lambda c: c.segmenter, "segmentation.learned_splits": lambda c: c.learned_splits,
              "segmentation.learned_model": lambda c: c.learned.model}
    for spec in PARAMS:
        if not spec.name.startswith("segmentation."):
            continue
        field_name = spec.name.split(".", 1)[1]
        if spec.name == "segmentation.learned_model":
            value = str(DEFAULT_MODEL)          # a file that exists: perception_config loads it
        elif spec.choices:
            value = next(c for c in spec.choices if c != spec.default)
        elif isinstance(spec.default, bool):
            value = not spec.default
        elif isinstance(spec.default, int):
            value = spec.default + 2 if field_name == "median_ksize" else spec.default + 1
        else:
            value = (spec.default + spec.low) / 2.0 if spec.low is not None else spec.default / 2.0
        cfg = perception_config({spec.name: value})
        if spec.name in beside:
            got = beside[spec.name](cfg)
        elif field_name.startswith("learned_"):
            got = getattr(cfg.learned, field_name.removeprefix("learned_"))
        else:
            got = getattr(cfg.segmentation, field_name)
        assert got == value, f"{spec.name}={value!r} did not reach its config"
