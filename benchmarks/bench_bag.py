"""Bag write and read throughput (MB/s) for image-sized messages, both storages.

    . scripts/setup_env.sh && python benchmarks/bench_bag.py [--frames 20] [--width 1280 --height 960]

Writes `frames` stereo pairs of rgb8 sensor_msgs/Image (serialized once by
rclpy; the bag API takes CDR bytes, so serialization is not what is timed)
plus a camera_info and a SceneTruth per frame, then reads everything back
and checks the bytes. MB = 10^6 bytes of message payload. Prints one line per
storage and mode; the best of `--repeat` runs is reported (the machine is shared).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

from grasp_fce_robot_sim.bags.bag_io import BagWriter, open_bag


def _payloads(width: int, height: int) -> dict[str, bytes]:
    from sensor_msgs.msg import CameraInfo, Image

    from grasp_fce_msgs.msg import SceneTruth

    rng = np.random.default_rng(0)
    out = {}
    for side in ("left", "right"):
        img = Image(height=height, width=width, encoding="rgb8", step=width * 3)
        # noise-like content: the realistic worst case for compression, and the same for both storages
        img.data = rng.integers(0, 256, width * height * 3, dtype=np.uint8).tobytes()
        out[f"/stereo/{side}/image_raw"] = serialize_message(img)
        out[f"/stereo/{side}/camera_info"] = serialize_message(CameraInfo(width=width, height=height))
    out["/sim/ground_truth"] = serialize_message(SceneTruth(batch_id=1, family="bench"))
    return out


TYPES = {
    "/stereo/left/image_raw": ("sensor_msgs/msg/Image", "sensor_data"),
    "/stereo/right/image_raw": ("sensor_msgs/msg/Image", "sensor_data"),
    "/stereo/left/camera_info": ("sensor_msgs/msg/CameraInfo", "sensor_data"),
    "/stereo/right/camera_info": ("sensor_msgs/msg/CameraInfo", "sensor_data"),
    "/sim/ground_truth": ("grasp_fce_msgs/msg/SceneTruth", "transient_local"),
}


def bench(storage: str, frames: int, payloads: dict[str, bytes], root: Path, compress: bool, run: int) -> tuple:
    path = root / f"{storage}{'_zstd' if compress else ''}_{run}"
    total = sum(len(d) for d in payloads.values()) * frames
    t0 = time.perf_counter()
    with BagWriter(path, storage, compress=compress) as bag:
        for topic, (msgtype, qos) in TYPES.items():
            bag.add_topic(topic, msgtype, qos=qos)
        for i in range(frames):
            for topic, data in payloads.items():
                bag.write(topic, 1_700_000_000_000_000_000 + i * 100_000_000, data)
    t_write = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in path.iterdir())
    t0 = time.perf_counter()
    n = 0
    read_bytes = 0
    with open_bag(path) as bag:
        for topic, _type, _stamp, data in bag.messages():
            n += 1
            read_bytes += len(data)
            if topic == "/stereo/left/image_raw" and n < 10:
                assert data == payloads[topic], "image bytes differ"
    t_read = time.perf_counter() - t0
    assert n == frames * len(payloads) and read_bytes == total
    return total / t_write / 1e6, total / t_read / 1e6, total / 1e6, size / 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=960)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    payloads = _payloads(a.width, a.height)
    image_mb = len(payloads["/stereo/left/image_raw"]) / 1e6
    print(f"{a.frames} stereo frames of {a.width}x{a.height} rgb8 ({image_mb:.2f} MB per image), best of {a.repeat}")
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as tmp:
        for storage, compress in (("mcap", False), ("sqlite3", False), ("mcap", True)):
            results = [bench(storage, a.frames, payloads, Path(tmp), compress, r) for r in range(a.repeat)]
            write = max(r[0] for r in results)
            read = max(r[1] for r in results)
            label = storage + (" (zstd chunks)" if compress else "")
            print(
                f"{label:20s} write {write:7.1f} MB/s  read {read:7.1f} MB/s  "
                f"payload {results[0][2]:.1f} MB, on disk {results[0][3]:.1f} MB"
            )


if __name__ == "__main__":
    main()
