"""Exceptions with messages meant for one line on a terminal."""

from __future__ import annotations

__all__ = ["PdrkitError", "RecordingError", "UnknownFormatError"]


class PdrkitError(ValueError):
    """Bad input or usage: the CLI prints ``str(err)`` on one line and exits with status 2."""


class RecordingError(PdrkitError):
    """A recording that cannot be read or used; the message names the file and what is wrong."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class UnknownFormatError(RecordingError):
    """No reader recognises the file."""
