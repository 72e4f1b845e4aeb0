"""The stale-frame rule: an array of targets answers one frame; after a pick that frame is out of date.

Why: in the closed loop a pick changes the world within one batch, and targets computed
from the frame before it name clusters that have moved or gone. The header stamp (copied
from the images by perception and the evaluator) says which frame an array answers. The
rule: an array of the current batch stamped before the first frame that shows the world
as it is now is stale. A frame published again because no targets came (same world) keeps
the older stamp valid; stamp 0 (header not set) is not checked. Pure (no rclpy).

Between a pick and the publication of the next frame no frame shows the world as it is:
every array arriving then answers a frame from before the pick (e.g. the answer to a
frame that was published again after a timeout, arriving late). With the world's current
key given, such an array is stale too. Measured before this rule (2026-12-15, two shared
cores under load): the late answer to a repeated first frame arrived after the first
pick, was taken for the re-evaluation's answer, named only the cluster just sorted, and
ended the batch with 6 of its 8 clusters never offered.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any


def world_key(batch_id: int, world: Any) -> tuple[int, Hashable]:
    """The key of a world as it is: its batch and the clusters picked from it so far."""
    return int(batch_id), tuple(getattr(world, "removed", ()))


class FrameStamps:
    """The stamp of the first frame of the world as it is now (per world key: batch id + removed ids)."""

    def __init__(self) -> None:
        self.world_key: tuple[int, Hashable] | None = None
        self.world_stamp_ns = 0

    def published(self, key: tuple[int, Hashable], stamp_ns: int) -> None:
        """A frame of world `key` went out with `stamp_ns`; only a changed world moves the reference."""
        if key != self.world_key:
            self.world_key = key
            self.world_stamp_ns = int(stamp_ns)

    def stale_reason(self, batch_id: int, stamp_ns: int,
                     current_key: tuple[int, Hashable] | None = None) -> str | None:
        """Why an array of `batch_id` stamped `stamp_ns` answers an outdated frame, or None.

        `current_key`: the key of the world as it is now; when a pick changed it after the last published
        frame, no array can answer the world as it is yet."""
        if stamp_ns == 0 or self.world_key is None or int(batch_id) not in (0, self.world_key[0]):
            return None
        if current_key is not None and current_key[0] == self.world_key[0] and current_key != self.world_key:
            return (f"array stamped {stamp_ns * 1e-9:.3f} s answers a frame of batch {self.world_key[0]} from before "
                    "the last pick (no frame of the pile as it is now has been published yet)")
        if stamp_ns >= self.world_stamp_ns:
            return None
        return (f"array stamped {stamp_ns * 1e-9:.3f} s answers an older frame of batch {self.world_key[0]}: "
                f"the world changed (pick) before the frame stamped {self.world_stamp_ns * 1e-9:.3f} s")
