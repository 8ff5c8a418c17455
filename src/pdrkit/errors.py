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


def read_json(path, what: str):
    """Parse a JSON file; a missing or malformed file is a :class:`PdrkitError` naming it.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message (``"truth sidecar"``, ``"profile"``).
    """
    import json
    from pathlib import Path

    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError as e:
        raise PdrkitError(f"{p}: {what} not found") from e
    except OSError as e:
        raise PdrkitError(f"{p}: {what} cannot be read ({e.strerror or e})") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PdrkitError(f"{p}: {what} is not valid JSON ({e})") from e
