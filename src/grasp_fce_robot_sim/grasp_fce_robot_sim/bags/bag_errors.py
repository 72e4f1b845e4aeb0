"""The one error type of bag reading and writing.

Users hand the player and the readers whatever file they have; what goes
wrong must come back as one sentence naming the file and the problem (a
traceback from deep inside a storage library says neither), so callers catch
`BagError` alone.
"""

from __future__ import annotations

from pathlib import Path


class BagError(Exception):
    """A bag that cannot be read or written; `path` is the bag or storage file concerned."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
