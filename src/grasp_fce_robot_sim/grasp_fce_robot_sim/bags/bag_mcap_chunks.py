"""Messages of an indexed MCAP file, chunk by chunk, with every chunk's CRC checked.

Why: a run of bad bytes inside a chunk used to replay without a word (the CRC
was written as 0 and no reader looked). Here each chunk named by the summary's
chunk index is read on its own, its framing, size and CRC32 (when the writer
recorded one: 0 means "not computed" in MCAP) are checked, and a chunk that
fails is skipped and reported - with how many messages its message index says
were lost - while every other chunk is still read. Messages come out in
log-time order across chunks (chunks may overlap), like the mcap reader's
log_time_order. Pure Python (the `mcap` package's summary reader).
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.reader import make_reader
from mcap.records import ChunkIndex

CHUNK_OPCODE = 0x06
MESSAGE_OPCODE = 0x05
MESSAGE_INDEX_OPCODE = 0x07


class ChunkDamageError(ValueError):
    """One chunk cannot be used; the text says why."""


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk that was skipped: where it is, the time span it covered, what it held."""

    file: Path
    number: int  # 1-based, in file order
    offset: int
    start_ns: int
    end_ns: int
    messages: int | None  # from its message index; None when that is damaged too
    problem: str

    def describe(self) -> str:
        lost = f"{self.messages} messages" if self.messages is not None else "an unknown number of messages"
        return (
            f"{self.file.name}: chunk {self.number} at byte {self.offset} "
            f"(messages {self.start_ns}-{self.end_ns} ns) is damaged ({self.problem}); skipped it and its {lost}"
        )


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from backports import zstd

            return zstd.decompress(data)
        except ImportError:  # pragma: no cover
            import zstandard

            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise ChunkDamageError("lz4-compressed, and the lz4 package is not installed") from None
        return lz4.frame.decompress(data)
    raise ChunkDamageError(f"unknown chunk compression {compression!r}")


def parse_chunk(raw: bytes) -> list[tuple[int, int, bytes]]:
    """(channel_id, log_time, data) of every message in one chunk record (opcode + length + body).

    Works on memoryviews: the chunk's bytes are copied once, into the messages returned."""
    if len(raw) < 9 or raw[0] != CHUNK_OPCODE:
        raise ChunkDamageError("no chunk record at the indexed offset")
    (length,) = struct.unpack_from("<Q", raw, 1)
    if length != len(raw) - 9:
        raise ChunkDamageError(f"record length {length} disagrees with the index ({len(raw) - 9})")
    try:
        _start, _end, size, crc, comp_len = struct.unpack_from("<QQQII", raw, 9)
        compression = raw[41 : 41 + comp_len].decode()
        pos = 41 + comp_len
        (data_len,) = struct.unpack_from("<Q", raw, pos)
    except (struct.error, UnicodeDecodeError) as exc:
        raise ChunkDamageError(f"chunk header unreadable: {exc}") from None
    data = memoryview(raw)[pos + 8 : pos + 8 + data_len]
    if len(data) != data_len:
        raise ChunkDamageError(f"chunk data is {len(data)} bytes, its header says {data_len}")
    try:
        records = memoryview(_decompress(compression, data, size)) if compression else data
    except ChunkDamageError:
        raise
    except Exception as exc:  # decompressors raise their own types
        raise ChunkDamageError(f"{compression} decompression failed: {exc}") from None
    if len(records) != size:
        raise ChunkDamageError(f"uncompressed size {len(records)}, the chunk says {size}")
    if crc and zlib.crc32(records) != crc:
        raise ChunkDamageError(f"CRC mismatch: recorded {crc:#010x}, computed {zlib.crc32(records):#010x}")
    out = []
    i = 0
    while i < len(records):
        if i + 9 > len(records):
            raise ChunkDamageError("a record inside the chunk is cut")
        op = records[i]
        (rlen,) = struct.unpack_from("<Q", records, i + 1)
        body = i + 9
        if body + rlen > len(records):
            raise ChunkDamageError("a record inside the chunk runs past its end")
        if op == MESSAGE_OPCODE:
            if rlen < 22:
                raise ChunkDamageError("a message record is too short")
            channel_id, _seq, log_time, _pub = struct.unpack_from("<HIQQ", records, body)
            out.append((channel_id, log_time, bytes(records[body + 22 : body + rlen])))
        i = body + rlen
    return out


class McapChunkReader:
    """An MCAP file opened through its summary; `usable` is False when it has no chunk index."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO = path.open("rb")
        try:
            summary = make_reader(self._fh).get_summary()
        except Exception:
            summary = None
        self.channels = dict(summary.channels) if summary else {}
        indexes = list(summary.chunk_indexes) if summary else []
        self._indexes = sorted(indexes, key=lambda c: c.chunk_start_offset)
        self.usable = bool(self._indexes)

    def close(self) -> None:
        self._fh.close()

    def _message_count(self, index: ChunkIndex) -> int | None:
        total = 0
        try:
            for offset in index.message_index_offsets.values():
                self._fh.seek(offset)
                head = self._fh.read(15)
                if len(head) != 15 or head[0] != MESSAGE_INDEX_OPCODE:
                    return None
                (records_len,) = struct.unpack_from("<I", head, 11)
                total += records_len // 16
        except (OSError, struct.error):
            return None
        return total

    def _load(self, number: int, index: ChunkIndex) -> list[tuple[int, int, bytes]]:
        self._fh.seek(index.chunk_start_offset)
        raw = self._fh.read(index.chunk_length)
        if len(raw) != index.chunk_length:
            raise ChunkDamageError(f"the file ends inside the chunk ({len(raw)} of {index.chunk_length} bytes)")
        return parse_chunk(raw)

    def check(self) -> tuple[list[DamagedChunk], int]:
        """Every chunk read and checked once: (the damaged ones, messages in the intact ones)."""
        damaged, intact = [], 0
        for number, index in enumerate(self._indexes, 1):
            try:
                intact += len(self._load(number, index))
            except ChunkDamageError as exc:
                damaged.append(self._damage(number, index, exc))
        return damaged, intact

    def _damage(self, number: int, index: ChunkIndex, exc: ChunkDamageError) -> DamagedChunk:
        return DamagedChunk(
            self.path, number, index.chunk_start_offset, index.message_start_time, index.message_end_time,
            self._message_count(index), str(exc),
        )

    def messages(
        self, channel_ids: set[int], start_ns: int | None, on_damage: Callable[[DamagedChunk], None]
    ) -> Iterator[tuple[int, int, bytes]]:
        """(channel_id, log_time, data) in log-time order; a damaged chunk goes to `on_damage` and is skipped."""
        order = sorted(enumerate(self._indexes, 1), key=lambda x: (x[1].message_start_time, x[0]))
        heap: list[tuple[int, int, int, int, bytes]] = []
        k = 0
        while k < len(order) or heap:
            while k < len(order) and (not heap or order[k][1].message_start_time <= heap[0][0]):
                number, index = order[k]
                k += 1
                if start_ns is not None and index.message_end_time < start_ns:
                    continue
                try:
                    msgs = self._load(number, index)
                except ChunkDamageError as exc:
                    on_damage(self._damage(number, index, exc))
                    continue
                for pos, (cid, log_time, data) in enumerate(msgs):
                    if cid in channel_ids and (start_ns is None or log_time >= start_ns):
                        heapq.heappush(heap, (log_time, number, pos, cid, data))
            if heap:
                log_time, _n, _p, cid, data = heapq.heappop(heap)
                yield cid, log_time, data
