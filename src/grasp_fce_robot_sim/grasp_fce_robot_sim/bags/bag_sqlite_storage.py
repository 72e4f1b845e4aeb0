"""The sqlite3 storage file of a bag being written: one transaction per flush.

Why not rosbags' Sqlite3Writer as it is: it keeps the whole recording in one
transaction and commits only at close, so SIGKILL leaves an empty messages
table plus a -journal, and a full disk ends in a traceback after which nothing
is left. Here every flush() commits, so what was flushed is durable; a write
error rolls back only the messages since the last flush. The schema is
rosbag2's version 4 (the one rosbags writes, taken from rosbags so the two
cannot drift; only the schema table's ros_distro says jazzy, as rosbag2 writes
it, instead of rosbags' 'rosbags'). Rollback journal (DELETE mode): a transaction cut by SIGKILL
leaves a hot journal that sqlite rolls back on the next read-write open
(bag_reader does that), restoring the last commit exactly.
"""

from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path

from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from grasp_fce_robot_sim.bags.bag_metadata_file import ROS_DISTRO


class SqliteStorage:
    """A new .db3 file; write() inserts into the open transaction, flush() commits it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if path.exists():
            raise FileExistsError(path)
        self._conn: sqlite3.Connection | None = sqlite3.connect(path)
        self._conn.execute("PRAGMA journal_mode=DELETE")
        self._conn.execute("PRAGMA synchronous=NORMAL")  # a process kill cannot lose a commit; power loss may
        self._conn.executescript(Sqlite3Writer.SQLITE_SCHEMA)
        self._conn.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
        self._conn.commit()
        self._pending = 0
        self._msgdef_types: set[str] = set()

    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise sqlite3.ProgrammingError("storage is closed")
        return self._conn

    def add_channel(
        self, channel_id: int, topic: str, msgtype: str, msgdef: str, type_hash: str, qos_text: str
    ) -> None:
        db = self._db()
        if msgtype not in self._msgdef_types:
            db.execute(
                "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition,"
                " type_description_hash) VALUES (?, ?, ?, ?)",
                (msgtype, "ros2msg", msgdef, type_hash),
            )
            self._msgdef_types.add(msgtype)
        db.execute(
            "INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)", (channel_id, topic, msgtype, "cdr", qos_text, type_hash)
        )
        db.commit()

    def write(self, channel_id: int, timestamp_ns: int, data: bytes) -> None:
        self._db().execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", (channel_id, timestamp_ns, bytes(data))
        )
        self._pending += 1

    @property
    def pending(self) -> int:
        return self._pending

    def flush(self) -> None:
        self._db().commit()
        self._pending = 0

    def discard_pending(self) -> None:
        """Roll back the messages since the last commit (after a write error)."""
        with contextlib.suppress(sqlite3.Error):
            self._db().rollback()
        self._pending = 0

    def truncate_to_good_end(self) -> None:
        self.discard_pending()

    def close(self, rosbag2_metadata_text: str, version: int = 9) -> None:
        """The metadata row rosbag2 keeps in the database, then close (raises sqlite3.Error)."""
        db = self._db()
        db.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)", (version, rosbag2_metadata_text))
        db.commit()
        self.release()

    def release(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.rollback()
            finally:
                conn.close()
