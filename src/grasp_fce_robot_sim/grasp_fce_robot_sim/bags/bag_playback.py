"""What `ros2 bag play` decides before and while it publishes, without rclpy.

Kept apart from the node so the decisions can be tested exactly: which topics
play (selection and exclusion by name or regular expression, remapping, the
bag's own /clock left out under --clock), with which QoS (recorded offers,
override file, simple reliability/durability overrides), when each message is
due (bag time -> wall time at a rate that may change during playback, pause,
start offset, playback duration, loops), and whether a bag can feed a stereo
consumer at all.
"""

from __future__ import annotations

import math
import re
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


def compile_topic_regex(pattern: str | None, option: str) -> re.Pattern[str] | None:
    """`pattern` compiled (None for None or ''), or PlaybackError naming `option`."""
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error as exc:
        raise PlaybackError(f"{option} {pattern!r} is not a valid regular expression: {exc}") from None


#: Where `--clock` publishes the playback time; a bag topic that would be replayed here is left out.
CLOCK_TOPIC = "/clock"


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
    topics_regex: str | None = None,
    exclude_regex: str | None = None,
    publish_clock: bool = False,
) -> tuple[list[TopicPlan], list[str]]:
    """Topics to replay and warnings (selected topics the bag lacks, QoS disagreements).

    Selection as `ros2 bag play`: a topic plays when it is in `selected` or its
    name matches `topics_regex` in full (neither given: every topic), unless it
    is in `exclude` or matches `exclude_regex` in full. With `publish_clock`
    (--clock) a bag topic that would be published on /clock is left out: the
    player publishes /clock itself, and two clocks on one topic would jump.
    `qos_overrides` is keyed by the *bag* topic name, as rosbag2 does.
    `reliability` / `durability` override every topic not in `qos_overrides`.
    """
    remaps = dict(remaps or {})
    overrides = dict(qos_overrides or {})
    warnings: list[str] = []
    names = list(bag_topics)
    wanted_re = compile_topic_regex(topics_regex, "--topics-regex")
    unwanted_re = compile_topic_regex(exclude_regex, "--exclude-regex")
    if selected is not None or wanted_re is not None:
        wanted = [_absolute(t) for t in selected or []]
        for t in wanted:
            if t not in bag_topics:
                warnings.append(f"--topics {t}: the bag has no such topic (it holds {sorted(bag_topics)})")
        names = [n for n in names if n in wanted or (wanted_re is not None and wanted_re.fullmatch(n))]
        if wanted_re is not None and not any(wanted_re.fullmatch(n) for n in bag_topics):
            warnings.append(f"--topics-regex {topics_regex!r} matches no topic of the bag ({sorted(bag_topics)})")
    excluded = {_absolute(t) for t in exclude}
    names = [n for n in names if n not in excluded and not (unwanted_re is not None and unwanted_re.fullmatch(n))]
    if publish_clock:
        clocks = [n for n in names if remaps.get(n, n) == CLOCK_TOPIC]
        for n in clocks:
            warnings.append(f"not replaying the bag's {n}: --clock publishes {CLOCK_TOPIC} from the playback time")
        names = [n for n in names if n not in clocks]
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
    """Bag time <-> wall time at a rate that may change while playing, and may stand still (paused).

    Wall time runs from `now` (monotonic seconds by default); bag time starts
    at `bag_start_ns`. A rate change, a pause and a resume re-anchor at the
    current bag time, so playback never jumps; only `jump_to` (play-next) does.
    Not thread-safe by itself: bag_play_control serialises the callers.
    """

    def __init__(self, bag_start_ns: int, rate: float = 1.0, now: Callable[[], float] = time.monotonic) -> None:
        if not rate > 0:
            raise PlaybackError(f"rate must be > 0, got {rate}")
        self._now = now
        self.rate = rate
        self.paused = False
        self._anchor_wall = now()
        self._anchor_bag_ns = bag_start_ns

    def restart(self, bag_start_ns: int) -> None:
        """Bag time `bag_start_ns` is now (used at the start of every loop); a pause stays."""
        self.jump_to(bag_start_ns)

    def jump_to(self, bag_ns: int) -> None:
        """Bag time `bag_ns` is now (play-next moves the clock to the message it published)."""
        self._anchor_wall = self._now()
        self._anchor_bag_ns = bag_ns

    def bag_now_ns(self) -> int:
        """The bag time that corresponds to the wall clock now (frozen while paused)."""
        if self.paused:
            return self._anchor_bag_ns
        return self._anchor_bag_ns + int((self._now() - self._anchor_wall) * self.rate * 1e9)

    def seconds_until(self, bag_ns: int) -> float:
        """Wall seconds to wait before a message recorded at `bag_ns` is due (<= 0: due; inf while paused)."""
        if self.paused:
            return math.inf
        return (bag_ns - self._anchor_bag_ns) / 1e9 / self.rate - (self._now() - self._anchor_wall)

    def set_rate(self, rate: float) -> None:
        if not rate > 0:
            raise PlaybackError(f"rate must be > 0, got {rate}")
        self._anchor_bag_ns = self.bag_now_ns()
        self._anchor_wall = self._now()
        self.rate = rate

    def pause(self) -> None:
        """Stop bag time where it is (idempotent)."""
        if not self.paused:
            self._anchor_bag_ns = self.bag_now_ns()
            self._anchor_wall = self._now()
            self.paused = True

    def resume(self) -> None:
        """Let bag time run on from where it stood (idempotent)."""
        if self.paused:
            self._anchor_wall = self._now()
            self.paused = False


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


def end_time_ns(first_ns: int, bag_end_ns: int, playback_duration_s: float) -> int:
    """Last bag time to play: the bag's end, or `--playback-duration` seconds of bag time after the
    first played instant (the start offset), whichever comes first; 0 s means no limit."""
    if not playback_duration_s >= 0:
        raise PlaybackError(f"--playback-duration must be > 0 s (0 = whole bag), got {playback_duration_s}")
    if playback_duration_s == 0:
        return bag_end_ns
    return min(bag_end_ns, first_ns + round(playback_duration_s * 1e9))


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
