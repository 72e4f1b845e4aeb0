"""Rendering and publishing of one frame: images, camera_info and ground truth with one stamp.

Why apart: rendering runs in a worker thread on a deep copy of the world (the robot keeps
publishing its state meanwhile), and a rendered frame waits until its readers are matched
(best-effort images sent before perception has discovered the node are lost; the first frame
of every full-line run was lost that way): both image readers or a ground-truth reader, and a
/fce/grasp_targets publisher (the evaluator), up to `wait_for_subscribers` wall seconds. The
right image follows the left by `publish_gap` (a busy receiver loses fragments of back-to-back
large frames).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from grasp_fce_robot_sim.node.frame_stamps import world_key
from grasp_fce_robot_sim.robot.sorting_line import EvaluationRequest


class FramePublisher:
    """Queue of EvaluationRequests -> rendered in a worker -> published in order, one at a time."""

    def __init__(self, render: Callable[[EvaluationRequest, Any, Any, float], tuple],
                 ready: Callable[[], bool], publish: Callable[[EvaluationRequest, Any, Any, float, tuple], list],
                 on_published: Callable[[EvaluationRequest, bool, float], None],
                 wait_for_subscribers: Callable[[], float]) -> None:
        self._render = render                  # (req, world copy, tool position, yaw) -> (frame, truth)
        self._ready = ready                    # readers and the targets publisher matched?
        self._publish = publish                # (req, frame, truth, now, world key) -> [(when, publisher, msg)]
        self._on_published = on_published      # (req, with_images, wall) after the last message went out
        self._wait = wait_for_subscribers
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
        self._queue: list[EvaluationRequest] = []
        self._job: Future | None = None
        self._job_req: EvaluationRequest | None = None
        self._job_key: tuple = ()
        self._done_wall: float | None = None
        self._outbox: list[tuple[float, Any, Any]] = []
        self._outbox_req: tuple[EvaluationRequest, bool] | None = None
        self.waiting_for_readers = False

    @property
    def busy(self) -> bool:
        return bool(self._queue) or self._job is not None

    def request(self, req: EvaluationRequest) -> None:
        self._queue.append(req)

    def start(self, tool_position: Any, tool_yaw: float) -> None:
        if self._job is not None or not self._queue:
            return
        req = self._queue.pop(0)
        snapshot = copy.deepcopy(req.world)
        self._job_req = req
        self._job_key = world_key(req.batch_id, snapshot)
        self._job = self._pool.submit(self._render, req, snapshot, tool_position, tool_yaw)

    def poll(self, log_error: Callable[[str], None]) -> None:
        """Send what is due; finish a rendered frame once its readers are there (or the wait is over)."""
        self._flush()
        if self._outbox_req is not None:
            return
        job = self._job
        if job is None or not job.done():
            return
        if self._done_wall is None:
            self._done_wall = time.monotonic()
        if not self._ready() and time.monotonic() - self._done_wall < self._wait():
            self.waiting_for_readers = True
            return
        self.waiting_for_readers = False
        req = self._job_req
        self._job = None
        self._done_wall = None
        try:
            frame, truth = job.result()
        except Exception as exc:  # a rendering failure must not stop the line
            log_error(f"batch {req.batch_id}: rendering failed: {exc!r}")
            frame, truth = None, None
        self._outbox.extend(self._publish(req, frame, truth, time.monotonic(), self._job_key))
        self._outbox.sort(key=lambda item: item[0])
        self._outbox_req = (req, frame is not None)
        self._flush()

    def _flush(self) -> None:
        now = time.monotonic()
        while self._outbox and self._outbox[0][0] <= now:
            _, pub, msg = self._outbox.pop(0)
            pub.publish(msg)
        if not self._outbox and self._outbox_req is not None:
            req, with_images = self._outbox_req
            self._outbox_req = None
            self._on_published(req, with_images, now)

    def shutdown(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
