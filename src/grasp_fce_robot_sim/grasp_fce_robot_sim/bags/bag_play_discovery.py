"""When bag_play may send its first message: after discovery of the subscribers already running.

Why: DDS volatile messages published before a subscriber is matched are lost,
and matching takes tens to hundreds of milliseconds after a participant
starts (more on a loaded machine). A short bag such as the ros2/rosbag2 talker
sample lost its first messages that way (2 of 10 on /topic in one of three
runs). Waiting "until every topic has a subscriber" is no rule either: /rosout
of a bag rarely has one, so it would always wait for the whole timeout.

The rule here: play once at least one played topic has a matched subscriber
and the picture (nodes in the graph, known and matched subscribers per played
topic) has not changed for `settle` seconds - discovery of what was running
has then come to rest; or after `timeout` seconds whatever was found. No rclpy:
the node feeds snapshots of its graph.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GraphSnapshot:
    """What the player sees of the graph at one instant."""

    nodes: frozenset[str]  # fully qualified node names, the player's own included
    known: tuple[int, ...]  # subscribers the graph lists, per played topic
    matched: tuple[int, ...]  # subscribers matched with the player's publisher, per played topic


class DiscoveryWait:
    """Feed `update(now, snapshot)` until it answers 'settled' or 'timeout'."""

    def __init__(self, start: float, timeout: float, settle: float = 0.5) -> None:
        if not timeout >= 0 or not settle >= 0:
            raise ValueError(f"discovery timeout and settle must be >= 0 s, got {timeout} and {settle}")
        self.start = start
        self.timeout = timeout
        self.settle = settle
        self._last: GraphSnapshot | None = None
        self._changed = start

    def update(self, now: float, snapshot: GraphSnapshot) -> str | None:
        """'settled', 'timeout' or None (keep waiting)."""
        if snapshot != self._last:
            self._last = snapshot
            self._changed = now
        if any(snapshot.matched) and now - self._changed >= self.settle:
            return "settled"
        if now - self.start >= self.timeout:
            return "timeout"
        return None
