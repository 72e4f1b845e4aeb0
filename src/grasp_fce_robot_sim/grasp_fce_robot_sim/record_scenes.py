"""record_scenes: write a rosbag2 bag of simulated stereo frames with their ground truth.

Why: users replay bags (bag_play, or `ros2 bag play` on a full ROS install)
into perception exactly as they would a recording from their own line. Each
conveyor batch is one world (family, seed, batch id); each frame of it is a
stereo pair (rgb8), the two CameraInfo messages and the SceneTruth, all with
the same stamp. With --picks-per-batch the highest free cluster is taken out
after each frame, so the next frame shows the rest (those resting on it fall).

    record_scenes -o out/scenes --batches 5 --family mixed --seed 1 \
        --resolution 1280x960 --storage mcap

Topics: /stereo/left/image_raw, /stereo/right/image_raw (sensor_msgs/Image),
/stereo/left/camera_info, /stereo/right/camera_info (sensor_msgs/CameraInfo),
/sim/ground_truth (grasp_fce_msgs/SceneTruth).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.stereo_camera_model import CameraModelError, StereoCameraModel
from grasp_fce_robot_sim.bags.bag_progress import batch_progress_line
from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, generate_batch, load_world_config
from grasp_fce_robot_sim.world.true_factors import ToolPose, load_gripper
from grasp_fce_robot_sim.world.world import World

if TYPE_CHECKING:
    from grasp_fce_robot_sim.bags.bag_writer import BagWriter

TOPIC_LEFT = "/stereo/left/image_raw"
TOPIC_RIGHT = "/stereo/right/image_raw"
TOPIC_LEFT_INFO = "/stereo/left/camera_info"
TOPIC_RIGHT_INFO = "/stereo/right/camera_info"
TOPIC_TRUTH = "/sim/ground_truth"
#: Default first stamp (s since the epoch): fixed so that a recording is reproducible.
DEFAULT_START_S = 1_700_000_000.0


def parse_resolution(text: str) -> tuple[int, int]:
    """argparse type for WIDTHxHEIGHT (16..8192 per side)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution {text!r} must look like 1280x960") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"resolution {w}x{h} out of range (16..8192 per side)")
    return w, h


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def _tool_pose(text: str) -> ToolPose:
    try:
        x, y, z, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"tool pose {text!r} must be x,y,z,yaw (m, m, m, rad)") from None
    return ToolPose(x, y, z, yaw)


def _srgb(text: str) -> tuple[float, float, float]:
    try:
        r, g, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"colour {text!r} must be R,G,B (0-255)") from None
    if not all(0.0 <= c <= 255.0 for c in (r, g, b)):
        raise argparse.ArgumentTypeError(f"colour {text!r}: components must be 0-255")
    return r, g, b


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="record_scenes",
        description="Render simulated conveyor batches of grape clusters into a rosbag2 bag "
        "(stereo images, camera info, ground truth).",
    )
    p.add_argument("-o", "--output", required=True, help="bag directory to create (must not exist)")
    p.add_argument("-n", "--batches", type=_positive_int, default=5, help="number of conveyor batches (default 5)")
    p.add_argument("--family", default="mixed", choices=sorted(FAMILIES), help="scene family (default mixed)")
    p.add_argument("--seed", type=int, default=1, help="random seed of the recording (default 1)")
    p.add_argument("--first-batch-id", type=_positive_int, default=1, help="batch id of the first batch (default 1)")
    p.add_argument("--clusters", type=int, default=None, help="clusters per batch (default: the family's range)")
    p.add_argument("--resolution", type=parse_resolution, default=None,
                   help="image size WxH (default: the camera file's, 1280x960)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    p.add_argument("--compress", action="store_true", help="zstd-compress MCAP chunks")
    p.add_argument("--flush-frames", type=_positive_int, default=1,
                   help="make the bag durable (sqlite3 commit, MCAP chunk, metadata.yaml counts) every N frames "
                   "(default 1: a kill or a full disk loses at most the frame being written)")
    p.add_argument("--flush-seconds", type=float, default=0.0,
                   help="also flush at the end of a frame when this many seconds passed since the last flush "
                   "(default 0: off)")
    p.add_argument("--picks-per-batch", type=int, default=0,
                   help="after each frame remove the highest free cluster and render again, this many times")
    p.add_argument("--period", type=float, default=3.0,
                   help="seconds between batches in the bag's time line (default 3.0, about one sorting cycle)")
    p.add_argument("--frame-interval", type=float, default=2.3,
                   help="seconds between frames of one batch (one pick cycle, default 2.3)")
    p.add_argument("--start-time", type=float, default=DEFAULT_START_S,
                   help=f"stamp of the first frame, s since the epoch (default {DEFAULT_START_S:.0f}, reproducible)")
    p.add_argument("--camera", default=None, help="camera parameter file (default config/camera.yaml)")
    p.add_argument("--world-config", default=None, help="world parameter file (default config/world.yaml)")
    p.add_argument("--gripper", default=None, help="gripper parameter file (default config/gripper.yaml)")
    p.add_argument("--tool-pose", type=_tool_pose, default=ToolPose(0.0, 0.0, 0.3, 0.0),
                   help="current tool pose x,y,z,yaw for the true e211 (default 0,0,0.3,0)")
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.add_argument("--no-shadows", action="store_true", help="no cast shadows")
    p.add_argument("--no-lighting-variation", action="store_true", help="same lamp for every batch")
    p.add_argument("--belt-colour", type=_srgb, default=RenderOptions.belt_srgb,
                   help="belt sRGB colour R,G,B (default: the world's belt_colour, grey = 62,72,70)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress lines (per frame on stdout, k/N and ETA per batch on stderr)")
    return p


def _pick_candidate(world: World) -> int | None:
    """The highest cluster that nothing rests on (what a careful sorter takes next)."""
    free = [cid for cid in world.clusters if not world.supported_by_me(cid)]
    if not free:
        return None
    return max(free, key=lambda cid: world.clusters[cid].top_z)


def record(options: argparse.Namespace) -> dict[str, int]:
    """Write the bag; returns message counts per topic."""
    from grasp_fce_robot_sim.bags.bag_io import BagError, BagWriter

    cam_path = options.camera or find_config("camera.yaml", "grasp_fce_robot_sim")
    camera = StereoCameraModel.load(cam_path) if cam_path else StereoCameraModel.default()
    world_cfg_path = options.world_config or find_config("world.yaml", "grasp_fce_robot_sim")
    world_cfg = load_world_config(world_cfg_path) if world_cfg_path else load_world_config(None)
    grip_path = options.gripper or find_config("gripper.yaml", "grasp_fce_robot_sim")
    gripper = load_gripper(grip_path)
    w, h = options.resolution or (camera.width, camera.height)
    render_opts = RenderOptions(width=w, height=h, noise=not options.no_noise, shadows=not options.no_shadows,
                                lighting_variation=not options.no_lighting_variation, belt_srgb=options.belt_colour)
    renderer = StereoRenderer(camera, render_opts)
    bag = BagWriter(options.output, storage=options.storage, compress=options.compress,
                    flush_messages=0, flush_seconds=0, flush_bytes=0)  # flushed here, at frame ends only
    try:
        _record_batches(options, bag, renderer, world_cfg, gripper)
    except BagError as exc:
        if bag.failure is None:
            raise
        frames = bag.counts.get(TOPIC_TRUTH, 0)
        text = f"{exc.problem} = {frames} complete frames"
        raise BagError(exc.path, text + (f"; {bag.unfinished}" if bag.unfinished else "")) from None
    return dict(bag.counts)


def _record_batches(options: argparse.Namespace, bag: BagWriter, renderer: StereoRenderer,
                    world_cfg: object, gripper: object) -> None:
    """Render and write every frame; flush every --flush-frames frames (and at the end)."""
    from rclpy.serialization import serialize_message

    from grasp_fce_robot_sim.world.truth_conversion import camera_info_msg, image_msg, scene_truth_msg

    cam = renderer.camera
    t0_ns = round(options.start_time * 1e9)
    frames_written = 0
    last_flush = started = time.monotonic()
    with bag:
        bag.add_topic(TOPIC_LEFT, "sensor_msgs/msg/Image", qos="sensor_driver")
        bag.add_topic(TOPIC_RIGHT, "sensor_msgs/msg/Image", qos="sensor_driver")
        bag.add_topic(TOPIC_LEFT_INFO, "sensor_msgs/msg/CameraInfo", qos="sensor_driver")
        bag.add_topic(TOPIC_RIGHT_INFO, "sensor_msgs/msg/CameraInfo", qos="sensor_driver")
        bag.add_topic(TOPIC_TRUTH, "grasp_fce_msgs/msg/SceneTruth", qos="transient_local")
        for k in range(options.batches):
            batch_id = options.first_batch_id + k
            world = generate_batch(options.family, options.seed, batch_id, options.clusters, world_cfg)
            frames = 1 + max(0, options.picks_per_batch)
            clusters = len(world)
            for f in range(frames):
                tic = time.perf_counter()
                stamp = t0_ns + round((k * options.period + f * options.frame_interval) * 1e9)
                frame = renderer.render(world, frame_index=f)
                gt = scene_ground_truth(world, gripper, cam, frame, options.tool_pose)
                bag.write(TOPIC_LEFT, stamp, serialize_message(image_msg(frame.left, stamp, cam.left.frame_id)))
                bag.write(TOPIC_RIGHT, stamp, serialize_message(image_msg(frame.right, stamp, cam.right.frame_id)))
                bag.write(TOPIC_LEFT_INFO, stamp, serialize_message(camera_info_msg(cam.left, stamp)))
                bag.write(TOPIC_RIGHT_INFO, stamp, serialize_message(camera_info_msg(cam.right, stamp)))
                bag.write(TOPIC_TRUTH, stamp, serialize_message(scene_truth_msg(gt, stamp)))
                frames_written += 1
                overdue = options.flush_seconds and time.monotonic() - last_flush >= options.flush_seconds
                if frames_written % options.flush_frames == 0 or overdue:
                    bag.flush()
                    last_flush = time.monotonic()
                if not options.quiet:
                    print(f"batch {batch_id} frame {f}: {len(world)} clusters, "
                          f"{time.perf_counter() - tic:.2f} s", flush=True)
                if f + 1 < frames:
                    pick = _pick_candidate(world)
                    if pick is None:
                        break
                    moved = world.remove(pick)
                    if not options.quiet and moved:
                        print(f"  picked {pick}; moved: {moved}", flush=True)
                    if not world.clusters:
                        break
            if not options.quiet:
                what = f"(batch id {batch_id}, {clusters} clusters, {frames_written} frames so far)"
                print(f"record_scenes: {batch_progress_line(k + 1, options.batches, time.monotonic() - started, what)}",
                      file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    parser = build_arg_parser()
    options = parser.parse_args(args)
    if options.period <= 0 or options.frame_interval <= 0:
        parser.error("--period and --frame-interval must be positive")
    if not options.flush_seconds >= 0:
        parser.error("--flush-seconds must be >= 0")
    if options.clusters is not None and not 1 <= options.clusters <= 30:
        parser.error(f"--clusters {options.clusters} out of range 1..30")
    from grasp_fce_robot_sim.bags.bag_io import BagError

    try:
        counts = record(options)
    except (BagError, CameraModelError, ValueError, OSError) as exc:
        print(f"record_scenes: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("record_scenes: interrupted; the bag was closed and stays readable", file=sys.stderr)
        return 130
    if not options.quiet:
        total = sum(counts.values())
        print(f"wrote {total} messages to {options.output} ({options.storage}): "
              + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
