"""The MCAP storage file of a bag being written: one CRC-checked chunk per flush.

Why not rosbags' or the mcap package's writer: rosbags writes every chunk CRC
as 0 (so no reader can tell a damaged chunk) and buffers 1 MiB chunks with no
way to say "this frame is complete"; neither can take back a half-written
chunk after a write error. Here the pending messages live in memory until
flush(), which writes one chunk (with its uncompressed-data CRC32) and its
message indexes in a single write; the file offset after the last complete
flush is remembered. A write error truncates the file back to that offset, so
the file holds exactly the complete chunks, and close() then writes the
summary (schemas, channels, statistics, chunk indexes) and footer. SIGKILL
leaves every flushed chunk intact behind a missing footer, which bag_recover
rescues. The records are the `mcap` package's (mcap.records), so the layout
is the reference one; the profile and the 'rosbag2' metadata record are what
rosbag2's MCAP plugin writes.
"""

from __future__ import annotations

import contextlib
import os
import struct
import zlib
from collections import defaultdict
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from grasp_fce_robot_sim.bags.bag_metadata_file import ROS_DISTRO

MCAP_MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "grasp_fce_robot_sim.bags.bag_writer"


def _zstd_compress(data: bytes) -> bytes:
    try:
        from backports import zstd
    except ImportError:  # pragma: no cover - rosbags depends on backports.zstd
        import zstandard

        return zstandard.compress(data)
    return zstd.compress(data)


class McapStorage:
    """A new .mcap file; write() buffers, flush() makes the buffered messages one durable chunk."""

    def __init__(self, path: Path, compress: bool = False) -> None:
        self.path = path
        self.compression = "zstd" if compress else ""
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = defaultdict(int)
        self._pending: list[Message] = []
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0
        builder = RecordBuilder()
        Header(profile="ros2", library=LIBRARY).write(builder)
        self.good_end = 0  # file offset after the last complete write
        self._append(MCAP_MAGIC + builder.end())

    # ---------------------------------------------------------------- records
    def _append(self, data: bytes) -> None:
        """Write `data` at good_end in full, or truncate back to good_end and raise OSError."""
        view = memoryview(data)
        offset = self.good_end
        try:
            while view:
                n = os.pwrite(self._fd, view, offset)
                view, offset = view[n:], offset + n
        except OSError:
            self.truncate_to_good_end()
            raise
        self.good_end = offset

    def truncate_to_good_end(self) -> None:
        """Drop whatever a failed write left after the last complete record (best effort)."""
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, self.good_end)

    def add_channel(
        self, channel_id: int, topic: str, msgtype: str, msgdef: str, type_hash: str, qos_text: str
    ) -> None:
        """Schema (the full ros2msg definition) and channel records, straight into the data section."""
        builder = RecordBuilder()
        schema = next((s for s in self._schemas.values() if s.name == msgtype), None)
        if schema is None:
            schema = Schema(id=len(self._schemas) + 1, name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self._schemas[schema.id] = schema
            schema.write(builder)
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding="cdr",
            schema_id=schema.id,
            metadata={"offered_qos_profiles": qos_text, "topic_type_hash": type_hash},
        )
        channel.write(builder)
        self._append(builder.end())
        self._channels[channel_id] = channel

    def write(self, channel_id: int, timestamp_ns: int, data: bytes) -> None:
        """Buffer one message until the next flush()."""
        self._pending.append(
            Message(
                channel_id=channel_id, sequence=0, log_time=timestamp_ns, publish_time=timestamp_ns, data=bytes(data)
            )
        )

    @property
    def pending(self) -> int:
        return len(self._pending)

    def discard_pending(self) -> None:
        self._pending.clear()

    def flush(self) -> None:
        """The buffered messages as one chunk (CRC32 of its data) plus message indexes, in one write."""
        if not self._pending:
            return
        chunk_builder = RecordBuilder()
        indexes: dict[int, MessageIndex] = {}
        for msg in self._pending:
            indexes.setdefault(msg.channel_id, MessageIndex(channel_id=msg.channel_id, records=[]))
            indexes[msg.channel_id].records.append((msg.log_time, chunk_builder.count))
            msg.write(chunk_builder)
        chunk_data = chunk_builder.end()
        compressed = _zstd_compress(chunk_data) if self.compression else chunk_data
        times = [m.log_time for m in self._pending]
        chunk = Chunk(
            compression=self.compression,
            data=compressed,
            message_start_time=min(times),
            message_end_time=max(times),
            uncompressed_crc=zlib.crc32(chunk_data),
            uncompressed_size=len(chunk_data),
        )
        builder = RecordBuilder()
        chunk_start = self.good_end
        chunk.write(builder)
        chunk_length = builder.count
        offsets = {}
        for cid, index in indexes.items():
            offsets[cid] = chunk_start + builder.count
            index.write(builder)
        self._append(builder.end())
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=self.good_end - chunk_start - chunk_length,
                compression=self.compression,
                compressed_size=len(compressed),
                uncompressed_size=len(chunk_data),
            )
        )
        if not self.message_count:
            self.start_ns = chunk.message_start_time
        self.start_ns = min(self.start_ns, chunk.message_start_time)
        self.end_ns = max(self.end_ns, chunk.message_end_time)
        for msg in self._pending:
            self._channel_counts[msg.channel_id] += 1
        self.message_count += len(self._pending)
        self._pending.clear()

    # ------------------------------------------------------------------ close
    def close(self, rosbag2_metadata_text: str) -> None:
        """Metadata record, data end, summary and footer (raises OSError; the chunks stay either way)."""
        builder = RecordBuilder()
        metadata_start = self.good_end
        # 'serialized_metadata' is what rosbag2 writes since 0.25 (#1423, Jazzy); 'ROS_DISTRO' is the key
        # rosbag2 0.24 (Iron) reads the distribution from, so either finds it.
        Metadata(
            name="rosbag2", metadata={"serialized_metadata": rosbag2_metadata_text, "ROS_DISTRO": ROS_DISTRO}
        ).write(builder)
        metadata_length = builder.count
        DataEnd(data_section_crc=0).write(builder)
        summary_start = self.good_end + builder.count
        head = builder.end()

        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: list) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            if records:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=summary.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=1,
            chunk_count=len(self._chunk_indexes),
            message_start_time=self.start_ns,
            message_end_time=self.end_ns,
            channel_message_counts={cid: self._channel_counts.get(cid, 0) for cid in self._channels},
        )])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, [MetadataIndex(offset=metadata_start, length=metadata_length, name="rosbag2")])
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        summary_data = summary.end()
        crc = zlib.crc32(summary_data)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        tail = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(tail)
        self._append(head + summary_data + tail.end() + MCAP_MAGIC)
        self.release()

    def release(self) -> None:
        """Close the file descriptor (idempotent)."""
        if self._fd >= 0:
            try:
                os.close(self._fd)
            finally:
                self._fd = -1
