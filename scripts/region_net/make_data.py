#!/usr/bin/env python3
"""Training scenes for the region net: rendered piles, the net's input as perception builds it, true labels.

Usage (in the project's environment, `. scripts/setup_env.sh`):
    python scripts/region_net/make_data.py --out DIR [--start 0] [--count 640]
    python scripts/region_net/make_data.py --out DIR --frames FRAMES_DIR

Scene i is family FAMILIES[i % 8] (position_constraints three times in eight: the stacked piles are the
hard case), belt BELTS[i % 5], seed 1000 + i, batch 1 + i % 3: seeds no benchmark of this project uses
(they use 1-113), so the benchmarks measure the net on piles it has not seen. Each scene is one .npz with
`x` (learned_regions.net_input of the rectified left image, its stereo heights and the belt model's
foreground, float16) and `label` (the renderer's true visible cluster ids at the input's resolution, the
pixel at the centre of each 4 x 4 block). Scenes already in DIR are skipped, so two processes can fill
one DIR with disjoint --start ranges.

--frames FRAMES_DIR converts the line's own frames instead: the .npz files `benchmarks/bench_line.py
--save-frames` writes (the rendered pair and its true labels, every frame of a closed-loop run, so the
piles as picks leave them: fewer clusters, some moved by the re-settling). Each becomes one example
named `line_<frame file name>`, built the same way.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FAMILIES = ["position_constraints", "cluster_features", "position_constraints", "mixed", "stalk_features",
            "position_constraints", "cluster_features", "robot_pose"]
BELTS = ["grey", "green", "blue", "white", "grey"]


def scene(i: int) -> tuple[str, str, int, int]:
    """(family, belt, seed, batch) of training scene i."""
    return FAMILIES[i % len(FAMILIES)], BELTS[i % len(BELTS)], 1000 + i, 1 + i % 3


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--count", type=int, default=640)
    p.add_argument("--frames", type=Path, default=None, metavar="DIR",
                   help="convert bench_line.py --save-frames frames from DIR instead of rendering scenes")
    a = p.parse_args()
    from grasp_fce_perception.cluster_segmentation import segment_clusters
    from grasp_fce_perception.learned_regions import INPUT_SIZE, net_input
    from grasp_fce_perception.pipeline import (
        PerceptionConfig,
        _pixel_configs,
        _Scale,
        learned_input_heights,
        rectify_pair,
        resolve_belt,
    )
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    cam = StereoCameraModel.load(ROOT / "config" / "camera.yaml")
    cfg = PerceptionConfig()
    seg_cfg, _, _ = _pixel_configs(cfg, _Scale(cam))
    step = cam.width // INPUT_SIZE[0]

    def example(left: np.ndarray, right: np.ndarray, true_label: np.ndarray) -> dict | None:
        """The net's input as perception builds it and the true labels at its resolution (None: no region)."""
        left, right = rectify_pair(left, right, cam)
        seg = segment_clusters(left, seg_cfg, resolve_belt(left, cfg, None))
        if not seg.regions:
            return None
        x, _ = net_input(left, learned_input_heights(left, right, cam, cfg, seg.regions), seg.foreground)
        label = true_label[step // 2::step, step // 2::step][:INPUT_SIZE[1], :INPUT_SIZE[0]]
        return {"x": x.astype(np.float16), "label": label}

    a.out.mkdir(parents=True, exist_ok=True)
    if a.frames is not None:
        files = sorted(a.frames.glob("*.npz"))
        if not files:
            print(f"make_data.py: {a.frames} holds no .npz frames (bench_line.py --save-frames writes them)",
                  file=sys.stderr)
            return 2
        for f in files:
            path = a.out / f"line_{f.name}"
            if path.exists():
                continue
            d = np.load(f)
            ex = example(d["left"], d["right"], d["label"])
            if ex is not None:
                np.savez_compressed(path, **ex, family=d["family"], seed=d["seed"], belt=d["belt"],
                                    batch=d["batch"], frame=d["frame"])
        print(f"{len(files)} line frames of {a.frames} in {a.out}")
        return 0
    renderer = StereoRenderer(cam)
    for i in range(a.start, a.start + a.count):
        path = a.out / f"{i:04d}.npz"
        if path.exists():
            continue
        t = time.perf_counter()
        family, belt, seed, batch = scene(i)
        frame = renderer.render(generate_batch(family, seed, batch, config={"belt_colour": belt}))
        ex = example(frame.left, frame.right, frame.label_left)
        if ex is None:
            continue
        np.savez_compressed(path, **ex, family=family, belt=belt, seed=seed, batch=batch)
        print(f"{i} {family} {belt} seed {seed} batch {batch}: {time.perf_counter() - t:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
