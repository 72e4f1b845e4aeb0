"""Rescue what a cut-off MCAP recording still holds (what `mcap recover` / `ros2 bag reindex` do).

A recorder killed without finishing (power loss, SIGKILL, full disk) leaves an
MCAP file without footer and index; readers then refuse it (BagError
"truncated or damaged"). Every record before the cut is still intact, though:
this streams the file record by record with the `mcap` package's StreamReader,
copies schemas, channels and messages into a new file written by the `mcap`
Writer (which builds chunk indexes, statistics and the summary), stops at the
first incomplete or corrupt record, and writes a standard metadata.yaml for
the result. Nothing is re-serialised: messages keep their exact bytes.

    python -m grasp_fce_robot_sim.bags.bag_recover DAMAGED_BAG_OR_MCAP NEW_BAG_DIR
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from grasp_fce_common.parameter_file import ParameterFileError, parse_yaml_text
from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_metadata_file import ROS_DISTRO
from grasp_fce_robot_sim.bags.bag_qos import QosError, parse_offered_qos
from grasp_fce_robot_sim.bags.bag_reader import MCAP_MAGIC, open_bag


@dataclass
class RecoveryReport:
    """What was rescued: per-topic counts, where and why the stream ended."""

    output: Path
    recovered: Counter[str] = field(default_factory=Counter)
    expected: dict[str, int] = field(default_factory=dict)  # from the damaged bag's metadata.yaml, if any
    bytes_read: int = 0
    bytes_total: int = 0
    stopped_because: str = "end of file"
    orphan_messages: int = 0  # messages of channels whose definition was lost

    def summary(self) -> str:
        total = sum(self.recovered.values())
        parts = []
        for topic in sorted(set(self.recovered) | set(self.expected)):
            of = f" of {self.expected[topic]}" if topic in self.expected else ""
            parts.append(f"{topic} {self.recovered[topic]}{of}")
        text = (
            f"recovered {total} messages into {self.output} ({', '.join(parts) or 'no topics'}); "
            f"read {self.bytes_read} of {self.bytes_total} bytes, stopped: {self.stopped_because}"
        )
        if self.orphan_messages:
            text += f"; {self.orphan_messages} messages dropped (their channel record was lost)"
        return text


def _source_file(src: Path) -> tuple[Path, dict[str, int]]:
    """The .mcap to rescue and the per-topic counts its metadata.yaml promised (if readable)."""
    if not src.exists():
        raise BagError(src, "does not exist")
    expected: dict[str, int] = {}
    if src.is_dir():
        files = sorted(src.glob("*.mcap"))
        if len(files) != 1:
            raise BagError(src, f"expected exactly one .mcap file to recover, found {len(files)}")
        meta = src / "metadata.yaml"
        if meta.is_file():
            try:
                info = parse_yaml_text(meta.read_text(), str(meta))["rosbag2_bagfile_information"]
                for entry in info.get("topics_with_message_count") or []:
                    expected[str(entry["topic_metadata"]["name"])] = int(entry["message_count"])
            except (ParameterFileError, KeyError, TypeError, ValueError):
                expected = {}
        src = files[0]
    with src.open("rb") as fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(src, "not an MCAP file (no MCAP magic at the start); nothing to recover")
    return src, expected


def recover_mcap(src: str | Path, dst: str | Path, compress: bool = False) -> RecoveryReport:
    """Copy every complete record of the MCAP `src` (file or bag dir) into the new bag dir `dst`."""
    src_file, expected = _source_file(Path(src))
    dst = Path(dst)
    if dst.exists():
        raise BagError(dst, "exists already; choose a new directory for the recovered bag")
    dst.mkdir(parents=True)
    out_file = dst / f"{dst.name}_0.mcap"
    report = RecoveryReport(out_file, expected=expected, bytes_total=src_file.stat().st_size)
    schema_ids: dict[int, int] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[int, Channel]] = {}
    with src_file.open("rb") as fh, out_file.open("wb") as out:
        writer = McapWriter(out, compression=CompressionType.ZSTD if compress else CompressionType.NONE)
        writer.start(profile="ros2", library="grasp_fce_robot_sim.bags.bag_recover")
        try:
            for record in StreamReader(fh, validate_crcs=True).records:
                if isinstance(record, Schema) and record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.id not in channels:
                    new_id = writer.register_channel(
                        record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0), record.metadata
                    )
                    channels[record.id] = (new_id, record)
                elif isinstance(record, Message):
                    if record.channel_id not in channels:
                        report.orphan_messages += 1
                        continue
                    new_id, channel = channels[record.channel_id]
                    writer.add_message(new_id, record.log_time, record.data, record.publish_time, record.sequence)
                    report.recovered[channel.topic] += 1
                report.bytes_read = fh.tell()
        except (McapError, EOFError, ValueError, OSError, RuntimeError) as exc:  # the cut, or a corrupt record
            report.stopped_because = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        except Exception as exc:  # decompressors raise their own types
            report.stopped_because = f"{type(exc).__name__}: {exc}"
        writer.finish()
    _write_metadata(dst, out_file, channels, schemas)
    return report


def _write_metadata(dst: Path, out_file: Path, channels: dict[int, tuple[int, Channel]], schemas: dict) -> None:
    """metadata.yaml (version 9) for the recovered file, from what its index says."""
    with open_bag(out_file) as bag:
        topics = []
        for _old_id, (_new_id, ch) in sorted(channels.items()):
            try:
                qos = [q.to_v9_dict() for q in parse_offered_qos(ch.metadata.get("offered_qos_profiles", ""))]
            except QosError:
                qos = []
            msgtype = schemas[ch.schema_id].name if ch.schema_id in schemas else bag.topics[ch.topic].msgtype
            topics.append(
                {
                    "topic_metadata": {
                        "name": ch.topic,
                        "type": msgtype,
                        "serialization_format": ch.message_encoding,
                        "offered_qos_profiles": qos,
                        "type_description_hash": ch.metadata.get("topic_type_hash", ""),
                    },
                    "message_count": bag.topics[ch.topic].count if ch.topic in bag.topics else 0,
                }
            )
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [out_file.name],
            "duration": {"nanoseconds": bag.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": bag.start_ns},
            "message_count": bag.message_count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": out_file.name,
                    "starting_time": {"nanoseconds_since_epoch": bag.start_ns},
                    "duration": {"nanoseconds": bag.duration_ns},
                    "message_count": bag.message_count,
                }
            ],
            "custom_data": {"recovered_by": "grasp_fce_robot_sim.bags.bag_recover"},
            "ros_distro": ROS_DISTRO,
        }
    (dst / "metadata.yaml").write_text(
        yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), encoding="utf-8"
    )


def main(args: list[str] | None = None) -> int:
    """`python -m grasp_fce_robot_sim.bags.bag_recover SRC DST`; exit 0 when the new bag was written."""
    p = argparse.ArgumentParser(prog="bag_recover", description=__doc__.splitlines()[0])
    p.add_argument("src", help="damaged bag directory or .mcap file")
    p.add_argument("dst", help="new bag directory to create")
    p.add_argument("--compress", action="store_true", help="zstd-compress the chunks of the new file")
    options = p.parse_args(args)
    try:
        report = recover_mcap(options.src, options.dst, options.compress)
    except BagError as exc:
        print(f"bag_recover: error: {exc}", file=sys.stderr)
        return 1
    print(f"bag_recover: {report.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
