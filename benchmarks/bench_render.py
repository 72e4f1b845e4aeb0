"""Rendering time per stereo pair at a few resolutions (prints the figures; docs/world.md records them).

    python benchmarks/bench_render.py [--repeats 5] [--family mixed] [--clusters 12]

Times: world generation, one stereo pair (both images, label, depth) with the
right view in a second thread (the default) and in one thread, a new batch per
pair (lamp and belt position change: nothing cached but the rig), the pair
without shadows/AO/noise, and the ground truth (true factors) per batch.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import generate_batch
from grasp_fce_robot_sim.world.true_factors import ToolPose, load_gripper

REPO = Path(__file__).resolve().parents[1]


def _median_time(fn, repeats):
    """(median wall, best wall) in s; the CPU time of the last call goes to _median_time.cpu."""
    times, cpu = [], []
    for _ in range(repeats):
        c = time.process_time()
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    _median_time.cpu = statistics.median(cpu)
    return statistics.median(times), min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--family", default="position_constraints")
    ap.add_argument("--clusters", type=int, default=12)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--resolutions", default="640x480,1280x960,1920x1440")
    opts = ap.parse_args()
    camera = StereoCameraModel.load(REPO / "config" / "camera.yaml")
    gripper = load_gripper(REPO / "config" / "gripper.yaml")

    med, best = _median_time(lambda: generate_batch(opts.family, opts.seed, 1, opts.clusters), opts.repeats)
    world = generate_batch(opts.family, opts.seed, 1, opts.clusters)
    n_berries = sum(c.berry_count for c in world.clusters.values())
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"scene: family {opts.family}, {len(world)} clusters, {n_berries} berries; load average {load}")
    print(f"generate_batch: median {med * 1000:.0f} ms (best {best * 1000:.0f} ms)")
    batches = [generate_batch(opts.family, opts.seed, b, opts.clusters) for b in range(2, 2 + opts.repeats)]
    for res in opts.resolutions.split(","):
        w, h = (int(x) for x in res.split("x"))
        full = StereoRenderer(camera, RenderOptions(width=w, height=h))
        seq = StereoRenderer(camera, RenderOptions(width=w, height=h, parallel_views=False))
        bare = StereoRenderer(camera, RenderOptions(width=w, height=h, shadows=False, ambient_occlusion=False,
                                                    noise=False))
        for r in (full, seq, bare):
            r.render(world)  # warm caches (belt texture, per-pixel rays, this batch's lamp terms)
        m_full, b_full = _median_time(lambda r=full: r.render(world), opts.repeats)
        c_full = _median_time.cpu
        m_seq, b_seq = _median_time(lambda r=seq: r.render(world), opts.repeats)
        c_seq = _median_time.cpu
        fresh = iter(batches)
        m_new, b_new = _median_time(lambda r=full, it=fresh: r.render(next(it)), opts.repeats)
        c_new = _median_time.cpu
        m_bare, b_bare = _median_time(lambda r=bare: r.render(world), opts.repeats)
        c_bare = _median_time.cpu
        print(f"{w}x{h}: stereo pair {m_full * 1000:.0f} ms median wall (best {b_full * 1000:.0f}, "
              f"CPU {c_full * 1000:.0f}); one thread {m_seq * 1000:.0f} ms (best {b_seq * 1000:.0f}, "
              f"CPU {c_seq * 1000:.0f}); new batch each pair {m_new * 1000:.0f} ms (best {b_new * 1000:.0f}, "
              f"CPU {c_new * 1000:.0f}); no shadows/AO/noise {m_bare * 1000:.0f} ms (best {b_bare * 1000:.0f}, "
              f"CPU {c_bare * 1000:.0f})")
    renderer = StereoRenderer(camera)
    frame = renderer.render(world)
    med, best = _median_time(lambda: scene_ground_truth(world, gripper, renderer.camera, frame, ToolPose()),
                             opts.repeats)
    print(f"ground truth (16 true factors x {len(world)} clusters): median {med * 1000:.0f} ms "
          f"(best {best * 1000:.0f} ms)")


if __name__ == "__main__":
    main()
