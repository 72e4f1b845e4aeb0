"""Writing rosbag2 bags (MCAP by default, sqlite3 as an option) that survive being cut, no rclpy.

What a recorder needs on top of a storage format: messages arrive as CDR
bytes from rclpy.serialization.serialize_message; type definitions and RIHS01
hashes come from the installed .msg files (so the project's own grasp_fce_msgs
types are self-describing in the bag); QoS is named by the presets of
docs/interfaces.md; every misuse is a BagError naming the bag and the topic.

And what a recording needs to survive SIGKILL or a full disk (issue 12): the
messages are made durable in flushes (an MCAP chunk with its CRC, an sqlite3
commit) - after every `flush()` call (record_scenes calls it once per frame),
every `flush_messages` messages and every `flush_seconds` seconds - and
metadata.yaml is rewritten with the true counts after each flush. A write
error ends in one BagError saying how much the bag keeps; the storage file is
cut back to the last flush, so the bag holds exactly what was flushed before.
"""

from __future__ import annotations

import contextlib
import sqlite3
import time
from pathlib import Path
from types import TracebackType

from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_mcap_storage import McapStorage
from grasp_fce_robot_sim.bags.bag_metadata_file import (
    TopicRecord,
    bagfile_information,
    information_text,
    storage_qos_text,
    write_metadata_file,
)
from grasp_fce_robot_sim.bags.bag_msgdefs import MessageDefinitions, MsgdefError
from grasp_fce_robot_sim.bags.bag_qos import QOS_PRESETS, QosProfile
from grasp_fce_robot_sim.bags.bag_sqlite_storage import SqliteStorage

STORAGES = ("mcap", "sqlite3")
RECORDED_BY = "grasp_fce_robot_sim.bags.bag_writer"
#: Buffered bytes that force a flush whatever the policy (bounds an MCAP chunk held in memory).
MAX_PENDING_BYTES = 2**30
#: Smallest CDR message: the 4-byte encapsulation header plus at least one byte (rosidl gives
#: even an empty message a uint8 member), so 4 bytes or fewer cannot be a message.
MIN_CDR_BYTES = 5


def normalize_msgtype(msgtype: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type' (the form rosbag2 records)."""
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg" and parts[0] and parts[2]:
        return msgtype
    raise ValueError(f"message type {msgtype!r} is not of the form package/msg/Type")


def _write_error_text(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.strerror:
        text = exc.strerror
    return text


class BagWriter:
    """A new bag directory `path` (must not exist); use as a context manager.

    `storage` is "mcap" (default) or "sqlite3". `compress=True` zstd-compresses
    MCAP chunks (rosbag2's zstd storage preset; sqlite3 cannot). `version` is
    the metadata version, 9 as Jazzy writes (8 for Iron readers). Durability:
    `flush()` makes everything written so far durable; in addition every
    `flush_messages` messages (0 = off) and every `flush_seconds` s of wall time
    (0 = off; checked at each write) and every `flush_bytes` bytes (0 = off; an
    MCAP chunk is one flush, so this bounds chunk size; 1 GiB is the hard cap).
    close() flushes and finalises (MCAP
    footer and index, metadata.yaml), also when the `with` block ends with an
    exception.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        *,
        compress: bool = False,
        version: int = 9,
        flush_messages: int = 0,
        flush_seconds: float = 1.0,
        flush_bytes: int = 8 * 2**20,
    ) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(self.path, f"storage {storage!r} is not supported; use one of {sorted(STORAGES)}")
        if version not in (8, 9):
            raise BagError(self.path, f"metadata version {version} cannot be written; use 8 or 9")
        if compress and storage != "mcap":
            raise BagError(self.path, "compress=True needs MCAP storage (sqlite3 has no chunk compression)")
        if isinstance(flush_messages, bool) or not isinstance(flush_messages, int) or flush_messages < 0:
            raise BagError(self.path, f"flush_messages must be an int >= 0, got {flush_messages!r}")
        if not isinstance(flush_seconds, int | float) or not flush_seconds >= 0:
            raise BagError(self.path, f"flush_seconds must be >= 0, got {flush_seconds!r}")
        if isinstance(flush_bytes, bool) or not isinstance(flush_bytes, int) or flush_bytes < 0:
            raise BagError(self.path, f"flush_bytes must be an int >= 0, got {flush_bytes!r}")
        if self.path.exists():
            raise BagError(self.path, "exists already; a bag is never overwritten, choose a new path")
        self.storage = storage
        self.version = version
        self.compress = compress
        self.flush_messages = flush_messages
        self.flush_seconds = float(flush_seconds)
        self.flush_bytes = flush_bytes
        self._definitions = MessageDefinitions()
        self._topics: dict[str, TopicRecord] = {}
        self._channel_ids: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}  # messages durable in the bag (as of the last flush)
        self._pending_counts: dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_times: tuple[int, int] | None = None
        self._times: tuple[int, int] | None = None
        self.bytes_written = 0
        self.flushes = 0
        self.failure: str | None = None
        self.unfinished: str | None = None  # after a failure: why the storage file could not be finished
        self._last_flush = time.monotonic()
        try:
            self.path.mkdir(parents=True)
            file = self.path / f"{self.path.name}.{'mcap' if storage == 'mcap' else 'db3'}"
            self._store: McapStorage | SqliteStorage | None = (
                McapStorage(file, compress) if storage == "mcap" else SqliteStorage(file)
            )
            self._file = file
            self._write_metadata()
        except (OSError, sqlite3.Error) as exc:
            self._store = None
            raise BagError(self.path, f"cannot create the bag: {_write_error_text(exc)}") from None

    # ------------------------------------------------------------- recording
    def add_topic(self, name: str, msgtype: str, qos: str | QosProfile = "reliable") -> None:
        """Declare a topic before writing to it.

        `qos` is a preset ("reliable", "sensor_data", "transient_local", see
        docs/interfaces.md) or a QosProfile; it is stored as the publisher's
        offered QoS, which players use to replay the topic.
        """
        store = self._open_store()
        if not isinstance(name, str) or not name.startswith("/") or name.endswith("/") or " " in name:
            raise BagError(self.path, f"topic name {name!r} must be absolute, e.g. '/stereo/left/image_raw'")
        if name in self._topics:
            raise BagError(self.path, f"topic {name} was added already (type {self.types[name]})")
        try:
            full_type = normalize_msgtype(msgtype)
        except ValueError as exc:
            raise BagError(self.path, f"topic {name}: {exc}") from None
        if isinstance(qos, QosProfile):
            profile = qos
        elif isinstance(qos, str) and qos in QOS_PRESETS:
            profile = QOS_PRESETS[qos]
        else:
            raise BagError(self.path, f"topic {name}: QoS {qos!r} is not one of {sorted(QOS_PRESETS)} or a QosProfile")
        try:
            msgdef, type_hash = self._definitions.definition(full_type)
        except MsgdefError as exc:
            raise BagError(self.path, f"topic {name}: {exc}") from None
        channel_id = len(self._topics) + 1
        try:
            self.flush()  # a channel record goes after the messages already buffered
            store.add_channel(channel_id, name, full_type, msgdef, type_hash, storage_qos_text(profile, self.version))
        except (OSError, sqlite3.Error) as exc:
            raise self._fail(exc) from None
        self._topics[name] = TopicRecord(name, full_type, profile, type_hash)
        self._channel_ids[name] = channel_id
        self.types[name] = full_type
        self.counts[name] = 0
        self._pending_counts[name] = 0
        self._write_metadata()

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one message: CDR bytes (rclpy.serialization.serialize_message) at `timestamp_ns`."""
        store = self._open_store()
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            raise BagError(self.path, f"write to topic {topic!r}, which was not added (added: {sorted(self._topics)})")
        if isinstance(timestamp_ns, bool) or not isinstance(timestamp_ns, int) or timestamp_ns < 0:
            raise BagError(self.path, f"topic {topic}: timestamp_ns must be an int >= 0, got {timestamp_ns!r}")
        if not isinstance(data, bytes | bytearray | memoryview):
            raise BagError(
                self.path, f"topic {topic}: data must be CDR bytes (serialize_message), got {type(data).__name__}"
            )
        if len(data) < MIN_CDR_BYTES:
            raise BagError(self.path, f"topic {topic}: {len(data)} bytes are too short for a CDR message")
        try:
            store.write(channel_id, timestamp_ns, data)
        except (OSError, sqlite3.Error) as exc:
            raise self._fail(exc) from None
        self._pending_counts[topic] += 1
        self._pending_bytes += len(data)
        lo, hi = self._pending_times or (timestamp_ns, timestamp_ns)
        self._pending_times = (min(lo, timestamp_ns), max(hi, timestamp_ns))
        due = (
            (self.flush_messages and store.pending >= self.flush_messages)
            or (self.flush_seconds and time.monotonic() - self._last_flush >= self.flush_seconds)
            or (self.flush_bytes and self._pending_bytes >= self.flush_bytes)
            or self._pending_bytes >= MAX_PENDING_BYTES
        )
        if due:
            self.flush()

    def flush(self) -> None:
        """Make every message written so far durable (one MCAP chunk / one sqlite3 commit) and
        rewrite metadata.yaml with the counts. A write error raises BagError saying what the bag keeps."""
        store = self._open_store()
        self._last_flush = time.monotonic()
        if not store.pending:
            return
        try:
            store.flush()
        except (OSError, sqlite3.Error) as exc:
            raise self._fail(exc) from None
        for topic, n in self._pending_counts.items():
            self.counts[topic] += n
            self._pending_counts[topic] = 0
        self.bytes_written += self._pending_bytes
        self._pending_bytes = 0
        if self._pending_times is not None:
            lo, hi = self._times or self._pending_times
            self._times = (min(lo, self._pending_times[0]), max(hi, self._pending_times[1]))
        self._pending_times = None
        self.flushes += 1
        try:
            self._write_metadata()
        except OSError as exc:  # the storage holds the messages; the old metadata.yaml undercounts them
            raise self._fail(exc, what="rewriting metadata.yaml") from None

    @property
    def message_count(self) -> int:
        """Messages durable in the bag (as of the last flush)."""
        return sum(self.counts.values())

    # --------------------------------------------------------------- closing
    def close(self) -> None:
        """Flush, finish the storage file (MCAP summary and footer, sqlite3 metadata row) and
        write metadata.yaml; idempotent. After a write error it finishes what it can, quietly
        (the error was raised already)."""
        store = self._store
        if store is None:
            return
        try:
            if self.failure is None:
                self.flush()
        finally:
            failed = self.failure is not None  # also when that last flush failed
            self._store = None
            try:
                store.discard_pending()
                info = self._information()
                store.close(information_text(info))
                write_metadata_file(self.path, info)
            except (OSError, sqlite3.Error) as exc:
                store.truncate_to_good_end()
                store.release()
                self.unfinished = f"{self._file.name} could not be finished ({_write_error_text(exc)})"
                if self.storage == "mcap":
                    self.unfinished += (": its index is missing, `python -m grasp_fce_robot_sim.bags.bag_recover "
                                        f"{self.path} NEW_BAG` rebuilds it")
                if not failed:
                    raise self._fail(exc, what="finishing the bag") from None

    def _fail(self, exc: BaseException, what: str = "writing") -> BagError:
        """Cut the storage back to the last flush, keep metadata.yaml true, say what the bag keeps."""
        store = self._store
        if store is not None:
            store.discard_pending()
            store.truncate_to_good_end()
        for topic in self._pending_counts:
            self._pending_counts[topic] = 0
        self._pending_bytes, self._pending_times = 0, None
        with contextlib.suppress(OSError):  # else the previous metadata.yaml stays, true at the last flush
            self._write_metadata()
        self.failure = (
            f"{what} failed ({_write_error_text(exc)}; disk full or a file-size limit?); "
            f"the bag keeps the {self.message_count} messages flushed before it"
        )
        return BagError(self.path, self.failure)

    def _information(self) -> dict:
        lo, hi = self._times or (0, 0)
        return bagfile_information(
            version=self.version,
            storage=self.storage,
            file_name=self._file.name,
            topics=list(self._topics.values()),
            counts=self.counts,
            start_ns=lo,
            end_ns=hi,
            custom_data={"recorded_by": RECORDED_BY},
        )

    def _write_metadata(self) -> None:
        write_metadata_file(self.path, self._information())

    def _open_store(self) -> McapStorage | SqliteStorage:
        if self._store is None:
            after = f" after an error: {self.failure}" if self.failure else ""
            raise BagError(self.path, "the bag is closed" + after)
        if self.failure is not None:
            raise BagError(self.path, f"the bag stopped recording: {self.failure}")
        return self._store

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None and self.failure is None and self._store is not None:
            with contextlib.suppress(BagError):  # the exception that ended the block is the one to report
                self.close()
            return
        self.close()
