"""Writing rosbag2 bags (MCAP by default, sqlite3 as an option), no rclpy.

The storage formats and metadata.yaml are written by rosbags' Writer, which
produces what rosbag2 Jazzy itself writes (metadata version 9, MCAP with
schemas / channels / chunk indexes / statistics, sqlite3 schema 4 with the
message_definitions table). This class adds what a recorder needs on top:
messages arrive as CDR bytes from rclpy.serialization.serialize_message, type
definitions and RIHS01 hashes come from the installed .msg files (so the
project's own grasp_fce_msgs types are self-describing in the bag), QoS is
named by the presets of docs/interfaces.md, and every misuse is a BagError
naming the bag and the topic.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.rosbag2 import WriterError as RosbagsWriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_msgdefs import MessageDefinitions, MsgdefError
from grasp_fce_robot_sim.bags.bag_qos import QOS_PRESETS, QosProfile

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
RECORDED_BY = "grasp_fce_robot_sim.bags.bag_writer"


def normalize_msgtype(msgtype: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type' (the form rosbag2 records)."""
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg" and parts[0] and parts[2]:
        return msgtype
    raise ValueError(f"message type {msgtype!r} is not of the form package/msg/Type")


def _qos_time(ns: int | None) -> QosTime:
    if ns is None:  # RMW_DURATION_INFINITE, as Jazzy writes "no limit"
        return QosTime(9223372036, 854775807)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def to_rosbags_qos(profile: QosProfile) -> Qos:
    """Our QosProfile as rosbags' Qos (for the storage file and metadata.yaml)."""
    return Qos(
        QosHistory[profile.history.upper()],
        profile.depth,
        QosReliability[profile.reliability.upper()],
        QosDurability[profile.durability.upper()],
        _qos_time(profile.deadline_ns),
        _qos_time(profile.lifespan_ns),
        QosLiveliness[profile.liveliness.upper()],
        _qos_time(profile.liveliness_lease_ns),
        profile.avoid_ros_namespace_conventions,
    )


class BagWriter:
    """A new bag directory `path` (must not exist); use as a context manager.

    `storage` is "mcap" (default) or "sqlite3". `compress=True` zstd-compresses
    MCAP chunks (rosbag2's zstd storage preset; sqlite3 cannot). `version` is
    the metadata version, 9 as Jazzy writes (8 for Iron readers). The bag is
    finalised (footer, index, metadata.yaml) by close(), also when the `with`
    block ends with an exception, so an interrupted recording stays readable.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, compress: bool = False, version: int = 9) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(self.path, f"storage {storage!r} is not supported; use one of {sorted(STORAGES)}")
        if version not in (8, 9):
            raise BagError(self.path, f"metadata version {version} cannot be written; use 8 or 9")
        if compress and storage != "mcap":
            raise BagError(self.path, "compress=True needs MCAP storage (sqlite3 has no chunk compression)")
        if self.path.exists():
            raise BagError(self.path, "exists already; a bag is never overwritten, choose a new path")
        self.storage = storage
        self._writer: RosbagsWriter | None = RosbagsWriter(self.path, version=version, storage_plugin=STORAGES[storage])
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.set_custom_data("recorded_by", RECORDED_BY)
        self._definitions = MessageDefinitions()
        self._connections: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.bytes_written = 0
        try:
            self._writer.open()
        except (RosbagsWriterError, OSError) as exc:
            self._writer = None
            raise BagError(self.path, f"cannot create the bag: {exc}") from None

    def add_topic(self, name: str, msgtype: str, qos: str | QosProfile = "reliable") -> None:
        """Declare a topic before writing to it.

        `qos` is a preset ("reliable", "sensor_data", "transient_local", see
        docs/interfaces.md) or a QosProfile; it is stored as the publisher's
        offered QoS, which players use to replay the topic.
        """
        writer = self._open_writer()
        if not isinstance(name, str) or not name.startswith("/") or name.endswith("/") or " " in name:
            raise BagError(self.path, f"topic name {name!r} must be absolute, e.g. '/stereo/left/image_raw'")
        if name in self._connections:
            raise BagError(self.path, f"topic {name} was added already (type {self.types[name]})")
        try:
            full_type = normalize_msgtype(msgtype)
        except ValueError as exc:
            raise BagError(self.path, f"topic {name}: {exc}") from None
        if isinstance(qos, QosProfile):
            profile = qos
        elif qos in QOS_PRESETS:
            profile = QOS_PRESETS[qos]
        else:
            raise BagError(self.path, f"topic {name}: QoS {qos!r} is not one of {sorted(QOS_PRESETS)} or a QosProfile")
        try:
            msgdef, type_hash = self._definitions.definition(full_type)
        except MsgdefError as exc:
            raise BagError(self.path, f"topic {name}: {exc}") from None
        self._connections[name] = writer.add_connection(
            name, full_type, msgdef=msgdef, rihs01=type_hash, offered_qos_profiles=[to_rosbags_qos(profile)]
        )
        self.types[name] = full_type
        self.counts[name] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one message: CDR bytes (rclpy.serialization.serialize_message) at `timestamp_ns`."""
        writer = self._open_writer()
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(
                self.path, f"write to topic {topic!r}, which was not added (added: {sorted(self._connections)})"
            )
        if isinstance(timestamp_ns, bool) or not isinstance(timestamp_ns, int) or timestamp_ns < 0:
            raise BagError(self.path, f"topic {topic}: timestamp_ns must be an int >= 0, got {timestamp_ns!r}")
        if not isinstance(data, bytes | bytearray | memoryview):
            raise BagError(
                self.path, f"topic {topic}: data must be CDR bytes (serialize_message), got {type(data).__name__}"
            )
        if len(data) < 4:
            raise BagError(self.path, f"topic {topic}: {len(data)} bytes are too short for a CDR message")
        writer.write(connection, timestamp_ns, data)
        self.counts[topic] += 1
        self.bytes_written += len(data)

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml; idempotent."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except (RosbagsWriterError, OSError) as exc:
            raise BagError(self.path, f"finishing the bag failed: {exc}") from None

    def _open_writer(self) -> RosbagsWriter:
        if self._writer is None:
            raise BagError(self.path, "the bag is closed")
        return self._writer

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
