"""stereo_calibrate end to end: rendered image files (and a bag) in, ROS calibration YAML pair and camera.yaml out;
bad input gives one line, exit 2, and leaves earlier results untouched."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from grasp_fce_perception.calibration_files import (
    ROS_KEYS,
    read_camera_info_yaml,
    write_atomically,
)
from grasp_fce_perception.calibration_pattern import PatternSpec
from grasp_fce_perception.stereo_calibrate import main
from grasp_fce_perception.stereo_camera_model import CameraModelError, StereoCameraModel

plate = pytest.importorskip("grasp_fce_robot_sim.world.calibration_plate")

SEED = int(os.environ.get("STEREO_CALIB_SEED", "7"))
SPEC = PatternSpec("chessboard", 9, 6, 0.035)
SIZE = (640, 480)
LIGHT = plate.PlateLighting(noise_sigma=1.5, blur_sigma_px=0.6, gradient=(0.2, 0.1), vignetting=0.1)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """12 calibration pairs and 2 belt pairs of a 640 x 480 distorted rig, as PNG files, and the rig."""
    root = tmp_path_factory.mktemp("calib")
    rng = np.random.default_rng(SEED)
    rig = plate.example_raw_rig(rng, size=SIZE, tilt_deg=5.0)
    for i, T in enumerate(plate.sample_plate_poses(rig, SPEC, 12, rng)):
        left, right = plate.render_plate_pair(rig, T, SPEC, lighting=LIGHT, rng=rng)
        cv2.imwrite(str(root / f"left{i}.png"), left)
        cv2.imwrite(str(root / f"right{i}.png"), right)
    for i in range(2):
        T = plate.centred_plate_pose(SPEC, (0.05 * i, -0.03, 0.0), (math.pi, 0.0, 0.3 - 0.5 * i))
        left, right = plate.render_plate_pair(rig, T, SPEC, lighting=LIGHT, rng=rng)
        cv2.imwrite(str(root / f"belt_left{i}.png"), left)
        cv2.imwrite(str(root / f"belt_right{i}.png"), right)
    return root, rig


def _args(root: Path, out: Path, *extra: str) -> list[str]:
    return ["--left", str(root / "left*.png"), "--right", str(root / "right*.png"), "--pattern", "chessboard",
            "--grid", "9x6", "--spacing", "0.035", "--out", str(out), *extra]


def test_writes_the_ros_yaml_pair_camera_yaml_and_the_json_report(dataset, tmp_path, capsys):
    root, rig = dataset
    out = tmp_path / "result"
    rc = main(_args(root, out, "--belt-left", str(root / "belt_left*.png"), "--belt-right",
                    str(root / "belt_right*.png"), "--json"))
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    report = json.loads(captured.out.strip().splitlines()[-1])
    for key in ("rms_px", "views_used", "views_rejected", "baseline_m"):
        assert key in report
    assert report["views_used"] + report["views_held_out"] == 12 and report["views_rejected"] == 0
    assert report["rms_px"] < 0.3
    Cl = plate.raw_camera_from_world(rig, "left")
    Cr = plate.raw_camera_from_world(rig, "right")
    assert abs(report["baseline_m"] - np.linalg.norm((Cr @ np.linalg.inv(Cl))[:3, 3])) < 0.0005
    assert report["rect_row_median_px_holdout"] < 0.1
    assert "reprojection error" in captured.out and "baseline" in captured.out

    import yaml

    for side, cam in (("left", rig.left), ("right", rig.right)):
        data = yaml.safe_load((out / f"{side}.yaml").read_text())
        assert list(data) == list(ROS_KEYS)
        assert data["camera_matrix"]["rows"] == 3 and len(data["projection_matrix"]["data"]) == 12
        back = read_camera_info_yaml(out / f"{side}.yaml")
        assert (back.width, back.height) == SIZE
        assert np.allclose(back.K[[0, 1], [0, 1]], cam.K[[0, 1], [0, 1]], rtol=0.005)
    model = StereoCameraModel.load(out / "camera.yaml")       # what perception_node / record_scenes read
    assert model.left.is_distorted and abs(model.baseline - report["baseline_m"]) < 1e-9
    # the belt pose: the left camera 0.80 m above the belt (world z), world z = 0 on the belt
    assert abs(model.world_from_left_optical[2, 3] - 0.80) < 0.002
    rect = StereoCameraModel.load(out / "camera_rectified.yaml")
    assert not rect.left.is_distorted and np.allclose(rect.left.P, model.left.P)


def test_bag_input(dataset, tmp_path, capsys):
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    from grasp_fce_perception.image_conversion import fill_image
    from grasp_fce_robot_sim.bags.bag_io import BagWriter

    root, _ = dataset
    bag_dir = tmp_path / "calib_bag"
    with BagWriter(str(bag_dir), storage="mcap") as bag:
        for topic in ("/stereo/left/image_raw", "/stereo/right/image_raw"):
            bag.add_topic(topic, "sensor_msgs/msg/Image", qos="sensor_data")
        for i in range(12):
            stamp = 1_700_000_000_000_000_000 + i * 500_000_000
            for side in ("left", "right"):
                msg = fill_image(Image(), cv2.imread(str(root / f"{side}{i}.png"))[:, :, ::-1])
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                bag.write(f"/stereo/{side}/image_raw", stamp + (1000 if side == "right" else 0),
                          serialize_message(msg))
    rc = main(["--bag", str(bag_dir), "--pattern", "chessboard", "--grid", "9x6", "--spacing", "0.035",
               "--out", str(tmp_path / "out"), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    report = json.loads(captured.out.strip().splitlines()[-1])
    assert report["views_used"] + report["views_held_out"] == 12
    assert "not measured" in " ".join(report["warnings"])   # no belt view: the pose is kept from camera.yaml
    rc = main(["--bag", str(bag_dir), "--left-topic", "/camera/left/image_raw", "--pattern", "chessboard",
               "--grid", "9x6", "--spacing", "0.035", "--out", str(tmp_path / "out2")])
    err = capsys.readouterr().err
    assert rc == 2 and "no topic /camera/left/image_raw" in err and "/stereo/left/image_raw" in err
    assert not (tmp_path / "out2").exists()


def _previous_result(out: Path) -> dict[Path, str]:
    out.mkdir(parents=True, exist_ok=True)
    files = {out / "left.yaml": "previous left\n", out / "camera.yaml": "previous camera\n"}
    for f, text in files.items():
        f.write_text(text)
    return files


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(src, dst)


def _case_no_pattern(root: Path, tmp: Path) -> list[str]:
    blank = np.full((SIZE[1], SIZE[0], 3), 128, np.uint8)
    (tmp / "in").mkdir()
    for i in range(6):
        for side in ("left", "right"):
            cv2.imwrite(str(tmp / "in" / f"{side}{i}.png"), blank)
    return ["--left", str(tmp / "in" / "left*.png"), "--right", str(tmp / "in" / "right*.png")]


def _case_too_few(root: Path, tmp: Path) -> list[str]:
    for i in range(3):
        for side in ("left", "right"):
            _link(root / f"{side}{i}.png", tmp / "in" / f"{side}{i}.png")
    return ["--left", str(tmp / "in" / "left*.png"), "--right", str(tmp / "in" / "right*.png")]


def _case_sizes(root: Path, tmp: Path) -> list[str]:
    for i in range(8):
        for side in ("left", "right"):
            img = cv2.imread(str(root / f"{side}{i}.png"))
            if side == "right" and i == 5:
                img = cv2.resize(img, (800, 600))
            (tmp / "in").mkdir(exist_ok=True)
            cv2.imwrite(str(tmp / "in" / f"{side}{i}.png"), img)
    return ["--left", str(tmp / "in" / "left*.png"), "--right", str(tmp / "in" / "right*.png")]


def _case_counts(root: Path, tmp: Path) -> list[str]:
    for i in range(8):
        _link(root / f"left{i}.png", tmp / "in" / f"left{i}.png")
        if i < 7:
            _link(root / f"right{i}.png", tmp / "in" / f"right{i}.png")
    return ["--left", str(tmp / "in" / "left*.png"), "--right", str(tmp / "in" / "right*.png")]


def _case_no_files(root: Path, tmp: Path) -> list[str]:
    return ["--left", str(tmp / "nothing" / "left*.png"), "--right", str(root / "right*.png")]


@pytest.mark.parametrize("case,message", [
    (_case_no_pattern, "0 usable view pair(s) of 6"),
    (_case_too_few, "3 usable view pair(s) of 3, at least 5 needed"),
    (_case_sizes, "different sizes"),
    (_case_counts, "8 left and 7 right images do not pair"),
    (_case_no_files, "no image files"),
])
def test_bad_input_gives_one_line_exit_2_and_leaves_earlier_files(dataset, tmp_path, capsys, case, message):
    root, _ = dataset
    out = tmp_path / "result"
    previous = _previous_result(out)
    args = [*case(root, tmp_path), "--pattern", "chessboard", "--grid", "9x6", "--spacing", "0.035",
            "--out", str(out)]
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    errors = [line for line in err if ": error:" in line]
    assert len(errors) == 1 and message in errors[0] and "nothing written" in errors[0], err
    for f, text in previous.items():
        assert f.read_text() == text
    assert sorted(p.name for p in out.iterdir()) == sorted(f.name for f in previous)


@pytest.mark.parametrize("argv,message", [
    (["--grid", "9by6"], "COLSxROWS"),
    (["--grid", "1x6"], "at least 2 points"),
    (["--spacing", "-0.01"], "positive length"),
])
def test_bad_plate_arguments(dataset, tmp_path, capsys, argv, message):
    root, _ = dataset
    base = {"--grid": "9x6", "--spacing": "0.035"}
    base.update(dict(zip(argv[::2], argv[1::2], strict=True)))
    rc = main(["--left", str(root / "left*.png"), "--right", str(root / "right*.png"), "--pattern", "chessboard",
               "--grid", base["--grid"], "--spacing", base["--spacing"], "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_write_atomically_leaves_old_files_when_one_write_fails(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("old a\n")
    with pytest.raises(TypeError):
        write_atomically({a: "new a\n", b: 42})        # the second file cannot be written
    assert a.read_text() == "old a\n" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml"]      # no temporary left behind
    write_atomically({a: "new a\n", b: "new b\n"})
    assert a.read_text() == "new a\n" and b.read_text() == "new b\n"


def test_a_file_that_is_not_a_ros_calibration_is_refused_naming_what_is_missing(tmp_path):
    f = tmp_path / "left.yaml"
    f.write_text("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1,0,0,0,1,0,0,0,1]}\n")
    with pytest.raises(CameraModelError, match="missing distortion_model, distortion_coefficients"):
        read_camera_info_yaml(f)
