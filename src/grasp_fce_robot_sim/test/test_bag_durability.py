"""BagWriter durability and the MCAP chunk checks, without subprocesses (issue 12).

Flushes make messages durable and rewrite metadata.yaml; a write error cuts the storage back to
the last flush and the bag still closes; chunk CRCs are written (checked by the independent `mcap`
reader) and a damaged chunk is skipped with a count.
"""

from __future__ import annotations

import errno
import os
import sqlite3
import struct

import pytest
import yaml

from grasp_fce_robot_sim.bags import bag_mcap_storage
from grasp_fce_robot_sim.bags.bag_io import BagError, BagWriter, open_bag
from grasp_fce_robot_sim.bags.bag_mcap_chunks import ChunkDamageError, parse_chunk
from grasp_fce_robot_sim.bags.bag_playback import cdr_problem

serialize_message = pytest.importorskip("rclpy.serialization").serialize_message
String = pytest.importorskip("std_msgs.msg").String


def _msg(i: int) -> bytes:
    return serialize_message(String(data=f"message {i} " + "x" * 300))


def _meta_count(bag) -> int:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return info["message_count"]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_flush_every_n_messages_rewrites_metadata_with_true_counts(tmp_path, storage):
    bag = tmp_path / "b"
    writer = BagWriter(bag, storage, flush_messages=3, flush_seconds=0)
    writer.add_topic("/s", "std_msgs/msg/String")
    assert _meta_count(bag) == 0
    for i in range(7):
        writer.write("/s", 100 + i, _msg(i))
    assert writer.flushes == 2 and writer.counts == {"/s": 6} and _meta_count(bag) == 6
    if storage == "sqlite3":  # committed rows are visible to another connection while recording
        with sqlite3.connect(bag / "b.db3") as db:
            assert db.execute("SELECT count(*) FROM messages").fetchone()[0] == 6
    writer.close()
    assert _meta_count(bag) == 7
    with open_bag(bag) as reader:
        assert [m.data for m in reader.messages()] == [_msg(i) for i in range(7)] and reader.warnings == []


def test_mcap_chunks_carry_crcs_the_mcap_reader_checks(tmp_path):
    from mcap.reader import make_reader

    with BagWriter(tmp_path / "b", "mcap", flush_messages=2) as writer:
        writer.add_topic("/s", "std_msgs/msg/String")
        for i in range(6):
            writer.write("/s", 100 + i, _msg(i))
    with (tmp_path / "b" / "b.mcap").open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) == 3 and summary.statistics.message_count == 6
        assert [m.data for _s, _c, m in reader.iter_messages()] == [_msg(i) for i in range(6)]
    raw = (tmp_path / "b" / "b.mcap").read_bytes()
    first = summary.chunk_indexes[0]
    chunk = raw[first.chunk_start_offset : first.chunk_start_offset + first.chunk_length]
    assert struct.unpack_from("<I", chunk, 33)[0] != 0  # the CRC rosbags wrote as 0
    assert [d for _c, _t, d in parse_chunk(chunk)] == [_msg(0), _msg(1)]
    flipped = bytearray(chunk)
    flipped[-5] ^= 0xFF
    with pytest.raises(ChunkDamageError, match="CRC mismatch"):
        parse_chunk(bytes(flipped))


def test_damaged_chunk_is_skipped_and_counted_the_rest_read(tmp_path):
    with BagWriter(tmp_path / "b", "mcap", flush_messages=2) as writer:
        writer.add_topic("/s", "std_msgs/msg/String")
        for i in range(6):
            writer.write("/s", 100 + i, _msg(i))
    file = tmp_path / "b" / "b.mcap"
    with open_bag(tmp_path / "b") as reader:
        offset = reader._storages[0].chunks._indexes[1].chunk_start_offset
    data = bytearray(file.read_bytes())
    data[offset + 100] ^= 0x55  # one bit pattern inside the second chunk's messages
    file.write_bytes(bytes(data))
    warnings: list[str] = []
    with open_bag(tmp_path / "b", on_warning=warnings.append) as reader:
        got = [m.data for m in reader.messages()]
        assert got == [_msg(i) for i in (0, 1, 4, 5)]
        assert len(reader.damaged_chunks) == 1 and reader.skipped_messages == 2
    assert any("chunk 2 at byte" in w and "CRC mismatch" in w and "its 2 messages" in w for w in warnings)
    assert any("read 4 messages, the bag says 6" in w for w in warnings)


def test_mcap_write_error_cuts_back_to_the_last_flush_and_still_closes(tmp_path, monkeypatch):
    bag = tmp_path / "b"
    writer = BagWriter(bag, "mcap", flush_messages=2, flush_seconds=0)
    writer.add_topic("/s", "std_msgs/msg/String")
    for i in range(4):
        writer.write("/s", 100 + i, _msg(i))
    real_pwrite = os.pwrite

    def disk_full(fd, data, offset):  # half the chunk goes out, then the disk is full
        real_pwrite(fd, bytes(data)[: len(data) // 2], offset)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(bag_mcap_storage.os, "pwrite", disk_full)
    writer.write("/s", 104, _msg(4))
    with pytest.raises(BagError, match=r"writing failed \(No space left on device; disk full or a file-size "
                                       r"limit\?\); the bag keeps the 4 messages flushed before it"):
        writer.write("/s", 105, _msg(5))
    with pytest.raises(BagError, match="stopped recording"):
        writer.write("/s", 106, _msg(6))
    monkeypatch.setattr(bag_mcap_storage.os, "pwrite", real_pwrite)  # space again: the footer fits
    writer.close()
    with open_bag(bag) as reader:
        assert [m.data for m in reader.messages()] == [_msg(i) for i in range(4)] and reader.warnings == []


def test_sqlite_write_error_rolls_back_to_the_last_commit(tmp_path):
    bag = tmp_path / "b"
    writer = BagWriter(bag, "sqlite3", flush_messages=2, flush_seconds=0)
    writer.add_topic("/s", "std_msgs/msg/String")
    for i in range(5):
        writer.write("/s", 100 + i, _msg(i))

    class FullDisk:
        def __init__(self, conn):
            self.conn = conn

        def execute(self, *args):
            raise sqlite3.OperationalError("database or disk is full")

        def __getattr__(self, name):
            return getattr(self.conn, name)

    writer._store._conn = FullDisk(writer._store._conn)
    with pytest.raises(BagError, match=r"database or disk is full.*keeps the 4 messages"):
        writer.write("/s", 105, _msg(5))
    writer._store._conn = writer._store._conn.conn
    writer.close()
    with open_bag(bag) as reader:
        assert [m.data for m in reader.messages()] == [_msg(i) for i in range(4)] and reader.warnings == []


def test_cut_sqlite_transaction_is_rolled_back_with_a_warning(tmp_path):
    """What SIGKILL leaves: a committed prefix plus a hot journal of an unfinished transaction."""
    bag = tmp_path / "b"
    writer = BagWriter(bag, "sqlite3", flush_messages=2, flush_seconds=0)
    writer.add_topic("/s", "std_msgs/msg/String")
    for i in range(4):
        writer.write("/s", 100 + i, _msg(i))
    conn = writer._store._conn
    conn.execute("PRAGMA cache_size=1")  # make the open transaction spill into the file, as big images do
    writer.flush_messages = 0  # and keep it open
    for i in range(4, 40):
        writer.write("/s", 100 + i, _msg(i) * 20)
    assert (bag / "b.db3-journal").exists()
    # the process dies here: copy the files as they are, without closing anything
    cut = tmp_path / "cut"
    cut.mkdir()
    for name in ("b.db3", "b.db3-journal", "metadata.yaml"):
        (cut / name).write_bytes((bag / name).read_bytes())
    warnings: list[str] = []
    with open_bag(cut, on_warning=warnings.append) as reader:
        assert [m.data for m in reader.messages()] == [_msg(i) for i in range(4)]
    assert any("cut off during a write" in w and "rolled the unfinished transaction back" in w for w in warnings)
    assert not (cut / "b.db3-journal").exists()
    writer._store.release()


def test_cdr_framing_check():
    assert cdr_problem(b"\x00\x01\x00\x00") == "4 bytes, too short for a CDR message (header 4 bytes + at least 1)"
    assert cdr_problem(b"GIF89a...") .startswith("no CDR encapsulation header")
    assert cdr_problem(_msg(1)) is None


def test_writer_refuses_a_header_only_message(tmp_path):
    with BagWriter(tmp_path / "b", "mcap") as writer:
        writer.add_topic("/s", "std_msgs/msg/String")
        with pytest.raises(BagError, match="4 bytes are too short for a CDR message"):
            writer.write("/s", 1, b"\x00\x01\x00\x00")


def test_a_bag_being_recorded_reads_its_commits_or_says_it_is_locked(tmp_path):
    bag = tmp_path / "live"
    writer = BagWriter(bag, "sqlite3", flush_messages=2, flush_seconds=0)
    writer.add_topic("/s", "std_msgs/msg/String")
    for i in range(4):
        writer.write("/s", 100 + i, _msg(i))
    writer.flush_messages = 0
    writer.write("/s", 104, _msg(4))  # an open transaction, still in the writer's page cache
    warnings: list[str] = []
    with open_bag(bag, on_warning=warnings.append) as reader:
        assert [m.data for m in reader.messages()] == [_msg(i) for i in range(4)]
    writer._store._conn.execute("PRAGMA cache_size=1")
    for i in range(5, 40):  # now it spills into the file and holds the exclusive lock
        writer.write("/s", 100 + i, _msg(i) * 20)
    with pytest.raises(BagError, match="is being written by another process right now"):
        open_bag(bag)
    writer.close()  # the reader changed nothing: the recording finishes whole
    with open_bag(bag) as reader:
        assert reader.message_count == 40 and reader.warnings == []
