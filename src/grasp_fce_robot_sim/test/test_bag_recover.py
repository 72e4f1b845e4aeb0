"""bag_recover: a cut-off MCAP recording gives back every complete record, unchanged."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from grasp_fce_robot_sim.bags.bag_io import BagError, BagWriter, open_bag
from grasp_fce_robot_sim.bags.bag_recover import main, recover_mcap

SAMPLES = Path(__file__).resolve().parent / "data" / "rosbag2_samples"  # ros2/rosbag2 test resources
needs_samples = pytest.mark.skipif(not SAMPLES.is_dir(), reason=f"{SAMPLES} not present")


def _cut(bag: Path, fraction: float) -> Path:
    file = next(bag.glob("*.mcap"))
    with file.open("r+b") as fh:
        fh.truncate(int(file.stat().st_size * fraction))
    return bag


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    dst.chmod(0o755)
    for f in dst.iterdir():
        f.chmod(0o644)
    return dst


@needs_samples
def test_cut_talker_recording_is_recovered_completely(tmp_path):
    """The talker's single chunk lies before the cut: all 20 messages come back."""
    damaged = _cut(_copy(SAMPLES / "mcap_talker", tmp_path / "damaged"), 0.5)
    with pytest.raises(BagError, match="bag_recover"):
        open_bag(damaged)
    report = recover_mcap(damaged, tmp_path / "fixed")
    assert report.recovered == {"/topic": 10, "/rosout": 10} and report.expected["/topic"] == 10
    assert "EndOfFile" in report.stopped_because
    with open_bag(tmp_path / "fixed") as fixed, open_bag(SAMPLES / "mcap_talker") as original:
        assert list(fixed.messages()) == list(original.messages())
        assert fixed.warnings == [] and fixed.version == 9
        assert fixed.topics["/rosout"].qos[0].durability == "transient_local"


def test_cut_image_recording_gives_back_a_prefix_of_exact_messages(tmp_path):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    written = []
    with BagWriter(tmp_path / "rec", "mcap", flush_messages=1) as bag:  # one chunk per message
        bag.add_topic("/stereo/left/image_raw", "sensor_msgs/msg/Image", qos="sensor_data")
        for i in range(8):
            img = Image(height=300, width=400, encoding="rgb8", step=1200, data=bytes([i]) * 360_000)
            data = serialize_message(img)
            bag.write("/stereo/left/image_raw", 1000 + i, data)
            written.append(("/stereo/left/image_raw", 1000 + i, data))
    _cut(tmp_path / "rec", 0.6)
    assert main([str(tmp_path / "rec"), str(tmp_path / "fixed")]) == 0
    with open_bag(tmp_path / "fixed") as fixed:
        got = [(m.topic, m.timestamp_ns, m.data) for m in fixed.messages()]
        assert fixed.warnings == []
    assert len(got) == 4  # the cut at 60 % of 8 equal chunks leaves 4 complete ones
    assert got == written[: len(got)]


def test_recover_refuses_what_it_cannot_do(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(BagError, match="not an MCAP file"):
        recover_mcap(tmp_path / "x.mcap", tmp_path / "out")
    with pytest.raises(BagError, match="does not exist"):
        recover_mcap(tmp_path / "missing", tmp_path / "out")
    assert main([str(tmp_path / "missing"), str(tmp_path / "out")]) == 1
