"""The error types of the data side: each one says which file, which line or frame, and what was expected."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class DatasetError(ValueError):
    """A dataset folder or file that cannot be read as the format it claims to be.

    ``str(err)`` is one line: ``<file>[:line N | frame N]: <problem>``, suitable for a CLI error or a
    UI notification.
    """

    def __init__(self, path: Path | str, problem: str, *, line: int | None = None, frame: int | None = None):
        self.path = Path(path)
        self.problem = problem
        self.line = line
        self.frame = frame
        where = str(self.path)
        if line is not None:
            where += f":line {line}"
        if frame is not None:
            where += f" (frame {frame})"
        super().__init__(f"{where}: {problem}")


class CorruptImageError(DatasetError):
    """The decoder found damage inside an image whose start and end markers are intact (libjpeg's
    "Corrupt JPEG data: …"). ``image`` is what it decoded anyway: a viewer may show it with a warning;
    a tracker or an evaluation must not use it (so this is an error wherever it is not caught)."""

    def __init__(self, path: Path | str, problem: str, *, frame: int, image: Any) -> None:
        super().__init__(path, problem, frame=frame)
        self.image = image  # H×W×C uint8 ndarray (typed Any: this module imports nothing heavy)


class StoreError(RuntimeError):
    """A session-store operation that failed; the message names the session, file or record."""
