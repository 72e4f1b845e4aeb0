"""record_scenes: the bag holds every frame, bit-exact images, camera info and the ground truth."""


import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image

from grasp_fce_common.parameter_file import find_config
from grasp_fce_msgs.msg import SceneTruth
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.bags.bag_io import open_bag
from grasp_fce_robot_sim.record_scenes import main
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import generate_batch
from grasp_fce_robot_sim.world.truth_conversion import scene_truth_from_msg

TYPES = {
    "/stereo/left/image_raw": Image,
    "/stereo/right/image_raw": Image,
    "/stereo/left/camera_info": CameraInfo,
    "/stereo/right/camera_info": CameraInfo,
    "/sim/ground_truth": SceneTruth,
}


def _read(path):
    out = {t: [] for t in TYPES}
    with open_bag(path) as bag:
        for topic, _msgtype, stamp, data in bag.messages():
            out[topic].append((stamp, deserialize_message(bytes(data), TYPES[topic])))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorded_bag_round_trip(tmp_path, storage):
    bag = tmp_path / f"scenes_{storage}"
    rc = main(["-o", str(bag), "-n", "2", "--family", "cluster_features", "--seed", "7",
               "--resolution", "320x240", "--storage", storage, "--picks-per-batch", "1", "-q"])
    assert rc == 0
    msgs = _read(bag)
    assert all(len(v) == 4 for v in msgs.values())  # 2 batches x (1 + 1 pick) frames
    truths = [m for _, m in msgs["/sim/ground_truth"]]
    assert [t.batch_id for t in truths] == [1, 1, 2, 2]
    assert truths[0].family == "cluster_features" and truths[0].seed == 7
    assert len(truths[1].clusters) == len(truths[0].clusters) - 1  # the pick took one out
    # Same stamp on every message of a frame; the header carries it too.
    for i in range(4):
        stamps = {msgs[t][i][0] for t in TYPES}
        assert len(stamps) == 1
        s = stamps.pop()
        img = msgs["/stereo/left/image_raw"][i][1]
        assert img.header.stamp.sec * 1_000_000_000 + img.header.stamp.nanosec == s
        assert img.header.frame_id == "stereo_left_optical"
    # Images are bit-exact with a fresh render of the same world.
    cam = StereoCameraModel.load(find_config("camera.yaml", "grasp_fce_robot_sim"))
    renderer = StereoRenderer(cam, RenderOptions(width=320, height=240))
    world = generate_batch("cluster_features", 7, 1)
    frame = renderer.render(world, frame_index=0)
    left = msgs["/stereo/left/image_raw"][0][1]
    right = msgs["/stereo/right/image_raw"][0][1]
    assert (left.width, left.height, left.encoding, left.step) == (320, 240, "rgb8", 960)
    np.testing.assert_array_equal(np.frombuffer(bytes(left.data), np.uint8).reshape(240, 320, 3), frame.left)
    np.testing.assert_array_equal(np.frombuffer(bytes(right.data), np.uint8).reshape(240, 320, 3), frame.right)
    # Camera info is the scaled rig, right P[0,3] = -fx B.
    info_r = msgs["/stereo/right/camera_info"][0][1]
    assert (info_r.width, info_r.height, info_r.distortion_model) == (320, 240, "plumb_bob")
    assert info_r.p[3] == pytest.approx(-renderer.camera.right.fx * cam.baseline)
    # Ground truth agrees with the render.
    gt = scene_truth_from_msg(truths[0])
    for c in gt.clusters:
        assert c.visible_area_px == frame.visible_area_px[c.id]
        assert len(c.factor_values) == 16
        np.testing.assert_allclose(c.stalk_a, world.clusters[c.id].stalk_a)
        assert (c.stalk_e is None) == (not c.has_node)


def test_bad_options_and_existing_output_give_clear_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["-o", str(tmp_path / "x"), "--resolution", "big"])
    assert exc.value.code == 2
    assert "must look like 1280x960" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["-o", str(tmp_path / "x"), "--family", "nope"])
    existing = tmp_path / "exists"
    existing.mkdir()
    assert main(["-o", str(existing), "-n", "1", "--resolution", "64x48", "-q"]) == 1
    assert "exists already" in capsys.readouterr().err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_flush_frames_sets_how_many_frames_make_one_chunk_or_commit(tmp_path, storage):
    """--flush-frames 1 (default): one MCAP chunk / sqlite3 commit per frame; 3: every third frame."""
    import sqlite3

    from mcap.reader import make_reader

    for flush_frames, expected_flushes in ((1, 4), (3, 2)):
        bag = tmp_path / f"{storage}{flush_frames}"
        assert main(["-o", str(bag), "-n", "2", "--picks-per-batch", "1", "--resolution", "64x48", "--seed", "2",
                     "--storage", storage, "--flush-frames", str(flush_frames), "-q"]) == 0
        if storage == "mcap":
            with (bag / f"{bag.name}.mcap").open("rb") as fh:
                summary = make_reader(fh).get_summary()
                assert len(summary.chunk_indexes) == expected_flushes
                assert all(c.message_end_time == c.message_start_time or flush_frames > 1
                           for c in summary.chunk_indexes)  # one stamp per chunk: whole frames
        with open_bag(bag) as reader:
            assert reader.message_count == 20 and reader.warnings == []
        if storage == "sqlite3":
            with sqlite3.connect(bag / f"{bag.name}.db3") as db:
                assert db.execute("SELECT count(*) FROM messages").fetchone()[0] == 20


def test_flush_options_are_checked(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["-o", str(tmp_path / "x"), "--flush-frames", "0"])
    assert exc.value.code == 2 and "must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["-o", str(tmp_path / "x"), "--flush-seconds", "-1"])
    assert exc.value.code == 2 and "--flush-seconds must be >= 0" in capsys.readouterr().err
