"""Message definitions and type hashes for the bags this project writes.

rosbag2 (Iron and later) stores, per type, the full ``ros2msg`` definition
text with its dependencies (the MCAP schema / sqlite3 message_definitions
table) and the RIHS01 type description hash. Tools such as Foxglove and
``ros2 bag info`` use them; readers without the type installed can decode with
them. We take the definitions from the *installed* .msg files (ament index),
or from this repository's src/ when a package is not installed, so custom
grasp_fce_msgs types get the same definition the nodes were built from; the
hash comes from the installed rosidl ``.json`` type description when present
(authoritative) and is otherwise computed by rosbags (same algorithm).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError

SRC_DIR = Path(__file__).resolve().parents[3]  # <repo>/src when run from the source tree


class MsgdefError(LookupError):
    """A message type whose definition cannot be found."""


def _share_dirs(package: str) -> list[Path]:
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        with contextlib.suppress(PackageNotFoundError):
            dirs.append(Path(get_package_share_directory(package)))
    except ImportError:  # plain Python without ROS: fall back to AMENT_PREFIX_PATH by hand
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
            if prefix:
                dirs.append(Path(prefix) / "share" / package)
    dirs.append(SRC_DIR / package)
    return dirs


def _split(msgtype: str) -> tuple[str, str]:
    parts = msgtype.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise MsgdefError(f"message type {msgtype!r} is not of the form package/msg/Type")


def find_msg_file(msgtype: str) -> Path | None:
    """The .msg file of `msgtype` (installed share first, then src/), or None."""
    package, name = _split(msgtype)
    for share in _share_dirs(package):
        candidate = share / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


def installed_type_hash(msgtype: str) -> str | None:
    """RIHS01 hash from the installed rosidl type description (.json), if any."""
    package, name = _split(msgtype)
    full = f"{package}/msg/{name}"
    for share in _share_dirs(package):
        candidate = share / "msg" / f"{name}.json"
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            for entry in data.get("type_hashes", []):
                if entry.get("type_name") == full and str(entry.get("hash_string", "")).startswith("RIHS01_"):
                    return str(entry["hash_string"])
    return None


class MessageDefinitions:
    """Definition text + type hash per message type, loaded on demand."""

    def __init__(self) -> None:
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._loaded: set[str] = set()

    def _register_from_file(self, msgtype: str) -> bool:
        package, name = _split(msgtype)
        full = f"{package}/msg/{name}"
        path = find_msg_file(full)
        if path is None or full in self._loaded:
            return False
        self._store.register(get_types_from_msg(path.read_text(encoding="utf-8"), full))
        self._loaded.add(full)
        return True

    def definition(self, msgtype: str) -> tuple[str, str]:
        """(ros2msg definition with dependencies, RIHS01 hash) of `msgtype`.

        Types in rosbags' Jazzy store are used as they are unless an installed
        .msg exists for a type the store lacks; dependencies are loaded until
        the definition closes.
        """
        package, name = _split(msgtype)
        full = f"{package}/msg/{name}"
        if full not in self._store.fielddefs and not self._register_from_file(full):
            raise MsgdefError(
                f"no message definition for {full}: not in rosbags' Jazzy types and no "
                f"{package}/msg/{name}.msg installed (ament index) or under {SRC_DIR}"
            )
        for _ in range(100):  # load missing dependencies one by one
            try:
                text, _ = self._store.generate_msgdef(full, ros_version=2)
                computed = self._store.hash_rihs01(full)
                break
            except TypesysError as exc:
                missing = _missing_type(str(exc))
                if missing is None or not self._register_from_file(missing):
                    raise MsgdefError(f"definition of {full} is incomplete: {exc}") from exc
        else:  # pragma: no cover - a dependency cycle is impossible in rosidl
            raise MsgdefError(f"definition of {full} does not close")
        return text, installed_type_hash(full) or computed


def _missing_type(message: str) -> str | None:
    """Type name in a rosbags 'Type ... is unknown' error, if it is one."""
    for token in message.replace('"', " ").replace("'", " ").split():
        if token.count("/") in (1, 2) and token[0].isalpha():
            return token.strip(".,:")
    return None
