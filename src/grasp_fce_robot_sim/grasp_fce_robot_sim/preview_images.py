"""Write rendered stereo pairs and their ground truth as PNG files, for a person to look at.

Why: the world is the project's only source of truth about accuracy (issue 4), so people must be
able to see what perception is given, and to regenerate the pictures of docs/images/ after the
world generator or the renderer changes. The set written, per call:

  pair_<family>.png            left | right, one per scene family (downscaled to --preview-width)
  left_mixed_full.png          the left image of the mixed family at the rendered resolution
  truth_label_depth_mixed.png  label image (one colour per cluster) | depth image (viridis)
  pick_before_after.png        left image before | after picking a cluster another one rests on

    python -m grasp_fce_robot_sim.preview_images OUT_DIR [--seed 3] [--resolution 1280x960]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.record_scenes import parse_resolution
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoFrame, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, generate_batch
from grasp_fce_robot_sim.world.world import World

GAP_PX = 6  # white gap between the two halves of a side-by-side picture


def side_by_side(left: np.ndarray, right: np.ndarray, width: int) -> np.ndarray:
    """Two RGB images scaled to `width` each (aspect kept), with a white gap between them."""
    h = max(1, round(left.shape[0] * width / left.shape[1]))
    a = cv2.resize(left, (width, h), interpolation=cv2.INTER_AREA)
    b = cv2.resize(right, (width, h), interpolation=cv2.INTER_AREA)
    gap = np.full((h, GAP_PX, 3), 255, np.uint8)
    return np.concatenate([a, gap, b], axis=1)


def label_colours(label: np.ndarray) -> np.ndarray:
    """RGB picture of a label image: belt black, each cluster id a fixed colour (golden-angle hues)."""
    ids = np.arange(int(label.max()) + 1)
    hue = ((ids * 137.508) % 360.0 / 2.0).astype(np.uint8)  # OpenCV hue is 0..179
    hsv = np.stack([hue, np.full_like(hue, 150), np.full_like(hue, 235)], axis=1)[None]
    lut = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]
    lut[0] = 0
    return lut[label]


def depth_colours(depth: np.ndarray) -> np.ndarray:
    """RGB picture of a depth image (viridis, nearest = brightest), scaled to its own range."""
    finite = np.isfinite(depth)
    near, far = (float(depth[finite].min()), float(depth[finite].max())) if finite.any() else (0.0, 1.0)
    norm = np.where(finite, (far - depth) / max(far - near, 1e-9), 0.0)
    grey = np.clip(norm * 255.0, 0, 255).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)


def supporting_cluster(world: World) -> int | None:
    """A cluster another one rests on (the lowest such), or None when nothing is stacked."""
    for cid in world.stacking_order():
        if world.supported_by_me(cid):
            return cid
    return None


def _write(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write the PNG")


def write_previews(out_dir: Path, seed: int = 3, resolution: tuple[int, int] | None = None,
                   preview_width: int = 640, camera: StereoCameraModel | None = None) -> list[Path]:
    """Render one batch per family and write the PNG set above into `out_dir`; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = camera or StereoCameraModel.default()
    w, h = resolution if resolution else (None, None)
    renderer = StereoRenderer(cam, RenderOptions(width=w, height=h))
    written: list[Path] = []
    frames: dict[str, tuple[World, StereoFrame]] = {}
    for family in FAMILIES:
        world = generate_batch(family, seed, 1)
        frame = renderer.render(world)
        frames[family] = (world, frame)
        path = out_dir / f"pair_{family}.png"
        _write(path, side_by_side(frame.left, frame.right, preview_width))
        written.append(path)
    world, frame = frames["mixed"]
    path = out_dir / "left_mixed_full.png"
    _write(path, frame.left)
    written.append(path)
    path = out_dir / "truth_label_depth_mixed.png"
    _write(path, side_by_side(label_colours(frame.label_left), depth_colours(frame.depth_left), preview_width))
    written.append(path)
    # A pick that makes something fall: the first family (by the article's group order) that stacks.
    for family in ("position_constraints", "cluster_features", "mixed", *FAMILIES):
        world, before = frames[family]
        cid = supporting_cluster(world)
        if cid is not None:
            world.remove(cid)
            after = renderer.render(world, frame_index=1)
            path = out_dir / "pick_before_after.png"
            _write(path, side_by_side(before.left, after.left, preview_width))
            written.append(path)
            break
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="preview_images", description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir", type=Path, help="directory for the PNG files (created; files of the same "
                                                   "name are replaced)")
    parser.add_argument("--seed", type=int, default=3, help="world seed (batch 1 of each family)")
    parser.add_argument("--resolution", type=parse_resolution, default=None,
                        help="render resolution WxH (default: the camera's, 1280x960)")
    parser.add_argument("--preview-width", type=int, default=640, help="width of each half of a pair picture")
    args = parser.parse_args(argv)
    if args.preview_width < 16:
        parser.error("--preview-width must be >= 16")
    try:
        paths = write_previews(args.out_dir, args.seed, args.resolution, args.preview_width)
    except OSError as exc:
        print(f"preview_images: error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {len(paths)} PNG files to {args.out_dir}: {', '.join(p.name for p in paths)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
