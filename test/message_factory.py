"""Messages for the DDS tests: any ROS message filled with pseudo-random, exactly representable
field values, and a stereo set (Image + CameraInfo of both cameras) from two images and a rig.

Used by the interface round-trip tests (a message whose every field differs from its default
shows a field lost or truncated on the way through DDS) and by the perception topic tests.
"""

from __future__ import annotations

import importlib
import random
import re

_INT_RANGES = {
    "int8": (-128, 127), "uint8": (0, 255), "int16": (-32768, 32767), "uint16": (0, 65535),
    "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1),
    "byte": (0, 255), "char": (0, 255), "octet": (0, 255),
}


def message_class(type_name: str) -> type:
    """`pkg/Name` or `pkg/msg/Name` -> the Python message class."""
    parts = type_name.split("/")
    pkg, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _value(type_str: str, rnd: random.Random) -> object:
    seq = re.fullmatch(r"sequence<(.+?)(?:, \d+)?>", type_str)
    if seq:
        return [_value(seq.group(1), rnd) for _ in range(rnd.randint(1, 4))]
    arr = re.fullmatch(r"(.+)\[(\d+)\]", type_str)
    if arr:
        return [_value(arr.group(1), rnd) for _ in range(int(arr.group(2)))]
    if type_str in ("double", "float"):
        # exact in float32 too, and never 0.0 (the default, which would hide a lost field)
        return rnd.choice((-1, 1)) * rnd.randint(1, 4000) / 8.0
    if type_str == "boolean":
        return True
    if type_str in _INT_RANGES:
        lo, hi = _INT_RANGES[type_str]
        if type_str in ("byte", "octet"):
            return bytes([rnd.randint(1, hi)])
        if type_str == "char":
            return rnd.randint(65, 90)
        return rnd.randint(max(lo, -1000), min(hi, 100000)) or 1
    if type_str.startswith("string") or type_str.startswith("wstring"):
        return f"v{rnd.randint(0, 10**6)}"
    return filled_message(message_class(type_str), rnd)


def filled_message(cls: type, rnd: random.Random | None = None) -> object:
    """An instance of `cls` with every field set to a non-default value."""
    rnd = rnd or random.Random(7)
    msg = cls()
    for field, type_str in cls.get_fields_and_field_types().items():
        setattr(msg, field, _value(type_str, rnd))
    return msg


def stereo_messages(left, right, rig, sec: int) -> list:
    """[left Image, left CameraInfo, right Image, right CameraInfo] of one stereo set stamped `sec`,
    the camera infos from `rig` (a StereoCameraModel), frames stereo_left/right_optical."""
    from sensor_msgs.msg import CameraInfo, Image

    from grasp_fce_perception.image_conversion import fill_image

    out = []
    for img, cam, frame in ((left, rig.left, "stereo_left_optical"), (right, rig.right, "stereo_right_optical")):
        im = fill_image(Image(), img)
        im.header.frame_id = frame
        im.header.stamp.sec = sec
        info = CameraInfo()
        d = cam.to_camera_info_dict()
        info.header = im.header
        info.width, info.height, info.distortion_model = d["width"], d["height"], d["distortion_model"]
        info.d, info.k, info.r, info.p = d["d"], d["k"], d["r"], d["p"]
        out += [im, info]
    return out
