"""benchmarks/bench_line.py: the in-process line gives the counts of its JSON keys, its ceiling is the
pure ceiling's, a perception override reaches the pipeline, and bad overrides are refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_line.py"
KEYS = {"on_belt", "sorted", "damaged", "attempts", "successes", "refused", "left_on_belt", "eq37_held",
        "pick_cycle_s", "sorted_per_min", "grasp_outcomes", "grasp_outcomes_by_plan_score"}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=600)


def _ceiling(family: str, seed: int, batches: int) -> tuple[int, int]:
    from dataclasses import replace

    from grasp_fce_robot_sim.line_description import cycle_overrides
    from grasp_fce_robot_sim.robot.closed_loop_ceiling import run_ceiling
    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.world.scene_generator import generate_batch, load_world_config

    config = load_robot_config(ROOT / "config" / "gripper.yaml", ROOT / "config" / "robot.yaml")
    config = replace(config, cycle=replace(config.cycle, **cycle_overrides(batches, family, seed, 0, 0.0, True)))
    world_config = load_world_config(ROOT / "config" / "world.yaml")
    reports = run_ceiling(config, lambda b: generate_batch(family, seed, b, None, config=world_config))
    return sum(r.on_belt for r in reports), sum(r.sorted for r in reports)


@pytest.mark.slow
def test_json_counts_and_the_ceiling_match_the_pure_ceiling():
    out = _run("--family", "robot_pose", "--seed", "3", "--batches", "1", "--frames", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    line, ceiling = report["methods"]["improved_fce"], report["methods"]["ceiling"]
    assert set(line) >= KEYS and set(ceiling) >= KEYS
    assert (ceiling["on_belt"], ceiling["sorted"]) == _ceiling("robot_pose", 3, 1)
    assert line["on_belt"] == ceiling["on_belt"]
    assert 0 < line["sorted"] == line["successes"] <= line["attempts"]
    assert line["sorted"] + sum(line["left_on_belt"].values()) == line["on_belt"]
    for method in (line, ceiling):                     # every grasp counted once, by its outcome
        assert sum(method["grasp_outcomes"].values()) == method["attempts"]
        assert method["grasp_outcomes"].get("SUCCESS", 0) == method["sorted"]
        bands = method["grasp_outcomes_by_plan_score"]        # ... and once within its planner-score band
        assert sum(sum(g.values()) for g in bands.values()) == method["attempts"]
    assert set(ceiling["grasp_outcomes_by_plan_score"]) <= {"none"}   # the ceiling's targets carry no score
    assert set(line["grasp_outcomes_by_plan_score"]) - {"none"}         # the line's do
    assert report["frame_ms_median"] > 0 and "frame 1: present" in out.stdout
    # the gap to the ceiling accounts for the difference in sorted clusters, cluster by cluster
    gap = report["gap_to_ceiling"]["improved_fce"]
    lost = sum(v for k, v in gap.items() if k != "line_sorted_ceiling_left")
    assert lost - gap["line_sorted_ceiling_left"] == ceiling["sorted"] - line["sorted"]
    assert "gap to the ceiling, improved_fce:" in out.stdout


@pytest.mark.slow
def test_a_perception_override_reaches_the_pipeline():
    """A stalk search that needs a 150 mm stalk (longer than any peduncle of the world) finds none, so
    nothing is targeted and nothing is sorted: the override reached the pipeline."""
    out = _run("--family", "robot_pose", "--seed", "3", "--batches", "1", "--methods", "improved_fce",
               "--set", "stalk.min_length_mm=150", "--json")
    assert out.returncode == 0, out.stderr
    line = json.loads(out.stdout.strip().splitlines()[-1])["methods"]["improved_fce"]
    assert line["sorted"] == 0 and line["attempts"] == 0 and line["left_on_belt"]["never_seen"] == line["on_belt"]


def test_bad_overrides_are_refused_with_the_name():
    out = _run("--set", "stalk.no_such_thing=1")
    assert out.returncode != 0 and "stalk.no_such_thing" in out.stderr
    out = _run("--set", "stalk.min_length_mm=-5")
    assert out.returncode != 0 and "stalk.min_length_mm" in out.stderr


@pytest.mark.slow
def test_the_true_regions_reach_the_pipeline():
    """--true-regions: perception on the renderer's true regions, and the run says it used them; a batch
    of separated clusters (robot_pose seed 3, batch 1: the segmentation cuts two of its lone clusters) is
    sorted all but at most two."""
    out = _run("--family", "robot_pose", "--seed", "3", "--batches", "1", "--methods", "improved_fce",
               "--true-regions", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["true_regions"] is True and "the TRUE regions" in out.stdout
    line = report["methods"]["improved_fce"]
    assert line["sorted"] >= line["on_belt"] - 2 and line["attempts"] >= line["sorted"] > 0


@pytest.mark.slow
def test_saved_frames_hold_every_frame_with_its_truth_and_make_training_examples(tmp_path: Path):
    """--save-frames DIR: one .npz per frame perception saw, each with the rendered pair, the true labels
    (the clusters present and no other), and the clusters the targets named; make_data.py --frames turns
    each into the region net's input and labels at its resolution."""
    import numpy as np

    frames = tmp_path / "frames"
    out = _run("--family", "robot_pose", "--seed", "3", "--batches", "1", "--methods", "improved_fce",
               "--frames", "--save-frames", str(frames))
    assert out.returncode == 0, out.stderr
    files = sorted(frames.glob("*.npz"))
    assert len(files) == out.stdout.count(": present [") > 1
    first = np.load(files[0])
    assert first["left"].shape == first["right"].shape == (960, 1280, 3)
    assert set(np.unique(first["label"])) - {0} == set(first["present"].tolist())
    assert set(first["targets"].tolist()) - {0} <= set(first["present"].tolist())
    assert len(np.load(files[-1])["present"]) < len(first["present"])          # clusters left the belt
    data = tmp_path / "data"
    made = subprocess.run([sys.executable, str(ROOT / "scripts" / "region_net" / "make_data.py"), "--out", str(data),
                           "--frames", str(frames)], capture_output=True, text=True, timeout=600)
    assert made.returncode == 0, made.stderr
    examples = sorted(data.glob("line_*.npz"))
    assert len(examples) == len(files)
    ex = np.load(examples[0])
    assert ex["x"].shape == (6, 240, 320) and ex["label"].shape == (240, 320)
    assert set(np.unique(ex["label"])) - {0} <= set(first["present"].tolist())


@pytest.mark.slow
def test_explain_damage_puts_every_damaged_cluster_in_one_cause():
    """position_constraints seed 3, one batch, damages clusters (2 on 2026-12-25): the causes sum to the
    line's damaged count, and without the flag the key is absent and the counts are the same."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from damage_causes import DAMAGE_CAUSES

    args = ("--family", "position_constraints", "--seed", "3", "--batches", "1", "--methods", "improved_fce", "--json")
    out = _run(*args, "--explain-damage")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    line, causes = report["methods"]["improved_fce"], report["damage_causes"]["improved_fce"]
    assert set(causes) == set(DAMAGE_CAUSES)
    assert line["damaged"] > 0 and sum(causes.values()) == line["damaged"]
    assert f"damaged clusters by cause, improved_fce ({line['damaged']}):" in out.stdout
    plain = _run(*args)
    assert plain.returncode == 0, plain.stderr
    plain_report = json.loads(plain.stdout.strip().splitlines()[-1])
    assert "damage_causes" not in plain_report and plain_report["methods"] == report["methods"]
