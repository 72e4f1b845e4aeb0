"""Reading any rosbag2 bag (sqlite3 or MCAP storage, metadata versions 1-9), no rclpy.

Why not simply ``rosbags.rosbag2.Reader(directory)``: rosbags 0.11.9 matches
every connection listed in metadata.yaml to the connection of the storage file
by *equality of the whole QoS list*, and drops connections that do not match,
without a word. Bags recorded by rosbag2 Foxy/Galactic (such as the ``talker``
samples) wrote "infinite" deadline/lifespan/lease as 0 s in metadata.yaml but as
2147483647 s / 4294967295 ns in the storage file, so nothing matches and
``messages()`` yields 0 of 20 messages. Reading one storage *file* with rosbags
works (that path has no matching step), so this module does the directory part
itself: metadata.yaml (or a reconstruction from the storage files when it is
missing), file-level zstd decompression, topics matched by name, all files
merged in timestamp order, message-level zstd decompression, and a check that
what was read agrees with what the metadata promises.
"""

from __future__ import annotations

import dataclasses
import heapq
import logging
import shutil
import sqlite3
import tempfile
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any, NamedTuple

from rosbags.rosbag2 import Reader as RosbagsFileReader
from rosbags.rosbag2 import ReaderError as RosbagsReaderError

from grasp_fce_common.parameter_file import ParameterFileError, parse_yaml_text
from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_mcap_chunks import DamagedChunk, McapChunkReader
from grasp_fce_robot_sim.bags.bag_qos import QosError, QosProfile, parse_offered_qos

try:  # the zstd rosbags itself uses
    from backports import zstd as _zstd

    def _zstd_decompress(data: bytes) -> bytes:
        return _zstd.decompress(data)

    def _zstd_copy(src: Path, dst: Path) -> None:
        with src.open("rb") as raw, _zstd.open(raw, "rb") as infile, dst.open("wb") as outfile:
            shutil.copyfileobj(infile, outfile, 1 << 20)

except ImportError:  # pragma: no cover - rosbags depends on backports.zstd
    import zstandard

    def _zstd_decompress(data: bytes) -> bytes:
        return zstandard.ZstdDecompressor().decompressobj().decompress(data)

    def _zstd_copy(src: Path, dst: Path) -> None:
        with src.open("rb") as infile, dst.open("wb") as outfile:
            zstandard.ZstdDecompressor().copy_stream(infile, outfile)


LOG = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}



def _one_line_yaml_error(exc: Exception) -> str:
    """PyYAML's message spans several lines (with a source excerpt); users get one line."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(exc).split())

class BagTopic(tuple):
    """One topic of a bag: a 3-tuple (msgtype, count, offered QoS list), so it unpacks as
    `msgtype, count, qos = bag.topics[name]`; `.serialization_format` and `.type_hash`
    (RIHS01, '' when the recorder wrote none) ride along as attributes."""

    serialization_format: str
    type_hash: str

    def __new__(
        cls, msgtype: str, count: int, qos: list[QosProfile], serialization_format: str = "cdr", type_hash: str = ""
    ) -> BagTopic:
        obj = super().__new__(cls, (msgtype, count, qos))
        obj.serialization_format = serialization_format
        obj.type_hash = type_hash
        return obj

    @property
    def msgtype(self) -> str:
        return self[0]

    @property
    def count(self) -> int:
        return self[1]

    @property
    def qos(self) -> list[QosProfile]:
        return self[2]

    def with_msgtype(self, msgtype: str) -> BagTopic:
        return BagTopic(msgtype, self.count, self.qos, self.serialization_format, self.type_hash)

    def __repr__(self) -> str:
        return (
            f"BagTopic(msgtype={self.msgtype!r}, count={self.count}, qos={self.qos!r}, "
            f"serialization_format={self.serialization_format!r}, type_hash={self.type_hash!r})"
        )


class BagMessage(NamedTuple):
    """One recorded message: unpacks as (topic, msgtype, timestamp_ns, data)."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


@dataclass
class _Storage:
    """One opened storage file and the topic name of each of its connections."""

    path: Path
    reader: Any  # rosbags.rosbag2.Reader opened on one file
    topic_by_conn_id: dict[int, str] = field(default_factory=dict)
    chunks: McapChunkReader | None = None  # indexed MCAP: messages read chunk by chunk, CRCs checked


def sniff_storage(path: Path) -> str | None:
    """'mcap' or 'sqlite3' from the file's magic bytes, or None."""
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise BagError(path, f"cannot read: {exc.strerror}") from None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite3"
    return None


def _as_int(value: Any, where: str, path: Path) -> int:
    try:
        if isinstance(value, bool):
            raise TypeError
        return int(value)
    except (TypeError, ValueError):
        raise BagError(path, f"metadata.yaml: {where} must be an integer, got {value!r}") from None


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_KINDS = {str: "a string", list: "a list", dict: "a mapping", object: "a value"}


def _field(mapping: dict, key: str, kind: type, meta: Path, where: str = "", default: Any = ...) -> Any:
    """mapping[key] if it is of `kind`; else a BagError naming the field (never a Python type error)."""
    if key not in mapping or mapping[key] is None:
        if default is not ...:
            return default
        raise BagError(meta, f"rosbag2 metadata lacks the field '{where}{key}'")
    value = mapping[key]
    if kind is not object and (not isinstance(value, kind) or isinstance(value, bool)):
        raise BagError(meta, f"'{where}{key}' must be {_KINDS[kind]}, got {_shown(value)}")
    return value


class BagReader:
    """An opened bag. Use `open_bag(path)`; close it (or use `with`) to release files.

    Attributes: `topics` (name -> BagTopic(msgtype, count, qos)), `start_ns`,
    `duration_ns`, `end_ns`, `message_count`, `storage_identifier`, `version`
    (metadata version; 0 when reconstructed), `files`, `warnings` (everything
    that did not add up, also logged).
    """

    def __init__(self, path: str | Path, on_warning: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self._on_warning = on_warning
        self.topics: dict[str, BagTopic] = {}
        self.start_ns = 0
        self.duration_ns = 0
        self.message_count = 0
        self.storage_identifier = ""
        self.version = 0
        self.compression_mode = ""
        self.files: list[Path] = []
        self.warnings: list[str] = []
        self.damaged_chunks: list[DamagedChunk] = []
        self._storages: list[_Storage] = []
        self._tmpdir: tempfile.TemporaryDirectory[str] | None = None
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- opening
    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        if self._on_warning is not None:
            self._on_warning(text)
        else:
            LOG.warning("%s: %s", self.path, text)

    def _open(self) -> None:
        path = self.path
        if not path.exists():
            raise BagError(path, "does not exist")
        if path.is_file() and path.name == "metadata.yaml":
            path = self.path = path.parent
        if path.is_file():
            storage = sniff_storage(path)
            if storage is None:
                raise BagError(path, "not a rosbag2 bag: neither an MCAP nor an SQLite (.db3) file")
            self._open_storages([path], storage)
            self._metadata_from_storage()
            return
        meta = path / "metadata.yaml"
        if meta.is_file():
            self._read_metadata(meta)
        else:
            files = sorted(p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file())
            if not files:
                raise BagError(path, "not a rosbag2 bag: no metadata.yaml and no .mcap or .db3 storage file inside")
            kinds = {STORAGE_SUFFIXES[p.suffix] for p in files}
            if len(kinds) > 1:
                raise BagError(path, f"no metadata.yaml, and storage files of mixed kinds: {sorted(kinds)}")
            self._open_storages(files, kinds.pop())
            self._metadata_from_storage()
            self._warn(
                "no metadata.yaml: topics, counts and times reconstructed from " + ", ".join(p.name for p in files)
            )

    def _read_metadata(self, meta: Path) -> None:
        bag = meta.parent
        try:
            text = meta.read_text(encoding="utf-8")
            doc = parse_yaml_text(text, "metadata.yaml")   # bounded, no anchors/aliases (an alias bomb hangs)
        except OSError as exc:
            raise BagError(meta, f"cannot read: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise BagError(meta, f"not valid YAML: {_one_line_yaml_error(exc)}") from None
        except ParameterFileError as exc:
            raise BagError(meta, str(exc).removeprefix("metadata.yaml: ")) from None
        if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
            raise BagError(meta, "not rosbag2 metadata: no 'rosbag2_bagfile_information' mapping")
        info = doc["rosbag2_bagfile_information"]
        self.version = _as_int(info.get("version", 1), "version", bag)
        storage = _field(info, "storage_identifier", str, meta)
        rel_paths = _field(info, "relative_file_paths", list, meta, default=[])
        for i, rel in enumerate(rel_paths):
            if not isinstance(rel, str) or not rel:
                raise BagError(meta, f"relative_file_paths[{i}] must be a file name, got {rel!r}")
        starting = _field(info, "starting_time", dict, meta)
        self.start_ns = _as_int(_field(starting, "nanoseconds_since_epoch", object, meta, "starting_time."),
                                "starting_time", bag)
        duration = _field(info, "duration", dict, meta)
        self.duration_ns = _as_int(_field(duration, "nanoseconds", object, meta, "duration."), "duration", bag)
        self.message_count = _as_int(info.get("message_count", 0), "message_count", bag)
        entries = _field(info, "topics_with_message_count", list, meta, default=[])
        if self.version > 9:
            self._warn(f"metadata version {self.version} is newer than 9, the newest this reader knows")
        if storage not in ("mcap", "sqlite3"):
            raise BagError(bag, f"storage plugin {storage!r} is not supported (mcap and sqlite3 are)")
        mode = _field(info, "compression_mode", str, meta, default="").lower()
        fmt = _field(info, "compression_format", str, meta, default="").lower()
        self.compression_mode = "" if mode == "none" else mode
        if self.compression_mode not in ("", "file", "message"):
            raise BagError(bag, f"compression mode {mode!r} is not known (file and message are)")
        if self.compression_mode and fmt != "zstd":
            raise BagError(bag, f"compression format {fmt!r} is not supported (zstd is)")

        for i, entry in enumerate(entries):
            where = f"topics_with_message_count[{i}]."
            if not isinstance(entry, dict):
                raise BagError(meta, f"{where[:-1]} must be a mapping, got {_shown(entry)}")
            tm = _field(entry, "topic_metadata", dict, meta, where)
            name = _field(tm, "name", str, meta, where + "topic_metadata.")
            msgtype = _field(tm, "type", str, meta, where + "topic_metadata.")
            count = _as_int(entry.get("message_count", 0), f"topics[{i}].message_count", bag)
            try:
                qos = parse_offered_qos(tm.get("offered_qos_profiles"), f"topic {name} offered_qos_profiles")
            except QosError as exc:
                raise BagError(meta, str(exc)) from None
            fmt_ser = _field(tm, "serialization_format", str, meta, where + "topic_metadata.", default="cdr")
            type_hash = tm.get("type_description_hash") or ""
            self.topics[name] = BagTopic(msgtype, count, qos, fmt_ser, str(type_hash))

        files: list[Path] = []
        for rel in rel_paths:
            # versions < 4 kept the bag dir in the path; nothing outside the bag directory is opened
            inside = not PurePath(rel).is_absolute() and ".." not in PurePath(rel).parts
            candidates = ([bag / rel] if inside else []) + [bag / PurePath(rel).name]
            found = next((c for c in candidates if c.is_file()), None)
            if found is None:
                raise BagError(bag, f"metadata.yaml lists storage file {rel!r}, which does not exist")
            files.append(found)
        if not files:
            raise BagError(meta, "metadata.yaml lists no storage files (relative_file_paths is empty)")
        if self.compression_mode == "file":
            files = self._decompress_files(files)
        self._open_storages(files, storage)
        self._check_against_storage()

    def _decompress_files(self, files: list[Path]) -> list[Path]:
        self._tmpdir = tempfile.TemporaryDirectory(prefix="bag_reader_")
        out = []
        for src in files:
            dst = Path(self._tmpdir.name) / (src.name[: -len(".zstd")] if src.name.endswith(".zstd") else src.name)
            try:
                _zstd_copy(src, dst)
            except Exception as exc:
                raise BagError(src, f"zstd decompression failed (file truncated or not zstd?): {exc}") from None
            out.append(dst)
        return out

    def _open_storages(self, files: list[Path], storage: str) -> None:
        for file in files:
            kind = sniff_storage(file)
            if kind is None:
                size = file.stat().st_size
                what = "is empty" if size == 0 else "is neither an MCAP nor an SQLite file"
                raise BagError(file, f"storage file {what}")
            if kind != storage:
                raise BagError(file, f"metadata says storage {storage!r} but the file is {kind}")
            if file.suffix not in STORAGE_SUFFIXES:
                raise BagError(file, f"storage file name must end in .mcap or .db3 (is {kind})")
            if kind == "sqlite3":
                self._finish_cut_sqlite(file)
            reader = RosbagsFileReader(file)
            try:
                reader.open()
            except (RosbagsReaderError, sqlite3.Error, OSError, ValueError, AssertionError) as exc:
                raise BagError(file, _damage_text(kind, exc)) from None
            except Exception as exc:  # apsw and decompressor errors have no common base
                raise BagError(file, _damage_text(kind, exc)) from None
            entry = _Storage(file, reader)
            entry.topic_by_conn_id = {c.id: c.topic for c in reader.connections}
            self._storages.append(entry)
            if kind == "mcap":
                chunks = McapChunkReader(file)
                if chunks.usable:
                    entry.chunks = chunks
                else:
                    chunks.close()
        self.storage_identifier = storage
        self.files = list(files)

    def _finish_cut_sqlite(self, file: Path) -> None:
        """A recording cut by SIGKILL leaves a hot rollback journal (or a WAL): let sqlite roll it back
        / check it in, as any read-write open would, so the file shows its last commit exactly."""
        leftovers = [p for p in (Path(f"{file}-journal"), Path(f"{file}-wal")) if p.is_file() and p.stat().st_size]
        if not leftovers:
            return
        try:
            conn = sqlite3.connect(file, timeout=0.5)
            try:
                conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
                if Path(f"{file}-wal").exists():
                    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            finally:
                conn.close()
        except sqlite3.OperationalError as exc:
            if "locked" in str(exc):
                raise BagError(file, "is being written by another process right now (it holds the sqlite lock "
                                     "while it writes); open it again after the recorder's next commit") from None
            raise BagError(file, f"the recording was cut off and its unfinished transaction cannot be "
                                 f"rolled back ({exc}); is the bag directory writable?") from None
        except sqlite3.Error as exc:
            raise BagError(file, f"the recording was cut off and its unfinished transaction cannot be "
                                 f"rolled back ({exc}); is the bag directory writable?") from None
        if Path(f"{file}-journal").is_file() and Path(f"{file}-journal").stat().st_size:
            # not hot: a writer holds it, the bag is being recorded right now
            self._warn(f"{file.name} is being written (an open transaction); reading what was committed so far")
            return
        self._warn(
            f"{file.name}: the recording was cut off during a write ({', '.join(p.name for p in leftovers)} left); "
            "sqlite rolled the unfinished transaction back, the bag holds what was committed before"
        )

    def check_chunks(self) -> list[DamagedChunk]:
        """Read and check every MCAP chunk once (what --info does); the damaged ones, also warned about."""
        intact = 0
        for st in self._storages:
            if st.chunks is not None:
                damaged, good = st.chunks.check()
                intact += good
                for damage in damaged:
                    self._note_damage(damage)
            else:
                intact += sum(c.msgcount for c in st.reader.connections)
        self._settle_unknown_loss(intact)
        return list(self.damaged_chunks)

    def _settle_unknown_loss(self, read_total: int) -> None:
        """A chunk whose message index is damaged too holds an unknown number of messages; when it
        is the only such chunk, that number is what the bag's counts say minus what was read."""
        unknown = [d for d in self.damaged_chunks if d.messages is None]
        if len(unknown) != 1:
            return
        missing = sum(t.count for t in self.topics.values()) - read_total - self.skipped_messages
        if missing >= 0:
            i = self.damaged_chunks.index(unknown[0])
            self.damaged_chunks[i] = dataclasses.replace(unknown[0], messages=missing)

    def _note_damage(self, damage: DamagedChunk) -> None:
        if any(d.file == damage.file and d.offset == damage.offset for d in self.damaged_chunks):
            return
        self.damaged_chunks.append(damage)
        self._warn(damage.describe())

    @property
    def skipped_messages(self) -> int:
        """Messages lost in damaged chunks found so far (those whose count is known)."""
        return sum(d.messages or 0 for d in self.damaged_chunks)

    def _storage_counts(self) -> Counter[str]:
        counts: Counter[str] = Counter()
        for st in self._storages:
            for conn in st.reader.connections:
                counts[conn.topic] += conn.msgcount
        return counts

    def _metadata_from_storage(self) -> None:
        """Topics, counts and times from the storage files alone (no metadata.yaml)."""
        counts = self._storage_counts()
        for st in self._storages:
            for conn in st.reader.connections:
                if conn.topic in self.topics:
                    continue
                qos = [_from_rosbags_qos(q) for q in conn.ext.offered_qos_profiles]
                self.topics[conn.topic] = BagTopic(
                    conn.msgtype, counts[conn.topic], qos, conn.ext.serialization_format, conn.digest or ""
                )
        starts = [st.reader.start_time for st in self._storages if st.reader.message_count]
        ends = [st.reader.end_time for st in self._storages if st.reader.message_count]
        self.message_count = sum(counts.values())
        self.start_ns = min(starts) if starts else 0
        self.duration_ns = (max(ends) - 1 - self.start_ns) if ends else 0
        self.version = 0

    def _check_against_storage(self) -> None:
        """Say where metadata.yaml and the storage files disagree (never silently)."""
        counts = self._storage_counts()
        stored_types: dict[str, str] = {}
        for st in self._storages:
            for conn in st.reader.connections:
                stored_types.setdefault(conn.topic, conn.msgtype)
        for name, topic in self.topics.items():
            if name in stored_types and stored_types[name] != topic.msgtype:
                self._warn(
                    f"topic {name}: metadata.yaml says type {topic.msgtype}, "
                    f"the storage file says {stored_types[name]}; using the storage file's"
                )
                self.topics[name] = topic.with_msgtype(stored_types[name])
            if counts.get(name, 0) != topic.count:
                self._warn(
                    f"topic {name}: metadata.yaml says {topic.count} messages, "
                    f"the storage files hold {counts.get(name, 0)}"
                )
        for name in stored_types.keys() - self.topics.keys():
            self._warn(f"topic {name} is in the storage files but not in metadata.yaml; reading it too")
            conn = next(c for st in self._storages for c in st.reader.connections if c.topic == name)
            qos = [_from_rosbags_qos(q) for q in conn.ext.offered_qos_profiles]
            self.topics[name] = BagTopic(conn.msgtype, counts[name], qos, conn.ext.serialization_format)
        total = sum(counts.values())
        if total != self.message_count:
            self._warn(f"metadata.yaml says {self.message_count} messages in all, the storage files hold {total}")

    # ---------------------------------------------------------------- reading
    @property
    def end_ns(self) -> int:
        """Timestamp of the last message (start + duration)."""
        return self.start_ns + self.duration_ns

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages (topic, msgtype, timestamp_ns, CDR bytes) in timestamp order.

        `topics` selects topic names (all when None); `start_ns` skips messages
        recorded before that absolute time. After a complete pass the number of
        messages read per topic is compared with the bag's count; a difference
        is reported in `warnings`.
        """
        if not self._storages:
            raise BagError(self.path, "reader is closed")
        wanted = set(self.topics) if topics is None else set(topics)
        if unknown := wanted - self.topics.keys():
            raise BagError(self.path, f"no topic {sorted(unknown)} in this bag; it holds {sorted(self.topics)}")
        sources = [self._file_messages(st, wanted, start_ns) for st in self._storages]
        merged = sources[0] if len(sources) == 1 else heapq.merge(*sources, key=lambda m: m.timestamp_ns)
        seen: Counter[str] = Counter()
        for message in merged:
            seen[message.topic] += 1
            yield message
        if start_ns is None or start_ns <= self.start_ns:
            if wanted == set(self.topics):
                self._settle_unknown_loss(sum(seen.values()))
            for name in sorted(wanted):
                expected = self.topics[name].count
                if seen[name] != expected:
                    self._warn(f"topic {name}: read {seen[name]} messages, the bag says {expected}")

    def _file_messages(self, st: _Storage, wanted: set[str], start_ns: int | None) -> Iterator[BagMessage]:
        conns = [c for c in st.reader.connections if c.topic in wanted]
        if not conns:
            return
        message_compressed = self.compression_mode == "message"
        if st.chunks is not None:
            by_channel = {cid: ch.topic for cid, ch in st.chunks.channels.items() if ch.topic in wanted}
            messages = (
                (by_channel[cid], timestamp, data)
                for cid, timestamp, data in st.chunks.messages(set(by_channel), start_ns, self._note_damage)
            )
        else:
            messages = ((c.topic, stamp, data) for c, stamp, data in st.reader.messages(conns, start=start_ns))
        try:
            for topic, timestamp, data in messages:
                if message_compressed:
                    data = _zstd_decompress(data)
                yield BagMessage(topic, self.topics[topic].msgtype, timestamp, bytes(data))
        except BagError:
            raise
        except Exception as exc:  # damaged chunk / page part way through the file
            raise BagError(st.path, f"damaged part way through: {_damage_text(self.storage_identifier, exc)}") from None

    def close(self) -> None:
        """Close the storage files and remove decompressed copies."""
        for st in self._storages:
            try:
                st.reader.close()
                if st.chunks is not None:
                    st.chunks.close()
            except Exception as exc:  # closing must not hide the error that got us here
                LOG.debug("closing %s: %s", st.path, exc)
        self._storages = []
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def summary(self) -> str:
        """Multi-line text like `ros2 bag info`."""
        lines = [
            f"Files:             {', '.join(p.name for p in self.files)}",
            f"Storage id:        {self.storage_identifier}  (metadata version {self.version or 'none'})",
            f"Duration:          {self.duration_ns / 1e9:.3f} s",
            f"Start:             {self.start_ns} ns",
            f"Messages:          {self.message_count}",
            "Topic information:",
        ]
        for name, t in sorted(self.topics.items()):
            lines.append(f"  Topic: {name} | Type: {t.msgtype} | Count: {t.count} | QoS offers: {len(t.qos)}")
        return "\n".join(lines)


def _from_rosbags_qos(q: Any) -> QosProfile:
    from grasp_fce_robot_sim.bags.bag_qos import qos_from_dict

    return qos_from_dict(
        {
            "history": q.history.name.lower(),
            "depth": q.depth,
            "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": {"sec": q.deadline.sec, "nsec": q.deadline.nsec},
            "lifespan": {"sec": q.lifespan.sec, "nsec": q.lifespan.nsec},
            "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": {
                "sec": q.liveliness_lease_duration.sec,
                "nsec": q.liveliness_lease_duration.nsec,
            },
            "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
        }
    )


def _damage_text(kind: str, exc: BaseException) -> str:
    if isinstance(exc, RosbagsReaderError | sqlite3.Error | OSError | BagError):
        text = str(exc) or type(exc).__name__
    else:  # a storage library tripping over bad bytes (TypeError from ord(b''), struct.error, ...)
        text = "a record is cut short or its bytes make no sense"
    if kind == "mcap":
        return (
            f"MCAP storage file is truncated or damaged ({text}); a recording that was cut off "
            "has no footer and summary: `python -m grasp_fce_robot_sim.bags.bag_recover BAG NEW_BAG` "
            "rescues the complete part"
        )
    return f"SQLite storage file is truncated or damaged ({text})"


def open_bag(path: str | Path, on_warning: Callable[[str], None] | None = None) -> BagReader:
    """Open a bag directory, its metadata.yaml, or a single .mcap/.db3 file. Raises BagError.

    Warnings (counts that disagree, reconstructed metadata) are collected in
    `.warnings` and passed to `on_warning` (default: the `logging` module).
    """
    return BagReader(path, on_warning)
