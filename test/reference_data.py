"""Where the reference material (the article's Table 1, real rosbag2 samples) lies.

The project carries both as package test data: Table 1 beside the evaluator's
tests, the ros2/rosbag2 sample bags (Apache-2.0, see their README) beside the
simulator's. The repository-level tests use the same files.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_TABLE1 = ROOT / "src" / "grasp_fce_evaluator" / "test" / "data" / "paper_table1.json"
ROSBAG2_SAMPLES = ROOT / "src" / "grasp_fce_robot_sim" / "test" / "data" / "rosbag2_samples"
