"""QoS profiles as rosbag2 stores them, without rclpy.

rosbag2 writes the offered QoS of every recorded publisher into metadata.yaml
(and into the storage file). Metadata versions up to 8 hold them as a YAML
*string* with integer enums; version 9 (Jazzy) holds a YAML list with enum
names and RMW_DURATION_INFINITE for "no limit". Older recorders wrote
2147483647 s / 4294967295 ns for "infinite", and 0 s / 0 ns means "default"
(which for deadline, lifespan and lease is also "no limit"). This module reads
all of these into one plain `QosProfile`, so the player and the tests need not
care which recorder wrote the bag.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from grasp_fce_common.parameter_file import ParameterFileError, parse_yaml_text

# rmw enum values (rmw/types.h); the names are what metadata version 9 writes.
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
LIVELINESS = {
    0: "system_default",
    1: "automatic",
    2: "manual_by_node",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}

INFINITE_NS_MARKERS = (
    2147483647 * 1_000_000_000 + 4294967295,  # rmw < Iron: INT32_MAX s, UINT32_MAX ns
    9223372036 * 1_000_000_000 + 854775807,  # RMW_DURATION_INFINITE (Jazzy, metadata v9)
)


class QosError(ValueError):
    """A QoS description that cannot be understood; the message says which field."""


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile. Durations are ns; None means "no limit" (the rmw default)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness: str = "automatic"
    liveliness_lease_ns: int | None = None
    avoid_ros_namespace_conventions: bool = False

    def to_v9_dict(self) -> dict[str, Any]:
        """Metadata version 9 form (enum names, RMW_DURATION_INFINITE), as Jazzy writes it."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _duration_dict(self.deadline_ns),
            "lifespan": _duration_dict(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration_dict(self.liveliness_lease_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


# Presets for BagWriter.add_topic, after docs/interfaces.md (topics and QoS).
QOS_PRESETS: dict[str, QosProfile] = {
    "reliable": QosProfile(history="keep_last", depth=10, reliability="reliable", durability="volatile"),
    "sensor_data": QosProfile(history="keep_last", depth=5, reliability="best_effort", durability="volatile"),
    # what a camera driver offers under REP-2003: reliable, so best-effort and reliable readers both match
    "sensor_driver": QosProfile(history="keep_last", depth=5, reliability="reliable", durability="volatile"),
    "transient_local": QosProfile(history="keep_last", depth=1, reliability="reliable", durability="transient_local"),
}


def _duration_dict(ns: int | None) -> dict[str, int]:
    if ns is None:
        return {"sec": 9223372036, "nsec": 854775807}
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _duration_ns(value: Any, field: str) -> int | None:
    """sec/nsec mapping -> ns; 0 (default) and the infinite markers -> None."""
    if value is None:
        return None
    if isinstance(value, int | float):
        ns = int(value * 1_000_000_000)
    elif isinstance(value, dict):
        try:
            ns = int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nsec", 0))
        except (TypeError, ValueError) as exc:
            raise QosError(f"{field}: sec/nsec must be integers, got {value!r}") from exc
    else:
        raise QosError(f"{field}: expected {{sec, nsec}}, got {value!r}")
    if ns <= 0 or ns in INFINITE_NS_MARKERS:
        return None
    return ns


def _enum(value: Any, table: dict[int, str], field: str) -> str:
    if isinstance(value, bool):
        raise QosError(f"{field}: expected an enum name or number, got {value!r}")
    if isinstance(value, int):
        if value not in table:
            raise QosError(f"{field}: unknown value {value} (known: {table})")
        return table[value]
    if isinstance(value, str):
        name = value.strip().lower()
        if name not in table.values():
            raise QosError(f"{field}: unknown value {value!r} (known: {sorted(set(table.values()))})")
        return name
    raise QosError(f"{field}: expected an enum name or number, got {value!r}")


def qos_from_dict(item: dict[str, Any], where: str = "QoS") -> QosProfile:
    """One profile from a metadata/override mapping; missing fields keep QosProfile defaults."""
    if not isinstance(item, dict):
        raise QosError(f"{where}: expected a mapping, got {item!r}")
    base = QosProfile()
    try:
        depth = int(item.get("depth", base.depth))
    except (TypeError, ValueError) as exc:
        raise QosError(f"{where}.depth: expected an integer, got {item.get('depth')!r}") from exc
    if depth < 0:
        raise QosError(f"{where}.depth: must be >= 0, got {depth}")
    return QosProfile(
        history=_enum(item.get("history", base.history), HISTORY, f"{where}.history"),
        depth=depth,
        reliability=_enum(item.get("reliability", base.reliability), RELIABILITY, f"{where}.reliability"),
        durability=_enum(item.get("durability", base.durability), DURABILITY, f"{where}.durability"),
        deadline_ns=_duration_ns(item.get("deadline"), f"{where}.deadline"),
        lifespan_ns=_duration_ns(item.get("lifespan"), f"{where}.lifespan"),
        liveliness=_enum(item.get("liveliness", base.liveliness), LIVELINESS, f"{where}.liveliness"),
        liveliness_lease_ns=_duration_ns(item.get("liveliness_lease_duration"), f"{where}.liveliness_lease_duration"),
        avoid_ros_namespace_conventions=bool(item.get("avoid_ros_namespace_conventions", False)),
    )


def parse_offered_qos(value: Any, where: str = "offered_qos_profiles") -> list[QosProfile]:
    """offered_qos_profiles of any metadata version (YAML string, list, or empty) -> profiles."""
    if value is None or value == "" or value == []:
        return []
    if isinstance(value, str):
        try:
            value = parse_yaml_text(value, where)   # bounded, no anchors/aliases: bag metadata is outside text
        except ParameterFileError as exc:
            raise QosError(str(exc)) from None
        if value is None:
            return []
    if not isinstance(value, list):
        raise QosError(f"{where}: expected a list of profiles, got {type(value).__name__}")
    return [qos_from_dict(item, f"{where}[{i}]") for i, item in enumerate(value)]


def adapt_recorded_offers(offers: list[QosProfile]) -> tuple[QosProfile, str | None]:
    """The profile to replay a topic with, as rosbag2's player chooses it.

    Start from reliable / volatile / keep last 10; take reliability and
    durability from the recorded offers when all offers agree (otherwise keep
    the default and say why), and deadline, lifespan and liveliness likewise.
    Returns (profile, warning or None).
    """
    profile = QOS_PRESETS["reliable"]
    if not offers:
        return profile, None
    warning = None
    reliabilities = {o.reliability for o in offers}
    durabilities = {o.durability for o in offers}
    if len(reliabilities) == 1 and next(iter(reliabilities)) in ("reliable", "best_effort"):
        profile = replace(profile, reliability=next(iter(reliabilities)))
    elif len(reliabilities) > 1:
        warning = f"publishers offered different reliability {sorted(reliabilities)}; replaying as reliable"
    if len(durabilities) == 1 and next(iter(durabilities)) in ("volatile", "transient_local"):
        profile = replace(profile, durability=next(iter(durabilities)))
    elif len(durabilities) > 1:
        msg = f"publishers offered different durability {sorted(durabilities)}; replaying as volatile"
        warning = msg if warning is None else f"{warning}; {msg}"
    for field in ("deadline_ns", "lifespan_ns", "liveliness_lease_ns"):
        values = {getattr(o, field) for o in offers}
        if len(values) == 1:
            profile = replace(profile, **{field: next(iter(values))})
    livelinesses = {o.liveliness for o in offers}
    if len(livelinesses) == 1 and next(iter(livelinesses)) in ("automatic", "manual_by_topic"):
        profile = replace(profile, liveliness=next(iter(livelinesses)))
    return profile, warning


def load_qos_overrides(path: str) -> dict[str, QosProfile]:
    """`ros2 bag play --qos-profile-overrides-path` YAML: {topic: {reliability: ..., ...}}."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = parse_yaml_text(fh.read(), f"QoS override file {path}")
    except OSError as exc:
        raise QosError(f"QoS override file {path}: cannot read: {exc.strerror}") from exc
    except (ParameterFileError, UnicodeDecodeError) as exc:
        raise QosError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise QosError(f"QoS override file {path}: expected a mapping topic -> profile")
    return {str(topic): qos_from_dict(item, f"{path}: {topic}") for topic, item in data.items()}
