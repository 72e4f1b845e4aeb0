"""Progress lines of the bag commands (record_scenes k/N and ETA, bag_play position), no rclpy.

Why: rendering a recording or replaying a long bag takes minutes; a person at
the terminal wants to see that it moves and when it ends. Formatting lives
here (pure, tested); the commands decide where it goes (stderr for
record_scenes, the terminal for bag_play).
"""

from __future__ import annotations


def eta_seconds(done: int, total: int, elapsed_s: float) -> float | None:
    """Seconds still to go at the mean pace so far; None before the first item is done."""
    if done <= 0 or total <= 0 or elapsed_s < 0:
        return None
    return max(0.0, elapsed_s / done * (total - done))


def format_seconds(seconds: float | None) -> str:
    """12.3 s, 4 min 05 s, 1 h 02 min; '?' when unknown."""
    if seconds is None:
        return "?"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, sec = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def batch_progress_line(done: int, total: int, elapsed_s: float, what: str = "") -> str:
    """'batch 3/5 (60%) ... elapsed 4.2 s, ETA 2.8 s' after `done` of `total` batches."""
    pct = 100.0 * done / total if total else 100.0
    text = f"batch {done}/{total} ({pct:.0f}%)"
    if what:
        text += f" {what}"
    return f"{text}; elapsed {format_seconds(elapsed_s)}, ETA {format_seconds(eta_seconds(done, total, elapsed_s))}"


def playback_progress_line(
    state: str, bag_s: float, duration_s: float, published: int, per_pass: int | None, rate: float, loop: int = 1
) -> str:
    """'[playing] bag time 3.0/9.0 s (33%), 6/20 messages published, rate 1' (the loop number after the
    first; '6 messages' when the number per pass is not known)."""
    pct = 100.0 * bag_s / duration_s if duration_s > 0 else 100.0
    count = f"{published}/{per_pass}" if per_pass is not None else f"{published}"
    text = (
        f"[{state}] bag time {bag_s:.1f}/{duration_s:.1f} s ({min(pct, 100.0):.0f}%), "
        f"{count} messages published, rate {rate:g}"
    )
    if loop > 1:
        text += f", loop {loop}"
    return text
