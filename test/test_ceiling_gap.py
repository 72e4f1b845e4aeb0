"""benchmarks/ceiling_gap.py: the clusters the ceiling sorts and a line leaves, by why the line left them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from ceiling_gap import GAP_CATEGORIES, add, classify, gap_to_ceiling, pinned_by  # noqa: E402

from grasp_fce_robot_sim.robot.batch_report import BatchReport  # noqa: E402


def _report(batch: int, left: dict[int, tuple[str, str]]) -> BatchReport:
    counts: dict[str, int] = {}
    for reason, _ in left.values():
        counts[reason] = counts.get(reason, 0) + 1
    return BatchReport(batch, 6, 6 - len(left), 0, 6, 0, counts,
                       tuple(f"cluster {cid}: {text}" for cid, (_, text) in left.items()),
                       left_ids={cid: reason for cid, (reason, _) in left.items()})


def test_each_cluster_the_ceiling_sorted_and_the_line_left_is_counted_once_by_why():
    line = [_report(1, {2: ("failed", "failed, no retry offered (1 of 5, last: FAILED_PINNED: cluster(s) [3] rest "
                                      "on it)"),
                        3: ("never_seen", "never seen with a stalk"),
                        4: ("not_taken", "targeted but not taken (last refusal: cluster 4: the planner predicts the "
                                         "pose to fail (score -6.1 mm, below -5.0 mm))")}),
            _report(2, {1: ("attempts_used", "attempts used up (5 of 5, last: FAILED_STALK_TOO_SHORT: only 5 mm)"),
                        5: ("not_taken", "targeted but not taken")})]
    ceiling = [_report(1, {}), _report(2, {6: ("never_seen", "never seen with a stalk")})]
    gap = gap_to_ceiling(line, ceiling)
    assert {k: v for k, v in gap.items() if v} == {"pinned": 1, "never_seen": 1, "predicted_to_fail": 1,
                                                    "stalk_too_short": 1, "not_taken": 1,
                                                    "line_sorted_ceiling_left": 1, "pinned_under.never_seen": 1}
    # cluster 3 is lost to both, so it is no gap; the difference in sorted clusters is accounted for
    # cluster 2 was pinned by 3, which the line never saw; 6 the line sorted and the ceiling did not
    lost = sum(gap[c] for c in GAP_CATEGORIES)
    assert lost - gap["line_sorted_ceiling_left"] == sum(r.sorted for r in ceiling) - sum(r.sorted for r in line)
    assert add(gap, gap)["pinned"] == 2


def test_classify_names_the_failure_and_the_refusal_and_refuses_an_unknown_reason():
    assert classify("failed", "failed, no retry offered (2 of 5, last: FAILED_FINGER_COLLISION: the fingers "
                              "would hit cluster(s) [4])") == "finger_collision"
    assert classify("failed", "failed, no retry offered (1 of 5, last: FAILED_NOT_FOUND: no cluster)") == \
        "other_failure"
    assert classify("not_taken", "targeted but not taken (last refusal: target 3 grasps the same cluster as "
                                 "target 1)") == "refused_other"
    assert classify("unreachable", "unreachable (joint 2 beyond its range)") == "unreachable"
    assert pinned_by("failed, no retry offered (1 of 5, last: FAILED_PINNED: cluster(s) [3, 7] (379 g) rest on "
                     "it (205 g): it is pinned)") == [3, 7]
    assert pinned_by("attempts used up (5 of 5, last: FAILED_FINGER_COLLISION: cluster(s) [4])") == []
    with pytest.raises(ValueError, match="unknown left-on-belt reason 'lost'"):
        classify("lost", "")


def test_a_batch_the_ceiling_did_not_run_is_an_error():
    with pytest.raises(ValueError, match="no batch 2"):
        gap_to_ceiling([_report(2, {})], [_report(1, {})])


def test_a_never_seen_cluster_whose_stalk_never_showed_is_counted_as_hidden():
    line = [_report(1, {2: ("failed", "failed, no retry offered (1 of 5, last: FAILED_PINNED: cluster(s) [3] rest "
                                      "on it)"),
                        3: ("never_seen", "never seen with a stalk"), 4: ("never_seen", "never seen with a stalk")})]
    ceiling = [_report(1, {})]
    gap = gap_to_ceiling(line, ceiling, stalk_seen={(1, 4)})                 # 3's stalk never showed
    assert gap["never_seen"] == 2 and gap["never_seen.stalk_hidden"] == 1
    assert gap["pinned_under.never_seen_stalk_hidden"] == 1 and "pinned_under.never_seen" not in gap
    assert "never_seen.stalk_hidden" not in gap_to_ceiling(line, ceiling)      # without what the camera saw
