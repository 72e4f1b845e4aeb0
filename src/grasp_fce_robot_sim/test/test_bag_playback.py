"""Playback decisions (pure): QoS of every metadata version, topic plans, timing."""

from __future__ import annotations

import pytest

from grasp_fce_robot_sim.bags.bag_playback import (
    PlaybackClock,
    PlaybackError,
    missing_stereo_topics,
    parse_remaps,
    plan_topics,
    start_time_ns,
)
from grasp_fce_robot_sim.bags.bag_qos import (
    QOS_PRESETS,
    QosError,
    QosProfile,
    adapt_recorded_offers,
    load_qos_overrides,
    parse_offered_qos,
)

V4_STRING = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 0\n    nsec: 0\n"
    "  lifespan:\n    sec: 10\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n"
    "    nsec: 0\n  avoid_ros_namespace_conventions: false"
)
V9_LIST = [
    {
        "history": "keep_last",
        "depth": 5,
        "reliability": "best_effort",
        "durability": "volatile",
        "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 0, "nsec": 250000000},
        "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 2147483647, "nsec": 4294967295},
        "avoid_ros_namespace_conventions": False,
    }
]


def test_qos_of_old_and_new_metadata_versions():
    (old,) = parse_offered_qos(V4_STRING)
    assert (old.history, old.reliability, old.durability) == ("unknown", "reliable", "transient_local")
    assert old.lifespan_ns == 10_000_000_000 and old.deadline_ns is None and old.liveliness_lease_ns is None
    (new,) = parse_offered_qos(V9_LIST)
    assert (new.depth, new.reliability, new.durability) == (5, "best_effort", "volatile")
    assert new.deadline_ns is None and new.lifespan_ns == 250_000_000 and new.liveliness_lease_ns is None
    assert parse_offered_qos("") == [] and parse_offered_qos(None) == []
    assert parse_offered_qos([QOS_PRESETS["sensor_data"].to_v9_dict()]) == [QOS_PRESETS["sensor_data"]]


def test_bad_qos_names_the_field():
    with pytest.raises(QosError, match=r"reliability: unknown value 'sometimes'"):
        parse_offered_qos([{"reliability": "sometimes"}])
    with pytest.raises(QosError, match=r"depth: must be >= 0"):
        parse_offered_qos([{"depth": -1}])
    with pytest.raises(QosError, match="not valid YAML"):
        parse_offered_qos("- [unbalanced")


def test_replay_qos_follows_the_recorded_offers_like_rosbag2():
    transient = QosProfile(reliability="reliable", durability="transient_local", depth=1, lifespan_ns=5)
    qos, note = adapt_recorded_offers([transient, transient])
    assert (qos.reliability, qos.durability, qos.lifespan_ns, qos.depth, note) == (
        "reliable",
        "transient_local",
        5,
        10,
        None,
    )
    best = QosProfile(reliability="best_effort")
    qos, note = adapt_recorded_offers([best, QosProfile(reliability="reliable")])
    assert qos.reliability == "reliable" and "different reliability" in note
    assert adapt_recorded_offers([]) == (QOS_PRESETS["reliable"], None)


def test_qos_override_file(tmp_path):
    f = tmp_path / "o.yaml"
    f.write_text("/a:\n  reliability: best_effort\n  history: keep_all\n  deadline: {sec: 1, nsec: 5}\n")
    assert load_qos_overrides(str(f)) == {
        "/a": QosProfile(history="keep_all", reliability="best_effort", deadline_ns=1_000_000_005)
    }
    f.write_text("/a:\n  durability: forever\n")
    with pytest.raises(QosError, match=r"o.yaml: /a.durability: unknown value 'forever'"):
        load_qos_overrides(str(f))
    with pytest.raises(QosError, match="cannot read"):
        load_qos_overrides(str(tmp_path / "missing.yaml"))


BAG = {
    "/cam/left": ("sensor_msgs/msg/Image", 3, [QOS_PRESETS["sensor_data"]]),
    "/cam/right": ("sensor_msgs/msg/Image", 3, [QOS_PRESETS["sensor_data"]]),
    "/truth": ("grasp_fce_msgs/msg/SceneTruth", 1, [QOS_PRESETS["transient_local"]]),
}


def test_plan_selects_excludes_remaps_and_overrides():
    plans, warnings = plan_topics(
        BAG,
        selected=["/cam/left", "cam/right", "/nothing"],
        exclude=["/cam/right"],
        remaps=parse_remaps(["/cam/left:=/stereo/left/image_raw"]),
    )
    assert [(p.bag_topic, p.out_topic) for p in plans] == [("/cam/left", "/stereo/left/image_raw")]
    assert plans[0].qos.reliability == "best_effort"
    assert any("/nothing" in w for w in warnings)
    plans, _ = plan_topics(BAG, reliability="reliable", qos_overrides={"/truth": QosProfile(depth=7)})
    by = {p.bag_topic: p for p in plans}
    assert by["/cam/left"].qos.reliability == "reliable" and by["/truth"].qos.depth == 7
    with pytest.raises(PlaybackError, match="different types"):
        plan_topics(BAG, remaps={"/truth": "/cam/left"})


def test_remap_syntax():
    assert parse_remaps(["a:=/b", "/c:=d"]) == {"/a": "/b", "/c": "/d"}
    for bad in ("/a", ":=/b", "/a:="):
        with pytest.raises(PlaybackError, match="old_topic:=new_topic"):
            parse_remaps([bad])


def test_stereo_check_names_what_is_missing():
    plans, _ = plan_topics(
        BAG,
        remaps={"/cam/left": "/stereo/left/image_raw", "/cam/right": "/stereo/right/image_raw"},
    )
    missing = missing_stereo_topics({p.out_topic: p.msgtype for p in plans})
    assert missing == [
        "/stereo/left/camera_info (sensor_msgs/msg/CameraInfo)",
        "/stereo/right/camera_info (sensor_msgs/msg/CameraInfo)",
    ]
    wrong = missing_stereo_topics({"/stereo/left/image_raw": "std_msgs/msg/String"})
    assert "the bag has std_msgs/msg/String" in wrong[0]


class FakeTime:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_clock_maps_bag_time_to_wall_time_through_rate_changes():
    now = FakeTime()
    clock = PlaybackClock(bag_start_ns=5_000_000_000, rate=2.0, now=now)
    assert clock.seconds_until(7_000_000_000) == pytest.approx(1.0)  # 2 s of bag at rate 2
    now.t += 0.5
    assert clock.bag_now_ns() == 6_000_000_000
    clock.set_rate(0.5)  # re-anchored: no jump
    assert clock.bag_now_ns() == 6_000_000_000
    assert clock.seconds_until(7_000_000_000) == pytest.approx(2.0)
    now.t += 2.0
    assert clock.seconds_until(7_000_000_000) == pytest.approx(0.0)
    clock.restart(5_000_000_000)
    assert clock.bag_now_ns() == 5_000_000_000
    with pytest.raises(PlaybackError, match="rate must be > 0"):
        clock.set_rate(0.0)


def test_start_offset():
    assert start_time_ns(1_000, 2.5, 3_000_000_000) == 2_500_001_000
    with pytest.raises(PlaybackError, match="beyond the end"):
        start_time_ns(0, 4.0, 3_000_000_000)
    with pytest.raises(PlaybackError, match=">= 0"):
        start_time_ns(0, -1.0, 3_000_000_000)
