"""metadata.yaml of a bag being written: the standard rosbag2 layout, replaced atomically.

Why a module of its own: the writer rewrites metadata.yaml after every flush
(commit), so a recording cut by SIGKILL or a full disk still has a metadata
file whose counts are the truth for what the storage file durably holds. The
file is written to a temporary name and renamed over the old one, so a reader
never sees half a metadata.yaml, and a failed rewrite (disk full) leaves the
previous, still true, one in place.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from grasp_fce_robot_sim.bags.bag_qos import QosProfile

#: The distribution rosbag2 records in metadata.yaml (`ros_distro`, metadata version 8+), in the MCAP
#: 'rosbag2' metadata record and in the sqlite3 `schema` table: the one this project targets (not the
#: writing library's name, which is what rosbags puts there).
ROS_DISTRO = "jazzy"


@dataclass(frozen=True)
class TopicRecord:
    """What metadata.yaml says about one recorded topic."""

    name: str
    msgtype: str
    qos: QosProfile
    type_hash: str
    serialization_format: str = "cdr"


def offered_qos_entry(profile: QosProfile, version: int) -> list[dict] | str:
    """offered_qos_profiles as version 9 writes it (a list of names) or version 8 (a YAML string of enums)."""
    entry = profile.to_v9_dict()
    if version >= 9:
        return [entry]
    enums = {
        "history": {"keep_last": 1, "keep_all": 2},
        "reliability": {"reliable": 1, "best_effort": 2},
        "durability": {"transient_local": 1, "volatile": 2},
        "liveliness": {"automatic": 1, "manual_by_topic": 3},
    }
    v8 = {k: enums[k].get(v, 0) if k in enums else v for k, v in entry.items()}
    return yaml.safe_dump([v8], default_flow_style=False, sort_keys=False).strip()


def storage_qos_text(profile: QosProfile, version: int) -> str:
    """The offered QoS as the storage file keeps it (sqlite3 topics table, MCAP channel metadata): YAML text."""
    entry = offered_qos_entry(profile, version)
    return entry if isinstance(entry, str) else yaml.safe_dump(entry, default_flow_style=False, sort_keys=False).strip()


def bagfile_information(
    *,
    version: int,
    storage: str,
    file_name: str,
    topics: list[TopicRecord],
    counts: dict[str, int],
    start_ns: int,
    end_ns: int,
    compression_format: str = "",
    compression_mode: str = "",
    custom_data: dict[str, str] | None = None,
) -> dict:
    """The `rosbag2_bagfile_information` mapping for the given true counts and times."""
    total = sum(counts.get(t.name, 0) for t in topics)
    start = start_ns if total else 0
    duration = max(0, end_ns - start_ns) if total else 0
    return {
        "version": version,
        "storage_identifier": storage,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": offered_qos_entry(t.qos, version),
                    "type_description_hash": t.type_hash,
                },
                "message_count": counts.get(t.name, 0),
            }
            for t in topics
        ],
        "compression_format": compression_format,
        "compression_mode": compression_mode,
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": custom_data or None,
        "ros_distro": ROS_DISTRO,
    }


def information_text(info: dict) -> str:
    """The mapping as YAML text (what the MCAP 'rosbag2' metadata record and sqlite3 metadata table hold)."""
    return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)


def write_metadata_file(bag_dir: Path, info: dict) -> None:
    """Replace bag_dir/metadata.yaml atomically (temporary file + rename); raises OSError."""
    target = bag_dir / "metadata.yaml"
    tmp = bag_dir / ".metadata.yaml.tmp"
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False, sort_keys=False)
    try:
        with tmp.open("w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, target)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
