"""Left/right calibration image pairs from two globs or folders, or from a rosbag2 bag's stereo topics.

Why a module: the calibration must not depend on where the images come from,
and pairing errors (unequal counts, sizes, unreadable files, images without a
partner) must be told before any detection, naming the files.
"""

from __future__ import annotations

import glob
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".pnm", ".webp"}


class InputError(ValueError):
    """Calibration input that cannot be used (names the file, topic or count that is wrong)."""


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def image_files(pattern: str, what: str) -> list[Path]:
    """The image files of a folder or a glob, in natural order (left2 before left10)."""
    p = Path(pattern)
    if p.is_dir():
        files = [f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]
    else:
        files = [Path(f) for f in glob.glob(pattern) if Path(f).is_file()]
    if not files:
        raise InputError(f"{what} {pattern!r}: no image files (a folder, or a glob such as 'calib/left*.png')")
    return sorted(files, key=_natural_key)


def read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    return img[:, :, ::-1]


def file_pairs(left: str, right: str, what: str = "--left/--right") -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, left RGB, right RGB) pairs, the n-th left file with the n-th right file."""
    lf, rf = image_files(left, what.split("/")[0]), image_files(right, "--" + what.split("/--")[-1])
    if len(lf) != len(rf):
        raise InputError(f"{what}: {len(lf)} left and {len(rf)} right images do not pair (the n-th left file "
                         "in name order goes with the n-th right file)")
    pairs = []
    sizes: dict[tuple[int, int], str] = {}
    for a, b in zip(lf, rf, strict=True):
        li, ri = read_image(a), read_image(b)
        for path, img in ((a, li), (b, ri)):
            sizes.setdefault((img.shape[1], img.shape[0]), str(path))
        if len(sizes) > 1:
            (s1, f1), (s2, f2) = list(sizes.items())[:2]
            raise InputError(f"images of different sizes: {f1} is {s1[0]}x{s1[1]}, {f2} is {s2[0]}x{s2[1]}")
        pairs.append((f"{a.name}|{b.name}", li, ri))
    return pairs


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def bag_pairs(bag_dir: str, left_topic: str, right_topic: str, slop_s: float = 0.005, every: int = 1,
              on_warning: Callable[[str], None] = print) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Pairs from a rosbag2 bag: left and right images whose header stamps differ by at most `slop_s`."""
    # Imported here: perception must not need robot_sim (nor rclpy) unless a bag is read.
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CompressedImage, Image

    from grasp_fce_perception.image_conversion import ImageFormatError, image_to_rgb

    try:  # optional: the bag reader lives in grasp_fce_robot_sim, which depends on this package
        from grasp_fce_robot_sim.bags.bag_io import BagError, open_bag
    except ImportError:
        raise InputError("--bag needs the package grasp_fce_robot_sim (its rosbag2 reader); install it, or "
                         "give the images with --left/--right") from None

    types = {"sensor_msgs/msg/Image": Image, "sensor_msgs/msg/CompressedImage": CompressedImage}
    msgs: dict[str, list[tuple[int, np.ndarray]]] = {left_topic: [], right_topic: []}
    try:
        with open_bag(bag_dir, on_warning=on_warning) as bag:
            for topic in (left_topic, right_topic):
                if topic not in bag.topics:
                    raise InputError(f"--bag {bag_dir}: no topic {topic} (topics: {', '.join(sorted(bag.topics))}; "
                                     "--left-topic/--right-topic)")
                if bag.topics[topic].msgtype not in types:
                    raise InputError(f"--bag {bag_dir}: {topic} holds {bag.topics[topic].msgtype}, expected "
                                     "sensor_msgs/msg/Image or CompressedImage")
            for m in bag.messages([left_topic, right_topic]):
                try:
                    msg = deserialize_message(m.data, types[bag.topics[m.topic].msgtype])
                    if isinstance(msg, CompressedImage):
                        bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
                        if bgr is None:
                            raise ImageFormatError(f"compressed image ({msg.format!r}) cannot be decoded")
                        rgb = bgr[:, :, ::-1].copy()
                    else:
                        rgb = image_to_rgb(msg)
                except ImageFormatError as exc:
                    raise InputError(f"--bag {bag_dir}: {m.topic} at {m.timestamp_ns} ns: {exc}") from exc
                msgs[m.topic].append((_stamp_ns(msg), rgb))
    except BagError as exc:
        raise InputError(f"--bag {bag_dir}: {exc}") from exc
    return _pair_by_stamp(msgs[left_topic], msgs[right_topic], slop_s, every, left_topic, right_topic, on_warning)


def _pair_by_stamp(left: list[tuple[int, np.ndarray]], right: list[tuple[int, np.ndarray]], slop_s: float,
                   every: int, left_topic: str, right_topic: str,
                   on_warning: Callable[[str], None] = print) -> list[tuple[str, np.ndarray, np.ndarray]]:
    if not left or not right:
        raise InputError(f"bag: {len(left)} images on {left_topic}, {len(right)} on {right_topic}: nothing to pair")
    right_stamps = np.array([s for s, _ in right], dtype=np.int64)
    used: set[int] = set()
    pairs = []
    for stamp, img in sorted(left, key=lambda x: x[0]):
        j = int(np.argmin(np.abs(right_stamps - stamp)))
        if abs(int(right_stamps[j]) - stamp) <= slop_s * 1e9 and j not in used:
            used.add(j)
            pairs.append((f"t={stamp / 1e9:.6f}", img, right[j][1]))
    unpaired = (len(left) - len(pairs), len(right) - len(pairs))
    if not pairs:
        raise InputError(f"bag: no left image on {left_topic} has a right image on {right_topic} within "
                         f"{slop_s} s (--slop)")
    if any(unpaired):
        on_warning(f"bag: {unpaired[0]} left and {unpaired[1]} right images have no partner within {slop_s} s: "
                   "skipped")
    return pairs[::max(1, every)]

