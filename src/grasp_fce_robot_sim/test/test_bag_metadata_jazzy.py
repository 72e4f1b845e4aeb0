"""Bags written by this project carry what rosbag2 Jazzy writes (issue 13).

Keys checked against ros2/rosbag2: rosbag2_storage_mcap/src/mcap_storage.cpp (create_topic puts
`offered_qos_profiles` and `topic_type_hash` into the channel metadata; get_metadata reads
`topic_type_hash` back as the topic's type_description_hash), rosbag2_storage_sqlite3's
sqlite_storage.cpp (tables schema(schema_version, ros_distro), metadata, topics with
type_description_hash) and metadata_io (`ros_distro` in metadata.yaml since version 8). The hash is
compared with the one the ROS graph itself reports for a live publisher of the type, which is where
rosbag2 takes it from when it records.
"""

from __future__ import annotations

import sqlite3

import pytest
import yaml
from mcap.reader import make_reader

from grasp_fce_robot_sim.bags.bag_io import BagWriter
from grasp_fce_robot_sim.bags.bag_msgdefs import installed_type_hash
from grasp_fce_robot_sim.bags.bag_recover import recover_mcap

TOPICS = {
    "/sim/ground_truth": "grasp_fce_msgs/msg/SceneTruth",
    "/stereo/left/camera_info": "sensor_msgs/msg/CameraInfo",
    "/chatter": "std_msgs/msg/String",
}


def _write(path, storage: str) -> None:
    with BagWriter(path, storage) as bag:
        for topic, msgtype in TOPICS.items():
            bag.add_topic(topic, msgtype)
        bag.write("/chatter", 1_000, b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00")


def _graph_hash(msgtype: str) -> str:
    """The RIHS01 hash the ROS graph reports for a publisher of `msgtype` (what `ros2 bag record` stores)."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    package, _, name = msgtype.split("/")
    cls = getattr(__import__(f"{package}.msg", fromlist=[name]), name)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("type_hash_probe", context=ctx, enable_rosout=False,
                                 start_parameter_services=False)
        node.create_publisher(cls, "/type_hash_probe", 1)
        infos = node.get_publishers_info_by_topic("/type_hash_probe")
        node.destroy_node()
        return str(infos[0].topic_type_hash)
    finally:
        rclpy.try_shutdown(context=ctx)


def test_mcap_channels_carry_topic_type_hash_and_the_rosbag2_record_says_jazzy(tmp_path):
    _write(tmp_path / "bag", "mcap")
    with (tmp_path / "bag" / "bag.mcap").open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TOPICS)
        for topic, msgtype in TOPICS.items():
            meta = channels[topic].metadata
            assert set(meta) == {"offered_qos_profiles", "topic_type_hash"}  # rosbag2's two keys, no more
            assert meta["topic_type_hash"] == installed_type_hash(msgtype) == _graph_hash(msgtype)
            assert meta["topic_type_hash"].startswith("RIHS01_") and len(meta["topic_type_hash"]) == 71
            assert summary.schemas[channels[topic].schema_id].name == msgtype
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert len(records) == 1
    assert records[0].metadata["ROS_DISTRO"] == "jazzy"
    embedded = yaml.safe_load(records[0].metadata["serialized_metadata"])
    assert embedded["ros_distro"] == "jazzy" and embedded["version"] == 9


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_yaml_says_jazzy_with_the_installed_type_hashes(tmp_path, storage):
    _write(tmp_path / "bag", storage)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes == {topic: installed_type_hash(msgtype) for topic, msgtype in TOPICS.items()}


def test_sqlite3_schema_table_says_jazzy_and_topics_carry_the_hash(tmp_path):
    _write(tmp_path / "bag", "sqlite3")
    with sqlite3.connect(tmp_path / "bag" / "bag.db3") as db:
        assert db.execute("SELECT schema_version, ros_distro FROM schema").fetchall() == [(4, "jazzy")]
        rows = dict(db.execute("SELECT name, type_description_hash FROM topics").fetchall())
        stored = yaml.safe_load(db.execute("SELECT metadata FROM metadata").fetchone()[0])
    assert rows == {topic: installed_type_hash(msgtype) for topic, msgtype in TOPICS.items()}
    assert stored["ros_distro"] == "jazzy"


def test_a_recovered_bag_keeps_the_hashes_and_says_jazzy(tmp_path):
    _write(tmp_path / "bag", "mcap")
    data = (tmp_path / "bag" / "bag.mcap").read_bytes()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut.mcap").write_bytes(data[: len(data) - 200])  # footer and summary gone
    recover_mcap(tmp_path / "cut" / "cut.mcap", tmp_path / "rescued")
    info = yaml.safe_load((tmp_path / "rescued" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes == {topic: installed_type_hash(msgtype) for topic, msgtype in TOPICS.items()}
