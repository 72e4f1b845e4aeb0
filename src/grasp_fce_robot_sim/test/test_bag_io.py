"""bag_io: reading real rosbag2 recordings and reading back what we write.

The sample bags were recorded by ROS 2 itself (ros2/rosbag2 test resources);
the written bags are checked message for message, images bit-exact, and
against readers that are not ours (the `mcap` package, stdlib sqlite3).
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml

from grasp_fce_robot_sim.bags.bag_io import BagError, BagWriter, QosProfile, open_bag
from grasp_fce_robot_sim.bags.bag_msgdefs import installed_type_hash

rclpy_serialization = pytest.importorskip("rclpy.serialization")
serialize_message = rclpy_serialization.serialize_message
deserialize_message = rclpy_serialization.deserialize_message

SAMPLES = Path(__file__).resolve().parent / "data" / "rosbag2_samples"  # ros2/rosbag2 test resources
TALKER_COUNTS = {"/topic": 10, "/rosout": 10, "/parameter_events": 0}
CDR_TEST_COUNTS = {"/array_topic": 4, "/test_topic": 3}
SAMPLE_BAGS = {
    "mcap_talker": TALKER_COUNTS,
    "sqlite3_talker": TALKER_COUNTS,
    "mcap_cdr_test": CDR_TEST_COUNTS,
    "sqlite3_cdr_test": CDR_TEST_COUNTS,
}
needs_samples = pytest.mark.skipif(not SAMPLES.is_dir(), reason=f"{SAMPLES} not present")


def _writable_copy(src: Path, dst: Path) -> Path:
    """The sample tree is read-only: copy it (and make the copy writable) before damaging it."""
    shutil.copytree(src, dst)
    dst.chmod(0o755)
    for f in dst.iterdir():
        f.chmod(0o644)
    return dst


def _storage_file(bag: Path) -> Path:
    return next(p for p in sorted(bag.iterdir()) if p.suffix in (".mcap", ".db3"))


# ------------------------------------------------------------------ real bags
@needs_samples
@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_sample_bag_reads_every_recorded_message(name):
    with open_bag(SAMPLES / name) as bag:
        assert {t: info.count for t, info in bag.topics.items()} == SAMPLE_BAGS[name]
        messages = list(bag.messages())
        assert bag.warnings == []
    counts = {t: sum(1 for m in messages if m.topic == t) for t in SAMPLE_BAGS[name]}
    assert counts == SAMPLE_BAGS[name]
    stamps = [m.timestamp_ns for m in messages]
    assert stamps == sorted(stamps)
    assert stamps[0] == bag.start_ns
    assert stamps[-1] == bag.start_ns + bag.duration_ns


@needs_samples
@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_single_storage_file_reads_like_its_directory(name):
    with open_bag(SAMPLES / name) as whole, open_bag(_storage_file(SAMPLES / name)) as single:
        assert list(single.messages()) == list(whole.messages())
        assert {t: i.msgtype for t, i in single.topics.items()} == {t: i.msgtype for t, i in whole.topics.items()}


@needs_samples
@pytest.mark.parametrize("kind", ["talker", "cdr_test"])
def test_mcap_and_sqlite3_samples_hold_the_same_messages(kind):
    with open_bag(SAMPLES / f"mcap_{kind}") as a, open_bag(SAMPLES / f"sqlite3_{kind}") as b:
        assert list(a.messages()) == list(b.messages())


@needs_samples
def test_talker_content_decodes_to_what_the_talker_said():
    from std_msgs.msg import String

    with open_bag(SAMPLES / "sqlite3_talker") as bag:
        texts = [deserialize_message(m.data, String).data for m in bag.messages(topics=["/topic"])]
    assert texts == [f"Hello, world! {i}" for i in range(10)]


@needs_samples
def test_talker_qos_comes_from_metadata_yaml():
    with open_bag(SAMPLES / "mcap_talker") as bag:
        rosout = bag.topics["/rosout"].qos
        topic = bag.topics["/topic"].qos
    assert rosout[0].durability == "transient_local" and rosout[0].lifespan_ns == 10_000_000_000
    assert topic[0].reliability == "reliable" and topic[0].durability == "volatile"
    assert topic[0].deadline_ns is None  # 0 s in metadata.yaml = default = no deadline


@needs_samples
def test_rosbags_directory_reader_drops_talker_messages_because_qos_differs():
    """The rosbags 0.11.9 finding (docs/bags.md): metadata.yaml and storage disagree on QoS."""
    from rosbags.rosbag2 import Reader

    with Reader(SAMPLES / "sqlite3_talker") as whole, Reader(_storage_file(SAMPLES / "sqlite3_talker")) as single:
        meta_qos = {c.topic: c.ext.offered_qos_profiles for c in whole.connections}
        file_qos = {c.topic: c.ext.offered_qos_profiles for c in single.connections}
        assert meta_qos["/topic"] != file_qos["/topic"]
        assert meta_qos["/topic"][0].deadline.sec == 0 and file_qos["/topic"][0].deadline.sec == 2147483647
        assert sum(1 for _ in single.messages()) == 20
        if sum(1 for _ in whole.messages()) == 20:
            pytest.skip("this rosbags version reads the directory correctly now")


@needs_samples
def test_start_ns_and_topic_selection():
    with open_bag(SAMPLES / "mcap_talker") as bag:
        every = list(bag.messages())
        later = list(bag.messages(start_ns=every[5].timestamp_ns))
        only = list(bag.messages(topics=["/rosout"]))
        with pytest.raises(BagError, match="no topic"):
            list(bag.messages(topics=["/nope"]))
    assert later == every[5:]
    assert only == [m for m in every if m.topic == "/rosout"]


# ---------------------------------------------------------- bags we write
def _image(seed: int, height: int = 720, width: int = 960):
    from sensor_msgs.msg import Image

    img = Image(height=height, width=width, encoding="rgb8", step=width * 3, is_bigendian=0)
    img.header.frame_id = "stereo_left_optical"
    img.header.stamp.sec = 1_700_000_000 + seed
    img.data = np.random.default_rng(seed).integers(0, 256, height * width * 3, dtype=np.uint8).tobytes()
    return img


def _truth(seed: int):
    from geometry_msgs.msg import Point

    from grasp_fce_msgs.msg import ClusterTruth, SceneTruth

    cluster = ClusterTruth(id=seed, visible_area_px=1234.5, total_area_px=2000.25, berry_count=42)
    cluster.resting_on = [1, 2]
    cluster.berry_centres = [Point(x=0.1 * i, y=-0.02, z=0.03) for i in range(3)]
    cluster.factor_values = [1.5, float("nan"), 3.0]
    return SceneTruth(batch_id=seed, family="stalk_features", seed=seed, factor_names=["e21"], clusters=[cluster])


def _write_project_bag(path: Path, storage: str, batches: int = 3, **kwargs) -> list[tuple[str, int, bytes]]:
    written = []
    with BagWriter(path, storage, **kwargs) as bag:
        bag.add_topic("/stereo/left/image_raw", "sensor_msgs/msg/Image", qos="sensor_data")
        bag.add_topic("/stereo/right/image_raw", "sensor_msgs/Image", qos="sensor_data")
        bag.add_topic("/sim/ground_truth", "grasp_fce_msgs/msg/SceneTruth", qos="transient_local")
        for i in range(batches):
            stamp = 1_700_000_000_000_000_000 + i * 100_000_000
            for topic, msg in (
                ("/stereo/left/image_raw", _image(2 * i)),
                ("/stereo/right/image_raw", _image(2 * i + 1)),
                ("/sim/ground_truth", _truth(i)),
            ):
                data = serialize_message(msg)
                bag.write(topic, stamp, data)
                written.append((topic, stamp, data))
    return written


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_bag_reads_back_message_for_message(tmp_path, storage):
    from sensor_msgs.msg import Image

    from grasp_fce_msgs.msg import SceneTruth

    written = _write_project_bag(tmp_path / "bag", storage)
    with open_bag(tmp_path / "bag") as bag:
        assert bag.storage_identifier == storage and bag.version == 9
        msgtype, count, qos = bag.topics["/stereo/left/image_raw"]
        assert (msgtype, count, qos[0].depth) == ("sensor_msgs/msg/Image", 3, 5)
        assert bag.topics["/sim/ground_truth"].msgtype == "grasp_fce_msgs/msg/SceneTruth"
        assert bag.topics["/stereo/left/image_raw"].qos[0].reliability == "best_effort"
        assert bag.topics["/sim/ground_truth"].qos[0].durability == "transient_local"
        read = list(bag.messages())
        assert bag.warnings == []
    assert [(m.topic, m.timestamp_ns, m.data) for m in read] == written
    assert len(written[0][2]) > 2_000_000  # image-sized
    image = deserialize_message(read[0].data, Image)
    assert bytes(image.data) == bytes(_image(0).data) and image.width == 960 and image.encoding == "rgb8"
    truth = deserialize_message(read[2].data, SceneTruth)
    assert truth.family == "stalk_features" and truth.clusters[0].berry_count == 42
    assert list(truth.clusters[0].resting_on) == [1, 2] and np.isnan(truth.clusters[0].factor_values[1])


def test_written_metadata_is_standard_rosbag2(tmp_path):
    _write_project_bag(tmp_path / "bag", "mcap", batches=1)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 3
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    truth = topics["/sim/ground_truth"]["topic_metadata"]
    assert truth["type_description_hash"] == installed_type_hash("grasp_fce_msgs/msg/SceneTruth")
    assert truth["type_description_hash"].startswith("RIHS01_")
    assert truth["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert all((tmp_path / "bag" / p).is_file() for p in info["relative_file_paths"])


def test_mcap_is_readable_by_the_independent_mcap_package(tmp_path):
    from mcap.reader import make_reader

    written = _write_project_bag(tmp_path / "bag", "mcap", batches=2)
    with (tmp_path / "bag" / "bag.mcap").open("rb") as fh:
        reader = make_reader(fh)
        schemas = {s.name: s for s in reader.get_summary().schemas.values()}
        got = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=True)]
    assert sorted(got) == sorted(written)
    definition = schemas["grasp_fce_msgs/msg/SceneTruth"].data.decode()
    assert schemas["grasp_fce_msgs/msg/SceneTruth"].encoding == "ros2msg"
    assert "ClusterTruth[] clusters" in definition and "MSG: grasp_fce_msgs/ClusterTruth" in definition


def test_sqlite3_is_readable_by_stdlib_sqlite3(tmp_path):
    written = _write_project_bag(tmp_path / "bag", "sqlite3", batches=2)
    con = sqlite3.connect(tmp_path / "bag" / "bag.db3")
    rows = con.execute(
        "SELECT topics.name, timestamp, data FROM messages JOIN topics ON topics.id = topic_id ORDER BY messages.id"
    ).fetchall()
    defs = dict(con.execute("SELECT topic_type, encoded_message_definition FROM message_definitions"))
    con.close()
    assert rows == written
    assert "MSG: grasp_fce_msgs/ClusterTruth" in defs["grasp_fce_msgs/msg/SceneTruth"]


def test_compressed_mcap_chunks_and_metadata_version_8(tmp_path):
    written = _write_project_bag(tmp_path / "z", "mcap", batches=2, compress=True)
    _write_project_bag(tmp_path / "v8", "mcap", batches=1, version=8)
    with open_bag(tmp_path / "z") as bag:
        assert [(m.topic, m.timestamp_ns, m.data) for m in bag.messages()] == written
    with open_bag(tmp_path / "v8") as bag:
        assert bag.version == 8 and bag.topics["/sim/ground_truth"].qos[0].durability == "transient_local"


@pytest.mark.parametrize("mode", ["file", "message"])
def test_zstd_compressed_bags_from_rosbag2_are_read(tmp_path, mode):
    """Bags recorded with `ros2 bag record --compression-mode file|message` (written here by rosbags)."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.typesys import Stores, get_typestore
    from std_msgs.msg import String

    store = get_typestore(Stores.ROS2_JAZZY)
    payloads = [serialize_message(String(data=f"message {i}" * 50)) for i in range(7)]
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.set_compression(CompressionMode[mode.upper()], CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i, data in enumerate(payloads):
            writer.write(conn, 1000 + i, data)
    with open_bag(tmp_path / "bag") as bag:
        assert [m.data for m in bag.messages()] == payloads and bag.warnings == []


def test_multi_file_bag_is_merged_in_timestamp_order(tmp_path):
    """A split recording (two storage files) interleaved in time is read as one stream."""
    from std_msgs.msg import String

    parts = []
    for k in range(2):
        with BagWriter(tmp_path / f"part{k}", "sqlite3") as bag:
            bag.add_topic("/chatter", "std_msgs/msg/String")
            for i in range(5):
                bag.write("/chatter", 1000 + 2 * i + k, serialize_message(String(data=f"{k}-{i}")))
        parts.append(yaml.safe_load((tmp_path / f"part{k}" / "metadata.yaml").read_text()))
    merged = tmp_path / "merged"
    merged.mkdir()
    for k in range(2):
        shutil.copy(tmp_path / f"part{k}" / f"part{k}.db3", merged / f"merged_{k}.db3")
    info = parts[0]["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["merged_0.db3", "merged_1.db3"]
    info["message_count"] = 10
    info["duration"]["nanoseconds"] = 9
    info["topics_with_message_count"][0]["message_count"] = 10
    info.pop("files")
    (merged / "metadata.yaml").write_text(yaml.safe_dump(parts[0]))
    with open_bag(merged) as bag:
        got = [(m.timestamp_ns, deserialize_message(m.data, String).data) for m in bag.messages()]
        assert bag.warnings == []
    assert got == [(1000 + j, f"{j % 2}-{j // 2}") for j in range(10)]


# ------------------------------------------------------------------ writer misuse
def test_writer_refuses_misuse_with_clear_errors(tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "exists")
    with pytest.raises(BagError, match="storage 'rosbag1'"):
        BagWriter(tmp_path / "x", storage="rosbag1")
    with BagWriter(tmp_path / "ok", "mcap") as bag:
        with pytest.raises(BagError, match="nope_msgs/msg/Thing"):
            bag.add_topic("/a", "nope_msgs/msg/Thing")
        with pytest.raises(BagError, match="QoS 'fast'"):
            bag.add_topic("/a", "std_msgs/msg/String", qos="fast")
        with pytest.raises(BagError, match="absolute"):
            bag.add_topic("a", "std_msgs/msg/String")
        bag.add_topic("/a", "std_msgs/msg/String", qos=QosProfile(depth=3))
        with pytest.raises(BagError, match="added already"):
            bag.add_topic("/a", "std_msgs/msg/String")
        with pytest.raises(BagError, match="'/b', which was not added"):
            bag.write("/b", 1, b"\x00\x01\x00\x00abcd")
        with pytest.raises(BagError, match="CDR bytes"):
            bag.write("/a", 1, "text")
        with pytest.raises(BagError, match="timestamp_ns"):
            bag.write("/a", -5, b"\x00\x01\x00\x00abcd")
    with pytest.raises(BagError, match="closed"):
        bag.write("/a", 1, b"\x00\x01\x00\x00abcd")
    with open_bag(tmp_path / "ok") as bag:  # the failed calls left a valid, empty bag
        assert bag.topics["/a"].count == 0 and bag.topics["/a"].qos[0].depth == 3


def test_bag_interrupted_by_an_exception_is_still_finalised(tmp_path):
    from std_msgs.msg import String

    with pytest.raises(RuntimeError), BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.write("/chatter", 5, serialize_message(String(data="kept")))
        raise RuntimeError("recorder crashed")
    with open_bag(tmp_path / "bag") as bag:
        assert [deserialize_message(m.data, String).data for m in bag.messages()] == ["kept"]


# ------------------------------------------------------------------ damaged input
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag_gives_a_clear_error(tmp_path, storage):
    _write_project_bag(tmp_path / "bag", storage, batches=2)
    file = _storage_file(tmp_path / "bag")
    with file.open("r+b") as fh:
        fh.truncate(file.stat().st_size // 2)
    with pytest.raises(BagError, match="truncated or damaged") as err, open_bag(tmp_path / "bag") as bag:
        list(bag.messages())
    assert str(file) in str(err.value)


@needs_samples
@pytest.mark.parametrize("name", ["mcap_talker", "sqlite3_talker"])
def test_truncated_sample_gives_a_clear_error(tmp_path, name):
    bag = _writable_copy(SAMPLES / name, tmp_path / name)
    file = _storage_file(bag)
    with file.open("r+b") as fh:
        fh.truncate(file.stat().st_size // 2)
    with pytest.raises(BagError, match=f"{file.name}: .*truncated or damaged"):
        open_bag(bag)


@needs_samples
@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_missing_metadata_is_reconstructed_from_the_storage_file(tmp_path, name):
    bag = _writable_copy(SAMPLES / name, tmp_path / name)
    (bag / "metadata.yaml").unlink()
    with open_bag(bag) as reader, open_bag(SAMPLES / name) as original:
        assert any("no metadata.yaml" in w for w in reader.warnings)
        assert {t: i.count for t, i in reader.topics.items()} == SAMPLE_BAGS[name]
        assert reader.start_ns == original.start_ns and reader.duration_ns == original.duration_ns
        assert list(reader.messages()) == list(original.messages())


def test_not_a_bag_gives_a_clear_error(tmp_path):
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"not a rosbag2 bag: no metadata.yaml"):
        open_bag(tmp_path / "empty_dir")
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    with pytest.raises(BagError, match=r"notes.txt: not a rosbag2 bag"):
        open_bag(text)
    with pytest.raises(BagError, match="does not exist"):
        open_bag(tmp_path / "missing")
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "fake_0.mcap").write_bytes(b"this is not mcap at all")
    with pytest.raises(BagError, match=r"fake_0.mcap: storage file is neither"):
        open_bag(fake)
    (fake / "metadata.yaml").write_text("just: [unbalanced\n")
    with pytest.raises(BagError, match=r"metadata.yaml: not valid YAML"):
        open_bag(fake)
    (fake / "metadata.yaml").write_text("some_tool: {version: 3}\n")
    with pytest.raises(BagError, match="not rosbag2 metadata"):
        open_bag(fake)


@needs_samples
def test_metadata_naming_a_missing_file_or_wrong_counts_is_reported(tmp_path):
    bag = _writable_copy(SAMPLES / "mcap_talker", tmp_path / "bag")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["topics_with_message_count"][0]["message_count"] = 12  # /topic: 10 recorded
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with open_bag(bag) as reader:
        assert any("/topic: metadata.yaml says 12 messages, the storage files hold 10" in w for w in reader.warnings)
        assert sum(1 for m in reader.messages() if m.topic == "/topic") == 10
        assert any("/topic: read 10 messages, the bag says 12" in w for w in reader.warnings)
    info["relative_file_paths"] = ["talker_0.mcap"]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match=r"lists storage file 'talker_0.mcap', which does not exist"):
        open_bag(bag)


@needs_samples
def test_metadata_version_3_without_qos_still_reads(tmp_path):
    bag = _writable_copy(SAMPLES / "sqlite3_talker", tmp_path / "bag")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = 3
    for entry in info["topics_with_message_count"]:
        entry["topic_metadata"].pop("offered_qos_profiles")
    info["relative_file_paths"] = ["bag/talker.db3"]  # versions < 4 kept the bag directory in the path
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with open_bag(bag) as reader:
        assert reader.version == 3 and reader.topics["/topic"].qos == []
        assert sum(1 for _ in reader.messages()) == 20 and reader.warnings == []
