"""Pairs left/right images and camera infos by stamp (message_filters is not available here).

Like message_filters' TimeSynchronizer (exact) and ApproximateTimeSynchronizer
(approximate, within `slop`): each of the four inputs keeps a queue of
`queue_size` messages; a set is emitted when every input holds a message for
the same stamp (exact) or within `slop` of the newest left image
(approximate). Everything older than an emitted set is discarded, and
messages pushed out of a full queue are counted as dropped.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

STREAMS = ("left_image", "right_image", "left_info", "right_info")


@dataclass
class StereoSet:
    stamp_ns: int                 # stamp of the left image
    left_image: Any
    right_image: Any
    left_info: Any
    right_info: Any


class StereoSynchronizer:
    def __init__(self, mode: str = "exact", slop_s: float = 0.01, queue_size: int = 10) -> None:
        if mode not in ("exact", "approximate"):
            raise ValueError(f"sync mode must be 'exact' or 'approximate', got {mode!r}")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        if slop_s < 0:
            raise ValueError(f"slop must be >= 0 s, got {slop_s}")
        self.mode = mode
        self.slop_ns = round(slop_s * 1e9)
        self.queue_size = int(queue_size)
        self.queues: dict[str, OrderedDict[int, Any]] = {s: OrderedDict() for s in STREAMS}
        self.dropped = 0              # messages evicted without being part of a set
        self.emitted = 0

    def reset(self) -> None:
        for q in self.queues.values():
            self.dropped += len(q)
            q.clear()

    def add(self, stream: str, stamp_ns: int, msg: Any) -> StereoSet | None:
        """Queue `msg` of `stream`; returns a complete set when this message completes one."""
        if stream not in self.queues:
            raise ValueError(f"unknown stream {stream!r}; expected one of {STREAMS}")
        q = self.queues[stream]
        if stamp_ns in q:
            self.dropped += 1        # a repeated stamp replaces the older message
        q[stamp_ns] = msg
        q.move_to_end(stamp_ns)
        while len(q) > self.queue_size:
            q.popitem(last=False)
            self.dropped += 1
        return self._try_emit()

    def _try_emit(self) -> StereoSet | None:
        if any(not q for q in self.queues.values()):
            return None
        if self.mode == "exact":
            common = set(self.queues["left_image"])
            for s in STREAMS[1:]:
                common &= set(self.queues[s])
            if not common:
                return None
            stamp = max(common)
            picks = {s: stamp for s in STREAMS}
        else:
            best = None
            for stamp in reversed(self.queues["left_image"]):
                picks = {"left_image": stamp}
                ok = True
                for s in STREAMS[1:]:
                    near = min(self.queues[s], key=lambda t, st=stamp: abs(t - st))
                    if abs(near - stamp) > self.slop_ns:
                        ok = False
                        break
                    picks[s] = near
                if ok:
                    best = picks
                    break
            if best is None:
                return None
            picks = best
            stamp = picks["left_image"]
        out = StereoSet(stamp, *(self.queues[s][picks[s]] for s in STREAMS))
        for s in STREAMS:          # drop the set and everything older
            q = self.queues[s]
            for t in [t for t in q if t <= picks[s]]:
                del q[t]
                if t != picks[s]:
                    self.dropped += 1
        self.emitted += 1
        return out
