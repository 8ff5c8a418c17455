"""Exceptions with messages meant for one line on a terminal.

:class:`PdrkitError` (a ``ValueError``) is bad input or usage; :class:`RecordingError` is a
:class:`PdrkitError` about one recording; :class:`UnknownFormatError` is a :class:`RecordingError`
for a file no reader recognises.  Only the first two are exported at top level
(``pdrkit.PdrkitError``, ``pdrkit.RecordingError``); the third is ``pdrkit.errors.UnknownFormatError``.
The CLI catches :class:`PdrkitError` (so all three), prints one line to stderr,
``pdrkit <command>: error: <str(err)>``, and exits with status 2.
"""

from __future__ import annotations

__all__ = ["PdrkitError", "RecordingError", "UnknownFormatError", "one_line"]


class PdrkitError(ValueError):
    """Bad input or usage.

    A ``ValueError``, so ``except ValueError`` also catches it.  The message is one line, naming the
    parameter or file and what is wrong (``"'rate_hz' must be within 10-1000 Hz; got 5"``); the CLI
    prints it as ``pdrkit <command>: error: <message>`` on stderr and exits with status 2.

    Parameters
    ----------
    message : str
        The one-line message, ``str(err)``.
    """


class RecordingError(PdrkitError):
    """A recording that cannot be read or used; the message names the file and what is wrong.

    The message, ``str(err)``, is ``"<path>: <problem>"``, e.g.
    ``"walk.csv: the file is empty"``; the CLI prints
    ``pdrkit <command>: error: <path>: <problem>`` on stderr and exits with status 2.

    Parameters
    ----------
    path : str or path-like
        The file or folder at fault.
    problem : str
        What is wrong with it, one line, without the path.

    Attributes
    ----------
    path : str
        ``str(path)``: the file or folder at fault (for a member of a zip, the zip; the member is
        then named at the start of ``problem``).
    problem : str
        What is wrong, without the path.
    """

    #: Longest ``problem`` kept, characters (a longer one is cut with "...").
    MAX_PROBLEM_CHARS = 150

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = one_line(problem, self.MAX_PROBLEM_CHARS)
        super().__init__(f"{self.path}: {self.problem}")


def one_line(text: str, limit: int) -> str:
    """``text`` on one line (runs of whitespace become one space), cut to ``limit`` characters.

    Parameters
    ----------
    text : str
        The text (any object: ``str(text)`` is taken).
    limit : int
        Longest result, characters; a longer text is cut to ``limit - 3`` characters, trailing
        whitespace removed, and ``"..."`` appended.

    Returns
    -------
    str
        The flattened text, at most ``limit`` characters.
    """
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3].rstrip() + "..."


class UnknownFormatError(RecordingError):
    """No reader recognises the file (a :class:`RecordingError`, so with ``path`` and ``problem``).

    Raised by :func:`pdrkit.read`; ``problem`` says what the file or folder looked like and points
    to ``pdrkit info --formats``, which lists the formats pdrkit reads.  Not exported at top level: import it from :mod:`pdrkit.errors`.
    """


def read_json(path, what: str):
    """Parse a JSON file; a missing or malformed file is a :class:`PdrkitError` naming it.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message (``"truth sidecar"``, ``"profile"``).

    Returns
    -------
    object
        The parsed JSON value.

    Raises
    ------
    PdrkitError
        ``"<path>: <what> not found"``, ``"... cannot be read (...)"`` or ``"... is not valid JSON (...)"``.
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
