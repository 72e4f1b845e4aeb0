"""What `ros2 bag play` decides before and while it publishes, without rclpy.

Kept apart from the node so the decisions can be tested exactly: which topics
play (selection, exclusion, remapping), with which QoS (recorded offers,
override file, simple reliability/durability overrides), when each message is
due (bag time -> wall time at a rate that may change during playback, start
offset, loops), and whether a bag can feed a stereo consumer at all.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace

from grasp_fce_robot_sim.bags.bag_qos import QosProfile, adapt_recorded_offers

STEREO_TOPICS: dict[str, str] = {
    "/stereo/left/image_raw": "sensor_msgs/msg/Image",
    "/stereo/right/image_raw": "sensor_msgs/msg/Image",
    "/stereo/left/camera_info": "sensor_msgs/msg/CameraInfo",
    "/stereo/right/camera_info": "sensor_msgs/msg/CameraInfo",
}


class PlaybackError(ValueError):
    """A playback option that cannot work; the message names the option and the value."""


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """['old:=new', ...] -> {old: new}, as `ros2 bag play --remap` takes them."""
    remaps: dict[str, str] = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise PlaybackError(f"--remap {item!r}: expected old_topic:=new_topic")
        old, new = _absolute(old), _absolute(new)
        if old in remaps and remaps[old] != new:
            raise PlaybackError(f"--remap: {old} is remapped twice ({remaps[old]} and {new})")
        remaps[old] = new
    return remaps


def _absolute(topic: str) -> str:
    topic = topic.strip()
    return topic if topic.startswith("/") else "/" + topic


@dataclass(frozen=True)
class TopicPlan:
    """One bag topic as it will be replayed."""

    bag_topic: str
    out_topic: str
    msgtype: str
    count: int
    qos: QosProfile
    qos_note: str | None = None  # why the QoS is not simply the recorded one


def plan_topics(
    bag_topics: Mapping[str, tuple[str, int, list[QosProfile]]],
    selected: Iterable[str] | None = None,
    exclude: Iterable[str] = (),
    remaps: Mapping[str, str] | None = None,
    qos_overrides: Mapping[str, QosProfile] | None = None,
    reliability: str | None = None,
    durability: str | None = None,
) -> tuple[list[TopicPlan], list[str]]:
    """Topics to replay and warnings (selected topics the bag lacks, QoS disagreements).

    `qos_overrides` is keyed by the *bag* topic name, as rosbag2 does.
    `reliability` / `durability` override every topic not in `qos_overrides`.
    """
    remaps = dict(remaps or {})
    overrides = dict(qos_overrides or {})
    warnings: list[str] = []
    names = list(bag_topics)
    if selected is not None:
        wanted = [_absolute(t) for t in selected]
        for t in wanted:
            if t not in bag_topics:
                warnings.append(f"--topics {t}: the bag has no such topic (it holds {sorted(bag_topics)})")
        names = [n for n in names if n in wanted]
    excluded = {_absolute(t) for t in exclude}
    names = [n for n in names if n not in excluded]
    for old in remaps:
        if old not in bag_topics:
            warnings.append(f"--remap {old}:=...: the bag has no topic {old}")
    for t in overrides:
        if t not in bag_topics:
            warnings.append(f"QoS override for {t}: the bag has no such topic")
    plans = []
    outs: dict[str, str] = {}
    for name in names:
        msgtype, count, offers = bag_topics[name][:3]
        out = remaps.get(name, name)
        if out in outs and bag_topics[outs[out]][0] != msgtype:
            raise PlaybackError(
                f"--remap: {name} ({msgtype}) and {outs[out]} ({bag_topics[outs[out]][0]}) "
                f"would both publish on {out} with different types"
            )
        outs[out] = name
        if name in overrides:
            qos, note = overrides[name], "from the QoS override file"
        else:
            qos, note = adapt_recorded_offers(list(offers))
            if reliability:
                qos, note = replace(qos, reliability=reliability), f"reliability overridden to {reliability}"
            if durability:
                qos = replace(qos, durability=durability)
                note = (note + "; " if note else "") + f"durability overridden to {durability}"
        if note and name not in overrides and not (reliability or durability):
            warnings.append(f"topic {name}: {note}")
        plans.append(TopicPlan(name, out, msgtype, count, qos, note))
    return plans, warnings


def missing_stereo_topics(out_types: Mapping[str, str]) -> list[str]:
    """Stereo topics (docs/interfaces.md) absent from {published topic: type}, or of the wrong type."""
    missing = []
    for topic, msgtype in STEREO_TOPICS.items():
        have = out_types.get(topic)
        if have is None:
            missing.append(f"{topic} ({msgtype})")
        elif have != msgtype:
            missing.append(f"{topic} ({msgtype}; the bag has {have})")
    return missing


def describe_topics(bag_topics: Mapping[str, tuple[str, int, list[QosProfile]]]) -> str:
    """'name (type, N messages)' for every topic, for messages to users."""
    if not bag_topics:
        return "no topics at all"
    return ", ".join(f"{n} ({v[0]}, {v[1]} messages)" for n, v in sorted(bag_topics.items()))


class PlaybackClock:
    """Bag time <-> wall time at a rate that may change while playing.

    Wall time runs from `now` (monotonic seconds by default); bag time starts
    at `bag_start_ns`. A rate change re-anchors at the current bag time, so
    playback never jumps.
    """

    def __init__(self, bag_start_ns: int, rate: float = 1.0, now: Callable[[], float] = time.monotonic) -> None:
        if not rate > 0:
            raise PlaybackError(f"rate must be > 0, got {rate}")
        self._now = now
        self.rate = rate
        self._anchor_wall = now()
        self._anchor_bag_ns = bag_start_ns

    def restart(self, bag_start_ns: int) -> None:
        """Bag time `bag_start_ns` is now (used at the start of every loop)."""
        self._anchor_wall = self._now()
        self._anchor_bag_ns = bag_start_ns

    def bag_now_ns(self) -> int:
        """The bag time that corresponds to the wall clock now."""
        return self._anchor_bag_ns + int((self._now() - self._anchor_wall) * self.rate * 1e9)

    def seconds_until(self, bag_ns: int) -> float:
        """Wall seconds to wait before a message recorded at `bag_ns` is due (<= 0: due)."""
        return (bag_ns - self._anchor_bag_ns) / 1e9 / self.rate - (self._now() - self._anchor_wall)

    def set_rate(self, rate: float) -> None:
        if not rate > 0:
            raise PlaybackError(f"rate must be > 0, got {rate}")
        self._anchor_bag_ns = self.bag_now_ns()
        self._anchor_wall = self._now()
        self.rate = rate


def start_time_ns(bag_start_ns: int, start_offset_s: float, duration_ns: int) -> int:
    """First bag time to play for `--start-offset` seconds (as rosbag2: messages before it are skipped)."""
    if start_offset_s < 0:
        raise PlaybackError(f"--start-offset must be >= 0 s, got {start_offset_s}")
    offset_ns = round(start_offset_s * 1e9)
    if offset_ns > duration_ns:
        raise PlaybackError(
            f"--start-offset {start_offset_s} s is beyond the end of the bag ({duration_ns / 1e9:.3f} s long)"
        )
    return bag_start_ns + offset_ns


#: Encapsulation ids a ROS 2 CDR message may start with (CDR / PL_CDR / XCDR2, big and little endian).
CDR_ENCAPSULATIONS = range(0x00, 0x0C)
#: 4 header bytes plus at least one byte: rosidl gives even an empty message a uint8 member.
MIN_CDR_BYTES = 5


def cdr_problem(data: bytes) -> str | None:
    """Why `data` cannot be a serialized ROS 2 message, or None when its framing is plausible.

    Cheap (header only, no deserialisation): a bag's bytes are published as they
    are, so a message that is only a header, or not CDR at all, must be caught
    here or subscribers fail far from the cause.
    """
    if len(data) < MIN_CDR_BYTES:
        return f"{len(data)} bytes, too short for a CDR message (header 4 bytes + at least 1)"
    if data[0] != 0 or data[1] not in CDR_ENCAPSULATIONS:
        return f"no CDR encapsulation header (starts {bytes(data[:4]).hex()})"
    return None
