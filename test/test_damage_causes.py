"""benchmarks/damage_causes.py: each fallen cluster goes into the class where the pile-order chain broke,
each once per batch, and a watched world reports its picks with the "rests on" of before the pick."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from damage_causes import DAMAGE_CAUSES, DamageLedger, FrameRecord, damage_cause, regions_meet

VIS, STALK = 2000, 150


def _labels(gap: int) -> np.ndarray:
    """Region 1 left, region 2 right of it, `gap` px of background between them."""
    lab = np.zeros((60, 120), np.int32)
    lab[10:50, 10:50] = 1
    lab[10:50, 50 + gap:90 + gap] = 2
    return lab


def _frame(gap: int = 0, lying_on: tuple[int, ...] = (), upper_target: bool = True) -> FrameRecord:
    """World cluster 7 (target 1, region 1) under world cluster 8 (target 2, region 2)."""
    return FrameRecord(visible_px={7: 9000, 8: 5000}, stalk_px={7: 400, 8: 300},
                       target_of={7: 1, **({8: 2} if upper_target else {})}, lying_on={1: lying_on, 2: ()},
                       region_of={1: 1, 2: 2}, labels=_labels(gap), band_px=2)


def test_regions_meet_within_the_band_only():
    assert regions_meet(_labels(0), 1, 2, 2)
    assert regions_meet(_labels(1), 1, 2, 2)          # one background column between them: within 2 px
    assert not regions_meet(_labels(3), 1, 2, 2)
    assert not regions_meet(_labels(0), 1, 3, 2)      # a label that is not there


def test_each_break_of_the_chain_has_its_class():
    def cause(frame, rested=True, berries_moved=True):
        return damage_cause(8, 7, rested, berries_moved, frame, VIS, STALK)

    assert cause(_frame(), rested=False) == "moved_in_chain"
    assert cause(_frame(), rested=False, berries_moved=False) == "stalk_over_it"     # only its stalk dropped
    assert cause(_frame(lying_on=(2,)), rested=False, berries_moved=False) == "seen_lying_on_it"
    assert cause(_frame(upper_target=False), rested=False, berries_moved=False) == "stalk_seen_no_target"
    assert cause(None) == "picked_not_in_frame"
    f = _frame()
    f.visible_px[8] = VIS - 1
    assert cause(f) == "hidden"
    f = _frame()
    f.stalk_px[8] = STALK
    assert cause(f) == "stalk_hidden"
    assert cause(_frame(upper_target=False)) == "stalk_seen_no_target"
    assert cause(_frame(lying_on=(2,))) == "seen_lying_on_it"
    assert cause(_frame(gap=0)) == "border_step_small"
    assert cause(_frame(gap=20)) == "no_shared_border"
    f = _frame()
    del f.target_of[7]
    assert cause(f) == "picked_not_in_frame"


class _Cluster:
    def __init__(self) -> None:
        self.berry_centres = np.zeros((3, 3))


class _World:
    """Cluster 2 rests on 1, cluster 3 on 2, cluster 4's stalk lies over 1; removing 1 drops 2 and 3
    (their berries move) and 4's stalk (its berries stay)."""

    def __init__(self) -> None:
        self.rests = {1: set(), 2: {1}, 3: {2}, 4: set()}
        self.clusters = {c: _Cluster() for c in self.rests}

    def rests_on_map(self) -> dict[int, set[int]]:
        return {c: set(u) for c, u in self.rests.items()}

    def remove(self, cid: int) -> list[int]:
        del self.rests[cid], self.clusters[cid]
        for c in (2, 3):
            self.rests[c] = set()
            self.clusters[c].berry_centres = self.clusters[c].berry_centres + np.array([0.0, 0.0, -0.01])
        return [2, 3, 4]


def test_a_watched_world_reports_each_fallen_cluster_once_per_batch():
    ledger = DamageLedger(VIS, STALK)
    ledger.frame = FrameRecord(visible_px={1: 9000, 2: 9000, 3: 100, 4: 9000}, stalk_px={1: 400, 2: 400, 3: 0, 4: 300},
                               target_of={1: 1, 2: 2, 4: 4}, lying_on={1: (2,), 2: (), 4: ()},
                               region_of={1: 1, 2: 2, 4: 4}, labels=_labels(0))
    world = ledger.watch(_World(), batch_id=4)
    assert world.remove(1) == [2, 3, 4]
    assert ledger.counts["seen_lying_on_it"] == 1       # 2 rested on 1 and was seen lying on it
    assert ledger.counts["moved_in_chain"] == 1         # 3 rested on 2, not on 1
    assert ledger.counts["stalk_over_it"] == 1          # 4's stalk lay over 1, not seen lying on it
    ledger.pick(4, 2, {3: {2}}, {3}, {3})                # 3 falls again in the same batch: counted once
    assert sum(ledger.counts.values()) == 3
    ledger.pick(5, 2, {3: {2}}, {3}, {3})                # ... and again in the next batch
    assert sum(ledger.counts.values()) == 4 and set(ledger.counts) == set(DAMAGE_CAUSES)
