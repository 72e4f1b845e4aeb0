"""The runtime controls of bag_play (pause, resume, play-next, rate), without rclpy.

Why a module of its own: the services run in the executor's thread, the
messages are published from the playback thread, and the two must agree on
what "paused" and "the next message" mean at every instant. Every change goes
through one Condition, so a resume or a play-next wakes the waiting playback
thread at once (no polling delay), and play_next answers only after the
message really went out, as rosbag2's ~/play_next does.
"""

from __future__ import annotations

import threading
import time

from grasp_fce_robot_sim.bags.bag_playback import PlaybackClock

#: Longest single wait of the playback thread; it is woken by every change anyway.
_MAX_WAIT_S = 0.5


class PlaybackControl:
    """Shared state of one playback: the clock, paused, play-next requests, stop, end."""

    def __init__(self, clock: PlaybackClock, start_paused: bool = False) -> None:
        self._cond = threading.Condition()
        self._clock = clock
        if start_paused:
            clock.pause()
        self._requested = 0  # play-next tickets handed out
        self._served = 0  # play-next tickets served by the playback thread
        self._last_served: tuple[str, int, bool] | None = None
        self._stopped = False
        self._ended = False

    # ------------------------------------------------------------ services side
    @property
    def paused(self) -> bool:
        with self._cond:
            return self._clock.paused

    @property
    def rate(self) -> float:
        with self._cond:
            return self._clock.rate

    def bag_now_ns(self) -> int:
        with self._cond:
            return self._clock.bag_now_ns()

    def pause(self) -> bool:
        """Pause; True if it was playing."""
        with self._cond:
            was = self._clock.paused
            self._clock.pause()
            self._cond.notify_all()
            return not was

    def resume(self) -> bool:
        """Resume; True if it was paused."""
        with self._cond:
            was = self._clock.paused
            self._clock.resume()
            self._cond.notify_all()
            return was

    def toggle_paused(self) -> bool:
        """Pause if playing, resume if paused; returns the new state (True = paused)."""
        with self._cond:
            if self._clock.paused:
                self._clock.resume()
            else:
                self._clock.pause()
            self._cond.notify_all()
            return self._clock.paused

    def set_rate(self, rate: float) -> None:
        """New rate from now on (PlaybackError if not > 0); no jump in bag time."""
        with self._cond:
            self._clock.set_rate(rate)
            self._cond.notify_all()

    def play_next(self, timeout: float = 5.0) -> tuple[bool, str]:
        """Publish the next message now (only while paused); returns (done, what happened).

        Blocks until the playback thread has published it, the bag ended, or
        `timeout` passed, so a caller that gets True can count on the message
        being out.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            if self._stopped or self._ended:
                return False, "playback has ended: there is no next message"
            if not self._clock.paused:
                return False, "play_next works only while paused (call ~/pause first)"
            self._requested += 1
            ticket = self._requested
            self._cond.notify_all()
            while self._served < ticket and not (self._stopped or self._ended):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            if self._served >= ticket:
                assert self._last_served is not None
                topic, stamp, published = self._last_served
                if published:
                    return True, f"published {topic} at bag time {stamp} ns"
                return True, f"skipped a malformed message on {topic} at bag time {stamp} ns"
            self._requested = self._served  # withdraw the request
            if self._stopped or self._ended:
                return False, "playback has ended: there is no next message"
            return False, f"the playback thread did not take the request within {timeout} s"

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()

    @property
    def stopped(self) -> bool:
        with self._cond:
            return self._stopped

    # ------------------------------------------------------------ playback side
    def restart(self, bag_start_ns: int) -> None:
        """Start of a pass over the bag (pause state kept)."""
        with self._cond:
            self._clock.restart(bag_start_ns)

    def wait_until_due(self, stamp_ns: int) -> str:
        """Block until the message at `stamp_ns` may go out: 'due' (its time came), 'next' (play-next
        while paused; bag time jumps to it, and `served` must follow) or 'stopped'."""
        with self._cond:
            while True:
                if self._stopped:
                    return "stopped"
                if self._clock.paused:
                    if self._requested > self._served:
                        self._clock.jump_to(stamp_ns)
                        return "next"
                    self._cond.wait(_MAX_WAIT_S)
                    continue
                wait = self._clock.seconds_until(stamp_ns)
                if wait <= 0:
                    return "due"
                self._cond.wait(min(wait, _MAX_WAIT_S))

    def served(self, topic: str, stamp_ns: int, published: bool = True) -> None:
        """The playback thread handled the message a play-next asked for."""
        with self._cond:
            self._served += 1
            self._last_served = (topic, stamp_ns, published)
            self._cond.notify_all()

    def sleep(self, seconds: float) -> bool:
        """Wait `seconds` (the per-loop --delay) unless stopped first; True if stopped."""
        deadline = time.monotonic() + seconds
        with self._cond:
            while not self._stopped:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            return self._stopped

    def finish(self) -> None:
        """No more messages (end of the bag, or stopped): pending play-next calls return False."""
        with self._cond:
            self._ended = True
            self._cond.notify_all()
