"""Rewrite the build-machine include paths baked into the ROS wheels' CMake files.

The ros-jazzy-* wheels export CMake targets whose include directories name the
interpreter of the machine that built them (/opt/python/cp311-cp311/...).
CMake refuses such targets ("includes non-existent path"), so the paths are
replaced by this interpreter's. Idempotent: a second run changes nothing.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def main() -> int:
    prefix = Path(sys.prefix)
    replacements = {
        BUILD_NUMPY_INCLUDE: numpy.get_include(),
        BUILD_PY_INCLUDE: sysconfig.get_paths()["include"],
    }
    changed = 0
    for path in (prefix / "share").rglob("*.cmake"):
        text = path.read_text(errors="surrogateescape")
        new = text
        for old, repl in replacements.items():
            new = new.replace(old, repl)
        if new != text:
            path.write_text(new, errors="surrogateescape")
            changed += 1
    print(f"fix_wheel_cmake_paths: {changed} CMake file(s) rewritten under {prefix / 'share'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
