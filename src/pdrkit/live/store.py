"""A live session on disk: ``OUT/<deviceId>/<sessionId>/``.

* ``recording/``: the samples, one Sensor Logger export CSV per sensor (``time`` in UTC epoch ns,
  then the app's value columns), appended as each message arrives, so ``pdrkit run`` reads the
  folder at any moment and a kill loses at most the message being written;
* ``messages.log``: the ``messageId`` of every stored message, one a line, written after its
  samples (so a restart knows which messages it has and drops their repeats);
* ``ended``: written when the session ended; then ``run``'s outputs (``summary.json``...) in the
  session folder itself.
"""

from __future__ import annotations

import os
from pathlib import Path

from .messages import ID_PATTERN, SENSOR_FIELDS, PushMessage

RECORDING_DIR = "recording"
MESSAGES_LOG = "messages.log"
ENDED_MARK = "ended"


def _cell(v) -> str:
    if v is None:
        return ""
    return repr(float(v)) if not isinstance(v, int) else str(v)


def session_dir(root, device_id: str, session_id: str) -> Path:
    """The folder of one session, refusing ids that are not safe folder names.

    Parameters
    ----------
    root : path-like
        The server's ``--out``.
    device_id, session_id : str
        Checked against :data:`pdrkit.live.messages.ID_PATTERN`.

    Returns
    -------
    Path
        ``root/device_id/session_id``, inside ``root`` (checked after resolving).
    """
    for key, v in (("deviceId", device_id), ("sessionId", session_id)):
        if not ID_PATTERN.fullmatch(v):
            raise ValueError(f"{key} {v!r} is not a safe folder name")
    root = Path(root).resolve()
    d = (root / device_id / session_id).resolve()
    if root not in d.parents:
        raise ValueError(f"session folder {d} is outside {root}")
    return d


class SessionStore:
    """Appends a session's messages to its folder; knows which messages it already holds.

    Parameters
    ----------
    root : path-like
    device_id, session_id : str

    Attributes
    ----------
    path : Path
        The session folder.
    message_ids : set of int
        Messages stored (read back from ``messages.log`` when the session already exists).
    samples_stored : dict of str to int
        Rows on disk per sensor.
    last_time_ns : dict of str to int
        Latest sample time on disk per sensor, UTC epoch ns.
    """

    def __init__(self, root, device_id: str, session_id: str):
        self.device_id, self.session_id = device_id, session_id
        self.path = session_dir(root, device_id, session_id)
        self.recording = self.path / RECORDING_DIR
        self.message_ids: set[int] = set()
        self.samples_stored: dict[str, int] = {}
        self.last_time_ns: dict[str, int] = {}
        log = self.path / MESSAGES_LOG
        if log.is_file():
            self.message_ids = {int(x) for x in log.read_text().split() if x.strip().isdigit()}
        for name, (fname, _, _) in SENSOR_FIELDS.items():
            f = self.recording / fname
            if f.is_file():
                with open(f, "rb") as fh:
                    next(fh, None)
                    times = [int(t) for t in (line.split(b",", 1)[0] for line in fh if line.strip()) if t.isdigit()]
                self.samples_stored[name] = len(times)
                if times:
                    self.last_time_ns[name] = max(times)

    @property
    def ended(self) -> bool:
        return (self.path / ENDED_MARK).is_file()

    def append(self, msg: PushMessage) -> bool:
        """Store a message's samples; False (and nothing written) for a message already stored.

        Parameters
        ----------
        msg : PushMessage
            A validated message; its rows are appended to the sensors' CSV files (a header line
            first in a new or empty file), then its ``message_id`` to ``messages.log``.

        Returns
        -------
        bool
            True when stored, False when ``msg.message_id`` is already in :attr:`message_ids`.
        """
        if msg.message_id in self.message_ids:
            return False
        self.recording.mkdir(parents=True, exist_ok=True)
        for name, rows in msg.rows.items():
            fname, fields, optional = SENSOR_FIELDS[name]
            f = self.recording / fname
            new = not f.is_file() or f.stat().st_size == 0
            # repr of an int or a float is _cell's text; only optional fields can be None
            lines = [",".join(map(_cell if optional else repr, r)) for r in rows]
            with open(f, "a", encoding="ascii", newline="\n") as fh:
                if new:
                    fh.write(",".join(("time", *fields)) + "\n")
                fh.write("\n".join(lines) + "\n")
            self.samples_stored[name] = self.samples_stored.get(name, 0) + len(rows)
            newest = max(r[0] for r in rows)
            self.last_time_ns[name] = max(self.last_time_ns.get(name, newest), newest)
        with open(self.path / MESSAGES_LOG, "a", encoding="ascii") as fh:
            fh.write(f"{msg.message_id}\n")
        self.message_ids.add(msg.message_id)
        return True

    def sort_by_time(self) -> None:
        """Rewrite each sensor file with its rows in time order (stable; the same lines).

        Messages are appended as they arrive, so a late or reordered batch leaves its rows out of
        order in the file; a recording file has them in time order (the readers' sanity layer
        would otherwise take a late batch for a clock jump).  Each file is replaced atomically, so
        a crash leaves either the old or the sorted file.
        """
        for fname, _, _ in SENSOR_FIELDS.values():
            f = self.recording / fname
            if not f.is_file():
                continue
            header, *rows = f.read_text(encoding="ascii").splitlines()
            times = [int(r.split(",", 1)[0]) for r in rows]
            if all(a <= b for a, b in zip(times, times[1:])):
                continue
            order = sorted(range(len(rows)), key=times.__getitem__)
            tmp = f.with_suffix(".csv.tmp")
            tmp.write_text("\n".join([header, *(rows[i] for i in order)]) + "\n", encoding="ascii")
            os.replace(tmp, f)

    def mark_ended(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / ENDED_MARK).write_text("")

    def has_samples(self) -> bool:
        return any(self.samples_stored.values())


def existing_sessions(root) -> list[tuple[str, str]]:
    """(deviceId, sessionId) of the session folders under ``root`` (for a restart).

    Parameters
    ----------
    root : path-like
        The server's ``--out``.

    Returns
    -------
    list of (str, str)
        Sorted by device, then session: the ``root/<deviceId>/<sessionId>/`` folders whose names
        are safe ids (:data:`~pdrkit.live.messages.ID_PATTERN`) and that hold ``messages.log``,
        ended or not; empty when ``root`` is not a folder.
    """
    root = Path(root)
    found = []
    if not root.is_dir():
        return found
    for dev in sorted(p for p in root.iterdir() if p.is_dir() and ID_PATTERN.fullmatch(p.name)):
        for ses in sorted(p for p in dev.iterdir() if p.is_dir() and ID_PATTERN.fullmatch(p.name)):
            if (ses / MESSAGES_LOG).is_file():
                found.append((dev.name, ses.name))
    return found

