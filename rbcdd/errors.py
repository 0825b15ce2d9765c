"""The project's own error types.

Every failure that is the input's fault (a bad file, a bad parameter) raises one of these, so
callers (the CLI, the app, the evaluation workers) can report it in one line without a
traceback and carry on with the next input.
"""

from __future__ import annotations


class RbcddError(Exception):
    """Base class of every error rbcdd raises on purpose."""


class ScanError(RbcddError):
    """A scan file or array cannot be used: unreadable, truncated, empty, wrong units."""


class ParamError(RbcddError, ValueError):
    """A parameter is out of range, of the wrong type, unknown or inconsistent."""


class StageError(RbcddError):
    """A pipeline stage failed; ``stage`` names it."""

    def __init__(self, stage: str, message: str) -> None:
        super().__init__(f"stage '{stage}' failed: {message}")
        self.stage = stage


class ReportError(RbcddError, ValueError):
    """An evaluation report cannot be read: not JSON, not of rbcdd's format, or malformed."""
