"""The one error type for malformed motion files."""
from __future__ import annotations

from pathlib import Path


class MotionFormatError(ValueError):
    """A motion file that cannot be read as what it claims to be.

    The message names the file and, where there is one, the 1-based line (or the JSON field).
    ``path``, ``line`` and ``field`` hold the same facts for programs.
    """

    def __init__(self, path: str | Path | None, message: str, *, line: int | None = None,
                 field: str | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field
        self.reason = message
        where = self.path or "<motion>"
        if line is not None:
            where += f":{line}"
        if field is not None:
            where += f": {field}"
        super().__init__(f"{where}: {message}")
