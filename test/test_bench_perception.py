"""benchmarks/bench_perception.py: its --json line and its refusal of bad arguments (issue 10 item 6)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_perception.py"
KEYS = {"own_stalk_recall", "false_detection_rate", "stalk_a_p90_mm", "stalk_b_p90_mm", "grasp_on_stalk_rate",
        "time_median_ms"}


def _run(*args: str, cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH), "--cache", str(cache), *args], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_json_is_the_last_line_with_every_key(tmp_path):
    out = _run("--scenes", "1", "--families", "stalk_features", "--belt", "green", "--repeat", "2", "--json",
               cache=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    report = json.loads(lines[-1])
    fam = report["families"]["stalk_features"]
    assert set(fam) >= KEYS
    assert report["belt"] == "green" and report["scenes"] == 1 and report["repeat"] == 2
    assert report["time_median_ms"] > 0 and set(report["stage_median_ms"]) >= {"segmentation", "stalks", "total"}
    speed = report["machine_speed"]      # the machine's speed before and after the frames
    assert all(len(v) == 2 and min(v) > 0 for v in (speed["python_loop_s"], speed["opencv_blur_ms"]))
    assert "machine speed" in out.stdout
    assert report["true_regions"] is False     # the pipeline's own segmentation unless --true-regions
    # separated clusters on a green belt: found with their own stalk, the grasp point on it
    assert fam["own_stalk_recall"] >= 0.75
    assert fam["grasp_on_stalk_rate"] >= 0.75
    assert fam["stalk_a_p90_mm"] < 15.0
    assert "own_stalk_recall" in out.stdout and "per-stage time" in out.stdout   # the human table too


@pytest.mark.slow
def test_explain_accounts_for_every_miss_and_every_false_detection(tmp_path):
    """--explain: the causes add up to the misses and the false detections the benchmark counts."""
    out = _run("--scenes", "2", "--families", "position_constraints", "--seed", "7", "--explain", "--json",
               cache=tmp_path)
    assert out.returncode == 0, out.stderr
    fam = json.loads(out.stdout.strip().splitlines()[-1])["families"]["position_constraints"]
    misses = fam["with_visible_stalk"] - fam["found_own_stalk"]
    assert misses > 0 and fam["false_detections"] > 0           # a stacked pile: there is something to explain
    assert sum(fam["miss_causes"].values()) == misses
    assert sum(fam["false_causes"].values()) == fam["false_detections"]
    assert fam["false_causes"].get("a second detection of one cluster", 0) == fam["duplicates"]
    assert "not found with their own stalk:" in out.stdout
    touching = fam["touching_stalks"]
    assert touching["missed"] <= misses and touching["found"] <= fam["found_own_stalk"]


def test_a_stalk_running_alongside_another_clusters_is_told_from_one_apart():
    sys.path.insert(0, str(BENCH.parent))
    import bench_perception as bp

    label = np.zeros((60, 60), np.int32)
    part = np.zeros((60, 60), np.uint8)
    label[5:55, 10:14] = 1                      # cluster 1's stalk, 4 px wide, 50 px long
    label[5:55, 15:19] = 2                      # cluster 2's, 1 px of belt between them, all along
    label[5:55, 40:44] = 3                      # cluster 3's, far from both
    part[label > 0] = 3
    assert bp._touching_stalk(label, part, 1) and bp._touching_stalk(label, part, 2)
    assert not bp._touching_stalk(label, part, 3)
    label[5:55, 15:19] = 0                      # without cluster 2, cluster 1's stalk is alone
    part[label == 0] = 0
    assert not bp._touching_stalk(label, part, 1)


@pytest.mark.parametrize(("args", "what"), [(("--belt", "purple"), "unknown belt 'purple'"),
                                            (("--families", "nope"), "unknown family 'nope'"),
                                            (("--scenes", "0"), "--scenes must be >= 1"),
                                            (("--repeat", "0"), "--repeat must be >= 1"),
                                            (("--set", "no_such_field=1"), "no config field"),
                                            (("--ab", "depth_split.range_mode=adaptive"), "--ab needs --repeat 2"),
                                            (("--repeat", "2", "--ab", "no_such_field=1"), "--ab: no config field")])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, what):
    out = _run(*args, cache=tmp_path)
    assert out.returncode == 2
    assert what in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_ab_times_a_second_configuration_frame_by_frame_and_keeps_the_first_ones_scores(tmp_path):
    """--ab: both configurations run on every frame, taking turns first; the scores are the first one's."""
    args = ("--scenes", "1", "--families", "robot_pose", "--repeat", "2", "--json")
    plain = _run(*args, cache=tmp_path)
    ab = _run(*args, "--ab", "depth_split.range_mode=adaptive", cache=tmp_path)
    assert plain.returncode == 0 and ab.returncode == 0, plain.stderr + ab.stderr
    p, r = (json.loads(o.stdout.strip().splitlines()[-1]) for o in (plain, ab))
    assert "ab" not in p
    assert r["ab"]["set"] == ["depth_split.range_mode=adaptive"]
    assert r["ab"]["time_median_ms"] > 0 and r["ab"]["time_median_ms_base"] == r["time_median_ms"]
    assert 0.2 < r["ab"]["ratio_median"] < 5.0 and set(r["ab"]["stage_median_ms"]) >= {"depth_split", "total"}
    scores = ("own_stalk_recall", "false_detection_rate", "stalk_a_p90_mm", "stalk_b_p90_mm", "detections")
    assert all(p["families"]["robot_pose"][k] == r["families"]["robot_pose"][k] for k in scores)
    assert "A/B (--ab depth_split.range_mode=adaptive)" in ab.stdout


def test_a_cluster_split_in_two_is_found_by_the_piece_with_its_stalk_whichever_is_published_first():
    sys.path.insert(0, str(BENCH.parent))
    from types import SimpleNamespace

    import bench_perception as bp

    label = np.zeros((40, 80), np.int32)
    label[:, :40] = 1                           # true cluster 1: the left half
    label[:, 40:] = 2                           # true cluster 2: the right half
    regions = np.zeros_like(label)
    regions[:, :20] = 1                         # published region 1: a piece of cluster 1, a sliver as stalk
    regions[:, 20:40] = 2                       # published region 2: the rest of cluster 1, with its stalk
    regions[:, 40:] = 3                         # published region 3: cluster 2 with a stalk 40 mm off
    true_a = {1: np.array([0.10, 0.0, 0.05]), 2: np.array([0.30, 0.0, 0.05])}
    sliver = SimpleNamespace(region_label=1, stalk_a=np.array([0.16, 0.0, 0.05]))
    own = SimpleNamespace(region_label=2, stalk_a=np.array([0.102, 0.0, 0.05]))
    wrong = SimpleNamespace(region_label=3, stalk_a=np.array([0.34, 0.0, 0.05]))
    for order in ([sliver, own, wrong], [own, sliver, wrong]):
        matched, duplicates, nothing = bp.match_detections(order, label, regions, true_a)
        assert matched[1] is own and matched[2] is wrong
        assert (duplicates, nothing) == (1, 0)
    # without the own stalk the first published piece is the match, the other its second detection
    matched, duplicates, _ = bp.match_detections([sliver, wrong], label, regions, true_a)
    assert matched[1] is sliver and duplicates == 0
    regions[:, 40:] = 0                         # a region over the belt only
    belt = SimpleNamespace(region_label=4, stalk_a=np.zeros(3))
    regions[:5, 40:45] = 4
    label[:5, 40:45] = 0
    _, _, nothing = bp.match_detections([own, belt], label, regions, true_a)
    assert nothing == 1
