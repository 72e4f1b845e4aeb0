"""bag_play's pure parts of issue 13: pause/play-next/rate control, the discovery-wait rule, regex topic
selection, --clock without the bag's /clock, --playback-duration, progress lines. No rclpy."""

from __future__ import annotations

import threading
import time

import pytest

from grasp_fce_robot_sim.bags.bag_play_control import PlaybackControl
from grasp_fce_robot_sim.bags.bag_play_discovery import DiscoveryWait, GraphSnapshot
from grasp_fce_robot_sim.bags.bag_playback import PlaybackClock, PlaybackError, end_time_ns, plan_topics
from grasp_fce_robot_sim.bags.bag_progress import (
    batch_progress_line,
    eta_seconds,
    format_seconds,
    playback_progress_line,
)
from grasp_fce_robot_sim.bags.bag_qos import QosProfile

BAG = {
    "/stereo/left/image_raw": ("sensor_msgs/msg/Image", 4, [QosProfile()]),
    "/stereo/right/image_raw": ("sensor_msgs/msg/Image", 4, [QosProfile()]),
    "/stereo/left/camera_info": ("sensor_msgs/msg/CameraInfo", 4, [QosProfile()]),
    "/sim/ground_truth": ("grasp_fce_msgs/msg/SceneTruth", 4, [QosProfile()]),
    "/clock": ("rosgraph_msgs/msg/Clock", 40, [QosProfile()]),
}


class FakeTime:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------ topic selection
def test_regex_selection_is_a_full_match_united_with_topics_and_excludes_win():
    plans, warnings = plan_topics(BAG, topics_regex=r"/stereo/.*/image_raw")
    assert [p.bag_topic for p in plans] == ["/stereo/left/image_raw", "/stereo/right/image_raw"]
    plans, _ = plan_topics(BAG, topics_regex="/stereo")  # a prefix is not a full match
    assert plans == []
    plans, _ = plan_topics(BAG, selected=["/sim/ground_truth"], topics_regex=r"/stereo/left/.*")
    assert [p.bag_topic for p in plans] == ["/stereo/left/image_raw", "/stereo/left/camera_info", "/sim/ground_truth"]
    plans, _ = plan_topics(BAG, topics_regex=r"/stereo/.*", exclude_regex=r".*camera_info")
    assert [p.bag_topic for p in plans] == ["/stereo/left/image_raw", "/stereo/right/image_raw"]
    plans, _ = plan_topics(BAG, exclude_regex=r"/stereo/.*|/clock")
    assert [p.bag_topic for p in plans] == ["/sim/ground_truth"]
    _, warnings = plan_topics(BAG, topics_regex=r"/lidar/.*")
    assert any("matches no topic" in w for w in warnings)


def test_a_bad_regex_is_refused_naming_the_option():
    with pytest.raises(PlaybackError, match=r"--topics-regex '\(' is not a valid regular expression"):
        plan_topics(BAG, topics_regex="(")
    with pytest.raises(PlaybackError, match=r"--exclude-regex '\[a' is not a valid"):
        plan_topics(BAG, exclude_regex="[a")


def test_clock_option_leaves_out_the_bags_own_clock_also_when_remapped_onto_it():
    plans, warnings = plan_topics(BAG, publish_clock=True)
    assert "/clock" not in [p.bag_topic for p in plans] and len(plans) == 4
    assert any("not replaying the bag's /clock" in w for w in warnings)
    plans, _ = plan_topics(BAG)
    assert "/clock" in [p.bag_topic for p in plans]
    bag = {"/sim_time": ("rosgraph_msgs/msg/Clock", 3, [QosProfile()]), **{k: BAG[k] for k in ["/sim/ground_truth"]}}
    plans, _ = plan_topics(bag, remaps={"/sim_time": "/clock"}, publish_clock=True)
    assert [p.bag_topic for p in plans] == ["/sim/ground_truth"]
    plans, _ = plan_topics(bag, remaps={"/sim_time": "/old_clock"}, publish_clock=True)
    assert len(plans) == 2


def test_playback_duration_bounds_the_bag_time_played():
    assert end_time_ns(5_000_000_000, 20_000_000_000, 0.0) == 20_000_000_000
    assert end_time_ns(5_000_000_000, 20_000_000_000, 2.5) == 7_500_000_000
    assert end_time_ns(5_000_000_000, 20_000_000_000, 100.0) == 20_000_000_000
    with pytest.raises(PlaybackError, match="playback-duration"):
        end_time_ns(0, 1, -1.0)


# ------------------------------------------------------------------ pause and clock
def test_clock_stands_still_while_paused_and_goes_on_without_a_jump():
    now = FakeTime()
    clock = PlaybackClock(bag_start_ns=1_000_000_000, rate=2.0, now=now)
    now.t += 1.0
    assert clock.bag_now_ns() == 3_000_000_000
    clock.pause()
    now.t += 10.0
    assert clock.bag_now_ns() == 3_000_000_000
    assert clock.seconds_until(3_500_000_000) == float("inf")
    clock.set_rate(1.0)  # while paused: no time passes
    now.t += 5.0
    clock.resume()
    assert clock.bag_now_ns() == 3_000_000_000
    now.t += 0.25
    assert clock.bag_now_ns() == 3_250_000_000
    assert clock.seconds_until(3_500_000_000) == pytest.approx(0.25)
    clock.jump_to(9_000_000_000)
    assert clock.bag_now_ns() == 9_000_000_000


def _player_thread(control: PlaybackControl, stamps: list[int], out: list) -> threading.Thread:
    """What bag_play's playback thread does with a list of message stamps."""

    def run() -> None:
        control.restart(stamps[0])
        for stamp in stamps:
            how = control.wait_until_due(stamp)
            if how == "stopped":
                break
            out.append((stamp, how, time.monotonic()))
            if how == "next":
                control.served("/topic", stamp)
        control.finish()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_start_paused_play_next_then_resume():
    stamps = [0, 1_000_000_000, 2_000_000_000, 2_010_000_000, 2_020_000_000]
    control = PlaybackControl(PlaybackClock(0, rate=1.0), start_paused=True)
    out: list = []
    thread = _player_thread(control, stamps, out)
    time.sleep(0.3)
    assert out == []  # paused from the start: nothing goes out
    ok, text = control.play_next()
    assert ok and "at bag time 0 ns" in text and [o[:2] for o in out] == [(0, "next")]
    ok, text = control.play_next()  # the next one, 1 s of bag time later, at once
    assert ok and [o[:2] for o in out][-1] == (1_000_000_000, "next")
    assert control.bag_now_ns() == 1_000_000_000  # bag time jumped to the message played
    assert control.paused
    t0 = time.monotonic()
    assert control.resume()
    thread.join(5.0)
    assert [o[0] for o in out] == stamps and [o[1] for o in out[2:]] == ["due"] * 3
    assert out[2][2] - t0 == pytest.approx(1.0, abs=0.25)  # 1 s of bag time after the played-next message
    ok, text = control.play_next()
    assert not ok and "ended" in text


def test_play_next_while_playing_is_refused_and_pause_toggle_report_state():
    control = PlaybackControl(PlaybackClock(0))
    ok, text = control.play_next(timeout=0.1)
    assert not ok and "only while paused" in text
    assert control.pause() and not control.pause()
    assert control.paused
    assert control.toggle_paused() is False and not control.paused
    assert control.toggle_paused() is True and control.paused
    assert control.resume() and not control.resume()
    ok, text = PlaybackControl(PlaybackClock(0), start_paused=True).play_next(timeout=0.1)
    assert not ok and "did not take the request" in text  # no playback thread


def test_set_rate_wakes_the_waiting_thread_and_stop_ends_it():
    control = PlaybackControl(PlaybackClock(0, rate=1.0))
    out: list = []
    t0 = time.monotonic()
    thread = _player_thread(control, [0, 4_000_000_000, 60_000_000_000], out)
    time.sleep(0.2)
    control.set_rate(20.0)  # the 4 s message is due 0.2 s of bag time later / 20 -> about 0.2 + 0.19 s
    time.sleep(0.6)
    assert [o[0] for o in out] == [0, 4_000_000_000]
    assert out[1][2] - t0 == pytest.approx(0.39, abs=0.2)
    with pytest.raises(PlaybackError):
        control.set_rate(0.0)
    control.stop()
    thread.join(2.0)
    assert not thread.is_alive() and len(out) == 2


def test_sleep_is_cut_short_by_stop():
    control = PlaybackControl(PlaybackClock(0))
    assert control.sleep(0.05) is False
    threading.Timer(0.1, control.stop).start()
    t0 = time.monotonic()
    assert control.sleep(10.0) is True and time.monotonic() - t0 < 2.0


# ------------------------------------------------------------------ discovery wait
def _snap(nodes=("/bag_play",), known=(0,), matched=(0,)) -> GraphSnapshot:
    return GraphSnapshot(frozenset(nodes), tuple(known), tuple(matched))


def test_discovery_wait_ends_once_a_matched_picture_stood_still():
    wait = DiscoveryWait(start=0.0, timeout=2.0, settle=0.5)
    assert wait.update(0.0, _snap()) is None
    assert wait.update(0.4, _snap()) is None  # nothing matched: stillness alone is not enough
    assert wait.update(0.6, _snap(("/bag_play", "/sub"), (1,), (0,))) is None  # known, not matched yet
    assert wait.update(0.7, _snap(("/bag_play", "/sub"), (1,), (1,))) is None
    assert wait.update(1.1, _snap(("/bag_play", "/sub"), (1,), (1,))) is None  # 0.4 s still
    assert wait.update(1.2, _snap(("/bag_play", "/sub"), (1,), (1,))) == "settled"


def test_discovery_wait_restarts_its_settle_time_on_every_change_and_times_out():
    wait = DiscoveryWait(start=0.0, timeout=2.0, settle=0.5)
    assert wait.update(0.1, _snap(("/a", "/b"), (1, 0), (1, 0))) is None
    assert wait.update(0.5, _snap(("/a", "/b", "/c"), (1, 1), (1, 0))) is None  # a new node: not settled
    assert wait.update(0.9, _snap(("/a", "/b", "/c"), (1, 1), (1, 1))) is None
    assert wait.update(1.45, _snap(("/a", "/b", "/c"), (1, 1), (1, 1))) == "settled"
    lonely = DiscoveryWait(start=0.0, timeout=2.0, settle=0.5)
    assert lonely.update(1.9, _snap()) is None
    assert lonely.update(2.0, _snap()) == "timeout"
    with pytest.raises(ValueError):
        DiscoveryWait(0.0, -1.0)


# ------------------------------------------------------------------ progress
def test_eta_and_progress_lines():
    assert eta_seconds(0, 5, 3.0) is None
    assert eta_seconds(2, 5, 4.0) == pytest.approx(6.0)
    assert eta_seconds(5, 5, 4.0) == 0.0
    assert format_seconds(None) == "?" and format_seconds(12.34) == "12.3 s"
    assert format_seconds(245) == "4 min 05 s" and format_seconds(3725) == "1 h 02 min"
    line = batch_progress_line(2, 5, 4.0, "(id 7, 2 frames)")
    assert line == "batch 2/5 (40%) (id 7, 2 frames); elapsed 4.0 s, ETA 6.0 s"
    assert playback_progress_line("playing", 3.0, 9.0, 6, 20, 1.0) == (
        "[playing] bag time 3.0/9.0 s (33%), 6/20 messages published, rate 1"
    )
    assert playback_progress_line("paused", 9.5, 9.0, 7, None, 2.5, loop=3) == (
        "[paused] bag time 9.5/9.0 s (100%), 7 messages published, rate 2.5, loop 3"
    )
