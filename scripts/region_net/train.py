#!/usr/bin/env python3
"""Train the region net on make_data.py's scenes and export it as ONNX for learned_regions.py.

Usage (PyTorch is a development dependency only: `pip install -r scripts/region_net/requirements.txt`
in a separate venv with the project's requirements; the shipped model was trained on 2 CPU cores):
    python scripts/region_net/train.py --data DIR [DIR ...] --out region_net.onnx [--iters 5000] [--width 16]
        [--seed 0]
The shipped model: `--data FIRST LINE_A LINE_B --iters 6000`, FIRST from make_data.py, LINE_A and LINE_B from
make_data.py --frames on line_frames.sh's OUT/a and OUT/b (docs/perception.md, "Twenty-seventh round").

Targets, at the input's resolution (learned_regions.py explains the formulation): a Gaussian
(sigma --sigma px) at each true cluster's visible centroid, the heat map's target, learned with a binary
cross-entropy weighted 1.3 on foreground and 0.3 on the belt; and each foreground pixel's vector to its
cluster's centroid / OFFSET_SCALE, learned with an L1 loss on the foreground. Clusters with fewer than 40
input pixels are belt. Training crops of 128 x 128 are centred near a random foreground pixel, flipped and
transposed at random (the offsets with them), with the colour channels scaled by 0.8-1.2 each. AdamW, learning
rate 3e-3 on a cosine to 0, batches of 8. The first tenth of each --data directory's scenes (by file name)
is held out and its offset error printed every 200 steps, per directory (first frames from make_data.py,
line frames from make_data.py --frames).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812  (the PyTorch convention)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from net import RegionNet

OFFSET_SCALE = 50.0          # learned_regions.OFFSET_SCALE (not imported: this runs without the ROS venv)
MIN_CLUSTER_PX = 40


def targets(label: np.ndarray, sigma: float) -> np.ndarray:
    """(4, h, w): foreground, centre heat, dx, dy (to the cluster's visible centroid, / OFFSET_SCALE)."""
    lab = label.astype(np.int64)
    lab = np.where((np.bincount(lab.ravel()) < MIN_CLUSTER_PX)[lab], 0, lab)
    h, w = lab.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    heat = np.zeros((h, w), np.float32)
    dx = np.zeros((h, w), np.float32)
    dy = np.zeros((h, w), np.float32)
    for i in np.unique(lab):
        if i == 0:
            continue
        m = lab == i
        cy, cx = yy[m].mean(), xx[m].mean()
        heat = np.maximum(heat, np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * sigma ** 2)))
        dx[m] = (cx - xx[m]) / OFFSET_SCALE
        dy[m] = (cy - yy[m]) / OFFSET_SCALE
    return np.stack([(lab > 0).astype(np.float32), heat, dx, dy])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, nargs="+", required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--iters", type=int, default=5000)
    p.add_argument("--width", type=int, default=16)
    p.add_argument("--sigma", type=float, default=6.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    train_x, train_y, held = [], [], []
    for directory in a.data:
        files = sorted(directory.glob("*.npz"))
        if len(files) < 10:
            print(f"train.py: {directory} holds {len(files)} scenes; make_data.py makes them", file=sys.stderr)
            return 2
        xs, ys = [], []
        for f in files:
            d = np.load(f)
            xs.append(d["x"].astype(np.float32))
            ys.append(targets(d["label"], a.sigma))
        n_val = max(len(xs) // 10, 4)
        held.append((directory.name, np.stack(xs[:n_val]), np.stack(ys[:n_val])))
        train_x += xs[n_val:]
        train_y += ys[n_val:]
    X, Y = np.stack(train_x), np.stack(train_y)
    fg_pixels = [np.nonzero(y[0] > 0) for y in Y]
    print(f"{len(X)} training scenes, held out: {', '.join(f'{n} {len(x)}' for n, x, _ in held)}", flush=True)
    net = RegionNet(width=a.width)
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    rng = np.random.default_rng(a.seed)
    batch, crop = 8, 128
    _, _, H, W = X.shape
    t0 = time.time()
    for it in range(a.iters):
        for g in opt.param_groups:
            g["lr"] = 3e-3 * 0.5 * (1 + math.cos(math.pi * it / a.iters))
        xb, yb = [], []
        for _ in range(batch):
            k = int(rng.integers(len(X)))
            fy, fx = fg_pixels[k]
            j = int(rng.integers(len(fy))) if len(fy) else 0
            cy = int(fy[j]) if len(fy) else H // 2
            cx = int(fx[j]) if len(fx) else W // 2
            y0 = int(np.clip(cy - crop // 2 + rng.integers(-20, 21), 0, H - crop))
            x0 = int(np.clip(cx - crop // 2 + rng.integers(-20, 21), 0, W - crop))
            x = X[k][:, y0:y0 + crop, x0:x0 + crop].copy()
            y = Y[k][:, y0:y0 + crop, x0:x0 + crop].copy()
            x[:3] *= rng.uniform(0.8, 1.2, (3, 1, 1)).astype(np.float32)
            if rng.random() < 0.5:                       # mirror left-right: dx changes sign
                x, y = x[:, :, ::-1], y[:, :, ::-1] * np.array([1, 1, -1, 1], np.float32)[:, None, None]
            if rng.random() < 0.5:                       # mirror up-down: dy changes sign
                x, y = x[:, ::-1], y[:, ::-1] * np.array([1, 1, 1, -1], np.float32)[:, None, None]
            if rng.random() < 0.5:                       # transpose: dx and dy swap
                x, y = x.transpose(0, 2, 1), y[[0, 1, 3, 2]].transpose(0, 2, 1)
            xb.append(np.ascontiguousarray(x))
            yb.append(np.ascontiguousarray(y))
        xt, yt = torch.from_numpy(np.stack(xb)), torch.from_numpy(np.stack(yb))
        net.train()
        out = net(xt)
        fg = yt[:, 0]
        heat_loss = (F.binary_cross_entropy_with_logits(out[:, 0], yt[:, 1], reduction="none") * (0.3 + fg)).mean()
        offset_loss = ((out[:, 1:] - yt[:, 2:]).abs().sum(1) * fg).sum() / fg.sum().clamp(min=1)
        loss = heat_loss + offset_loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        if it % 200 == 0 or it == a.iters - 1:
            net.eval()
            errs = []
            for name, xv, yv in held:
                with torch.no_grad():
                    pv = net(torch.from_numpy(xv)).numpy()
                fgv = yv[:, 0] > 0
                errs.append(f"{name} {np.abs(pv[:, 1:] - yv[:, 2:]).sum(1)[fgv].mean() * OFFSET_SCALE:.2f}")
            print(f"step {it}: loss {loss.item():.4f}, held-out offset error (px) {', '.join(errs)}, "
                  f"{time.time() - t0:.0f} s", flush=True)
    net.eval()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(net, torch.zeros(1, X.shape[1], H, W), str(a.out), dynamo=False, opset_version=13,
                      input_names=["x"], output_names=["heat_offsets"])
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
