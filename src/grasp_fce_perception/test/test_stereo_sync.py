"""The pure stereo synchroniser: exact and approximate pairing, queue limits, drop counts."""

from __future__ import annotations

import pytest

from grasp_fce_perception.stereo_sync import STREAMS, StereoSynchronizer


def _feed(sync, stream, stamp):
    return sync.add(stream, stamp, f"{stream}@{stamp}")


def test_exact_pairs_only_identical_stamps_in_any_arrival_order():
    sync = StereoSynchronizer("exact", queue_size=5)
    assert _feed(sync, "right_info", 100) is None
    assert _feed(sync, "left_image", 100) is None
    assert _feed(sync, "left_info", 100) is None
    assert _feed(sync, "right_image", 101) is None          # off by 1 ns: no exact pair
    out = _feed(sync, "right_image", 100)
    assert out is not None and out.stamp_ns == 100
    assert (out.left_image, out.right_image, out.left_info, out.right_info) == (
        "left_image@100", "right_image@100", "left_info@100", "right_info@100")
    assert sync.emitted == 1


def test_exact_discards_older_unmatched_messages_as_dropped():
    sync = StereoSynchronizer("exact", queue_size=5)
    _feed(sync, "left_image", 50)              # its partners never arrive
    for s in STREAMS:
        out = _feed(sync, s, 100)
    assert out is not None and out.stamp_ns == 100
    assert sync.dropped == 1
    assert all(not q for q in sync.queues.values())


def test_approximate_within_slop():
    sync = StereoSynchronizer("approximate", slop_s=0.005, queue_size=5)
    _feed(sync, "left_image", 1_000_000_000)
    _feed(sync, "left_info", 1_000_000_000)
    _feed(sync, "right_info", 1_003_000_000)
    assert _feed(sync, "right_image", 1_010_000_000) is None    # 10 ms > 5 ms slop
    out = _feed(sync, "right_image", 1_004_000_000)
    assert out is not None and out.stamp_ns == 1_000_000_000
    assert out.right_image == "right_image@1004000000"


def test_queue_size_bounds_memory_and_counts_drops():
    sync = StereoSynchronizer("exact", queue_size=3)
    for t in range(10):
        _feed(sync, "left_image", t)
    assert len(sync.queues["left_image"]) == 3
    assert sync.dropped == 7


@pytest.mark.parametrize(("args", "match"), [(("nearest",), "mode"), (("exact", 0.0, 0), "queue_size"),
                                             (("approximate", -1.0), "slop")])
def test_bad_settings_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        StereoSynchronizer(*args)


def test_unknown_stream_is_refused():
    with pytest.raises(ValueError, match="unknown stream"):
        StereoSynchronizer().add("depth", 1, None)
