"""A phyphox phone's remote-access interface, polled as a live source (``pdrkit live --phyphox URL``).

phyphox (RWTH Aachen) serves, when "Allow remote access" is on, a REST interface on the phone
(documented on the phyphox wiki, "Remote-interface communication"; port 8080 on Android, 80 on iOS):

* ``GET /config``: the running experiment; ``inputs`` lists each sensor (``source``: ``accelerometer``,
  ``linear_acceleration``, ``gravity``, ``gyroscope``, ``magnetic_field``, ``pressure``,
  ``location``...) with its ``outputs``, e.g. ``[{"x": "accX"}, {"y": "accY"}, {"z": "accZ"},
  {"t": "acc_time"}]`` (the buffer names of phyphox's own raw-sensor experiments);
* ``GET /get?acc_time=T&accX=T|acc_time&...``: per buffer ``{"size", "updateMode", "buffer": [...]}``
  and ``status`` (``session``, ``measuring``...).  ``=full`` asks for the whole buffer, ``=T`` for
  the values above ``T``, ``=T|ref`` for the values at the indices where buffer ``ref`` is above
  ``T``; values are printed with 8 significant digits (``null`` for NaN);
* ``GET /time``: the START and PAUSE events, each with its experiment time and system time
  (epoch s), mapping the experiment's ``t`` buffers to UTC;
* ``GET /control?cmd=start``: starts the measurement.

:class:`PhyphoxPoller` reads every sensor buffer of the experiment incrementally (each sensor's
time buffer is the threshold reference of its value buffers, as phyphox's own web page does) and
turns each poll's new samples into a :class:`~pdrkit.live.messages.PushMessage` under the Sensor
Logger names (:data:`PUSH_NAME`), so a phyphox session is stored, streamed and run exactly as a
pushed one.  phyphox's threshold is nudged up by about 1e-7 of its value and the times are
printed to 8 digits, so a sample can come twice: a row whose time is not after the last one kept
is dropped.  A "clear data" on the phone restarts the experiment time (phyphox then answers with
full buffers): that starts a new session.  Only the standard library's :mod:`urllib` is used, one
connection per request (the phone's server does not keep connections alive).
"""

from __future__ import annotations

import json
import math
import re
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field

from .messages import ID_PATTERN, PushMessage

#: phyphox input ``source`` -> (Sensor Logger push name, phyphox output per field of
#: :data:`pdrkit.live.messages.SENSOR_FIELDS`, in its order; None: not given by phyphox).  phyphox's
#: acceleration is already in Android's convention on both platforms; pressure is hPa, as the
#: app's barometer; location direction is degrees clockwise from true north, as its bearing.
PUSH_NAME = {
    "accelerometer": ("totalacceleration", ("z", "y", "x")),
    "linear_acceleration": ("accelerometer", ("z", "y", "x")),
    "gravity": ("gravity", ("z", "y", "x")),
    "gyroscope": ("gyroscope", ("z", "y", "x")),
    "magnetic_field": ("magnetometer", ("z", "y", "x")),
    "pressure": ("barometer", (None, "x")),
    "location": ("location", (None, None, "zAccuracy", "accuracy", "v", "dir", "z", "lon", "lat")),
}
#: Outputs a sample cannot be stored without (the others may be null).
REQUIRED = {"pressure": ("x",), "location": ("lat", "lon")}


class PhyphoxError(RuntimeError):
    """The phone cannot be reached or answers with something that is not phyphox's interface."""


@dataclass(frozen=True)
class Stream:
    """One sensor of the experiment: its push name, time buffer and value buffers (None: absent)."""

    source: str
    name: str
    time_buffer: str
    buffers: tuple


def streams_from_config(config: dict) -> list[Stream]:
    """The sensors of a ``/config`` answer that pdrkit stores, in their order there.

    Parameters
    ----------
    config : dict
        The decoded ``/config`` JSON.

    Returns
    -------
    list of Stream
        Inputs of :data:`PUSH_NAME` sources with a time buffer and every required output; others
        (light, audio, Bluetooth...) are left out.
    """
    out = []
    inputs = config.get("inputs") if isinstance(config, dict) else None
    for inp in inputs if isinstance(inputs, list) else []:
        source = inp.get("source") if isinstance(inp, dict) else None
        if source not in PUSH_NAME:
            continue
        outputs = {}
        for o in inp.get("outputs") or []:
            if isinstance(o, dict):
                outputs.update({k: v for k, v in o.items() if isinstance(v, str) and v})
        name, fields = PUSH_NAME[source]
        required = REQUIRED.get(source, [f for f in fields if f])
        if "t" not in outputs or any(f not in outputs for f in required):
            continue
        out.append(Stream(source, name, outputs["t"], tuple(outputs.get(f) if f else None for f in fields)))
    return out


def get_query(streams, last_t: dict) -> str:
    """The ``/get`` query for every buffer: all of it at first, then what is after ``last_t``.

    Parameters
    ----------
    streams : list of Stream
        The experiment's sensors (:func:`streams_from_config`).
    last_t : dict
        Time buffer -> experiment time of the last sample kept, s; for a stream whose time buffer
        is absent, ``=full`` for it and each of its value buffers.

    Returns
    -------
    str
        The query string without its ``?``: per stream, its time buffer ``=T`` and each value
        buffer ``=T|<time buffer>`` (``T`` the ``repr`` of the float), ``|`` left unescaped.
    """
    params = []
    for s in streams:
        t = last_t.get(s.time_buffer)
        since = "full" if t is None else repr(float(t))
        params.append((s.time_buffer, since))
        for b in s.buffers:
            if b is not None:
                params.append((b, since if t is None else f"{since}|{s.time_buffer}"))
    return urllib.parse.urlencode(params, safe="|")


def epoch_ns_of(events: list, t_s: float) -> int:
    """UTC epoch ns of experiment time ``t_s`` from the ``/time`` events (the last START at or
    before it; the first START for earlier times).

    Parameters
    ----------
    events : list
        The ``/time`` events (dicts; those with ``event`` ``"START"`` are used, in their order:
        ``experimentTime``, s, and ``systemTime``, epoch s, taken to the millisecond).
    t_s : float
        Experiment time, s.

    Returns
    -------
    int
        UTC epoch ns.

    Raises
    ------
    PhyphoxError
        ``events`` has no START event (the measurement has not been started).
    """
    starts = [e for e in events if isinstance(e, dict) and e.get("event") == "START"]
    if not starts:
        raise PhyphoxError("/time has no START event (the measurement has not been started)")
    ref = starts[0]
    for e in starts:
        if float(e["experimentTime"]) <= t_s:
            ref = e
    return int(round(float(ref["systemTime"]) * 1000)) * 10**6 + int(round((t_s - float(ref["experimentTime"])) * 1e9))


def _values(doc: dict, name: str | None, n: int):
    if name is None:
        return [None] * n
    buf = doc.get(name, {}).get("buffer", [])
    return [None if v is None or not math.isfinite(v) else float(v) for v in buf[:n]]


def rows_from_get(doc: dict, streams, last_t: dict, events: list) -> tuple[dict, dict, bool]:
    """New rows of a ``/get`` answer.

    Parameters
    ----------
    doc : dict
        The decoded ``/get`` JSON (its ``buffer`` object).
    streams : list of Stream
    last_t : dict
        Time buffer -> experiment time of the last sample kept, s (absent: none yet).
    events : list
        The ``/time`` events.

    Returns
    -------
    rows : dict
        Push name -> rows ``(time_ns, value, ...)`` in :data:`pdrkit.live.messages.SENSOR_FIELDS`
        order, in time order.
    last_t : dict
        Updated.
    cleared : bool
        A buffer came back whole after an incremental request, or starts before the last time
        kept: the data were cleared on the phone (the new rows belong to a new session).
    """
    buffers = doc.get("buffer") or {}
    rows, new_last, cleared = {}, dict(last_t), False
    for s in streams:
        tb = buffers.get(s.time_buffer)
        if not isinstance(tb, dict):
            continue
        prev = last_t.get(s.time_buffer)
        times = [v for v in tb.get("buffer", [])]
        if prev is not None and (tb.get("updateMode") == "full" or (times and times[0] is not None and times[0] < prev - 1.0)):
            cleared, prev = True, None
        cols = [_values(buffers, b, len(times)) for b in s.buffers]
        n = min([len(times)] + [len(c) for c, b in zip(cols, s.buffers) if b is not None])
        required = [i for i, b in enumerate(s.buffers) if b is not None and
                    (s.source not in REQUIRED or PUSH_NAME[s.source][1][i] in REQUIRED[s.source])]
        out = []
        for k in range(n):
            t = times[k]
            if t is None or not math.isfinite(t) or (prev is not None and t <= prev):
                continue
            vals = [c[k] for c in cols]
            if any(vals[i] is None for i in required):
                continue
            out.append((epoch_ns_of(events, float(t)), *vals))
            prev = float(t)
        if prev is not None:
            new_last[s.time_buffer] = prev
        if out:
            rows.setdefault(s.name, []).extend(out)
    return rows, new_last, cleared


def safe_id(text: str, fallback: str) -> str:
    """``text`` as a folder-safe id (:data:`pdrkit.live.messages.ID_PATTERN`).

    Parameters
    ----------
    text : str
        Any text: each run of characters other than letters, digits, ``_``, ``.`` and ``-``
        becomes ``-``, leading and trailing ``-`` and ``.`` are removed, and the result is cut to
        64 characters.
    fallback : str
        Returned (unchecked) when that leaves no safe id (an empty one).

    Returns
    -------
    str
    """
    s = re.sub(r"[^A-Za-z0-9_.\-]+", "-", text).strip("-.")[:64]
    return s if ID_PATTERN.fullmatch(s) else fallback


@dataclass
class PhyphoxPoller:
    """Polls one phone; :meth:`poll` returns the new samples as a push message (its
    ``message_id`` is the poll's number; the server numbers the messages it stores).

    Parameters
    ----------
    url : str
        The phone's address as phyphox shows it, e.g. ``http://192.168.1.20:8080``.
    timeout_s : float
        Per request, s.
    start : bool
        Send ``/control?cmd=start`` when the first poll finds the measurement stopped.
    """

    url: str
    timeout_s: float = 5.0
    start: bool = True
    device_id: str = ""
    streams: list = field(default_factory=list)
    events: list = field(default_factory=list)
    last_t: dict = field(default_factory=dict)
    phone_session: str | None = None
    clears: int = 0
    polls: int = 0
    samples: int = 0
    measuring: bool = False

    def __post_init__(self):
        u = urllib.parse.urlsplit(self.url if "://" in self.url else "http://" + self.url)
        if u.scheme != "http" or not u.hostname:
            raise ValueError(f"--phyphox {self.url!r}: expected http://HOST:PORT as phyphox shows it")
        self.url = f"http://{u.netloc}"
        self.device_id = safe_id(f"phyphox-{u.hostname}-{u.port or 80}", "phyphox")

    def _json(self, path: str):
        try:
            with urllib.request.urlopen(self.url + path, timeout=self.timeout_s) as r:
                return json.loads(r.read())
        except (urllib.error.URLError, OSError) as e:
            raise PhyphoxError(f"{self.url}{path.split('?')[0]}: {getattr(e, 'reason', e)}") from None
        except ValueError as e:
            raise PhyphoxError(f"{self.url}{path.split('?')[0]}: not JSON ({e})") from None

    @property
    def session_id(self) -> str:
        base = safe_id(f"phyphox-{self.phone_session or 'session'}", "phyphox-session")
        return base if not self.clears else f"{base[:58]}-c{self.clears}"

    def new_session(self) -> None:
        """Store what follows as a new session (the data were cleared, or the last one has ended)."""
        self.clears += 1

    def _connect(self) -> None:
        self.streams = streams_from_config(self._json("/config"))
        if not self.streams:
            raise PhyphoxError(f"{self.url}: the phyphox experiment has no accelerometer, gyroscope, "
                               "magnetometer, pressure or location buffers")

    def poll(self) -> PushMessage | None:
        """One ``/get`` (and ``/time`` when it brought values): the new samples, or None."""
        if not self.streams:
            self._connect()
        doc = self._json("/get?" + get_query(self.streams, self.last_t))
        status = doc.get("status") or {}
        self.measuring = bool(status.get("measuring"))
        session = str(status.get("session") or "")
        if self.phone_session is not None and session != self.phone_session:  # another experiment
            self.streams, self.last_t, self.clears = [], {}, 0
            self.phone_session = session
            return None
        self.phone_session = session
        if not self.measuring and self.start and self.polls == 0:
            self._json("/control?cmd=start")
        self.polls += 1
        if not any((doc.get("buffer") or {}).get(s.time_buffer, {}).get("buffer") for s in self.streams):
            return None
        # After the /get, so it holds every START event before the samples (a pause and resume adds one).
        self.events = self._json("/time")
        if not isinstance(self.events, list) or not any(isinstance(e, dict) and e.get("event") == "START"
                                                        for e in self.events):
            return None
        rows, last_t, cleared = rows_from_get(doc, self.streams, self.last_t, self.events)
        if cleared:
            self.new_session()
            rows, last_t, _ = rows_from_get(doc, self.streams, {}, self.events)
        self.last_t = last_t
        if not rows:
            return None
        msg = PushMessage(self.polls, self.session_id, self.device_id, rows, {})
        self.samples += msg.n_samples
        return msg
