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
    def cause(frame, rested=True):
        return damage_cause(8, 7, rested, frame, VIS, STALK)

    assert cause(_frame(), rested=False) == "moved_not_resting"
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


class _World:
    """Cluster 2 rests on 1, cluster 3 on 2; removing 1 moves 2 and 3."""

    def __init__(self) -> None:
        self.rests = {1: set(), 2: {1}, 3: {2}}

    def rests_on_map(self) -> dict[int, set[int]]:
        return {c: set(u) for c, u in self.rests.items()}

    def remove(self, cid: int) -> list[int]:
        del self.rests[cid]
        moved = [c for c in self.rests if c != cid]
        for c in moved:
            self.rests[c] = set()
        return moved


def test_a_watched_world_reports_each_fallen_cluster_once_per_batch():
    ledger = DamageLedger(VIS, STALK)
    ledger.frame = FrameRecord(visible_px={1: 9000, 2: 9000, 3: 100}, stalk_px={1: 400, 2: 400, 3: 0},
                               target_of={1: 1, 2: 2}, lying_on={1: (2,), 2: ()}, region_of={1: 1, 2: 2},
                               labels=_labels(0))
    world = ledger.watch(_World(), batch_id=4)
    assert sorted(world.remove(1)) == [2, 3]
    assert ledger.counts["seen_lying_on_it"] == 1       # 2 rested on 1 and was seen lying on it
    assert ledger.counts["moved_not_resting"] == 1      # 3 rested on 2, not on 1
    ledger.pick(4, 2, {3: {2}}, {3})                     # 3 falls again in the same batch: counted once
    assert sum(ledger.counts.values()) == 2
    ledger.pick(5, 2, {3: {2}}, {3})                     # ... and again in the next batch
    assert sum(ledger.counts.values()) == 3 and set(ledger.counts) == set(DAMAGE_CAUSES)
