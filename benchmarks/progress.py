"""k/N progress with elapsed time and ETA on stderr, for the benchmarks that run for minutes.

stderr keeps stdout for the table and the `--json` last line; `quiet` turns it off.
"""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, quiet: bool = False) -> None:
        self.total, self.quiet, self.done = max(int(total), 1), quiet, 0
        self.start = time.perf_counter()

    def step(self, what: str) -> None:
        """One unit of work finished."""
        self.done += 1
        if self.quiet:
            return
        spent = time.perf_counter() - self.start
        eta = spent / self.done * max(self.total - self.done, 0)
        print(f"  [{self.done}/{self.total}] {what}; elapsed {spent:.0f} s, ETA {eta:.0f} s",
              file=sys.stderr, flush=True)
