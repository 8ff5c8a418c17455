"""A recording as Sensor Logger HTTP push messages (``pdrkit replay``).

Each stream goes out under the app's sensor name: ``accelerometer`` (gravity-inclusive) as
``totalacceleration``, ``linear_acceleration`` as ``accelerometer``, ``gravity``, ``gyroscope``,
``magnetometer``; GPS fixes as ``location``.  Values are in the package's units (m/s^2 with
Android's signs, rad/s, uT), which are the app's Android units, so the stored session reads back
with the same numbers.  Orientation and pressure are not sent (the app's quaternion and hPa would
not give the recording's numbers back exactly).  Sample times are ``start + round(t_s * 1e9)`` ns,
``start`` the recording's start time (UTC) or 2020-01-01 when it has none.
"""

from __future__ import annotations

import datetime as _dt
import http.client
import json
import math
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass

import numpy as np

from ..errors import PdrkitError
from ..recording import Recording

#: Recording stream -> Sensor Logger push name.
PUSH_NAMES = {
    "accelerometer": "totalacceleration",
    "linear_acceleration": "accelerometer",
    "gravity": "gravity",
    "gyroscope": "gyroscope",
    "magnetometer": "magnetometer",
}
DEFAULT_START = _dt.datetime(2020, 1, 1, tzinfo=_dt.timezone.utc)
_GPS_FIELDS = (("latitude", "lat_deg"), ("longitude", "lon_deg"), ("altitude", "alt_m"),
               ("speed", "speed_mps"), ("bearing", "course_deg"), ("horizontalAccuracy", "accuracy_m"))


def start_ns(rec: Recording) -> int:
    """Epoch ns of the recording's ``t_s = 0`` (its start time, taken as UTC when naive).

    Parameters
    ----------
    rec : Recording
        Its ``start_time``; without one, :data:`DEFAULT_START` (2020-01-01 UTC).

    Returns
    -------
    int
        UTC epoch ns (to the microsecond of the start time).
    """
    st = rec.start_time or DEFAULT_START
    if st.tzinfo is None:
        st = st.replace(tzinfo=_dt.timezone.utc)
    delta = st - _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
    return (delta.days * 86400 + delta.seconds) * 10**9 + delta.microseconds * 1000


def _entries(rec: Recording, t0_ns: int) -> list[tuple[int, dict]]:
    """(time_ns, payload entry) of every sample sent, unsorted."""
    out = []
    for stream_name, push_name in PUSH_NAMES.items():
        s = rec.get(stream_name)
        if s is None:
            continue
        times = t0_ns + np.round(s.t_s * 1e9).astype(np.int64)
        for t, (x, y, z) in zip(times.tolist(), s.values[:, :3].tolist()):
            out.append((t, {"name": push_name, "time": t, "values": {"x": x, "y": y, "z": z}}))
    if rec.gps is not None and len(rec.gps):
        times = t0_ns + np.round(rec.gps.t_s * 1e9).astype(np.int64)
        cols = {k: getattr(rec.gps, a).tolist() for k, a in _GPS_FIELDS}
        for i, t in enumerate(times.tolist()):
            vals = {k: v[i] for k, v in cols.items() if math.isfinite(v[i])}
            out.append((t, {"name": "location", "time": t, "values": vals}))
    return out


def push_messages(rec: Recording, *, batch_s: float = 1.0, device_id: str = "replay",
                  session_id: str | None = None, end: bool = True) -> list[dict]:
    """The push messages of a whole recording, one per ``batch_s`` of its time.

    Parameters
    ----------
    rec : Recording
    batch_s : float
        Batch period, s (> 0).
    device_id, session_id : str
        The ids sent; ``session_id`` defaults to ``replay-<start ns>``.
    end : bool
        Send a last message with ``"end": true`` and an empty payload.

    Returns
    -------
    list of dict
        In time order; each has ``messageId`` (0, 1, ...) and ``t_end_s``, the recording time its
        batch ends at (not a Sensor Logger field; the server ignores it).
    """
    if not (math.isfinite(batch_s) and batch_s > 0):
        raise PdrkitError(f"batch_s must be a positive number of seconds; got {batch_s!r}")
    t0_ns = start_ns(rec)
    session_id = session_id or f"replay-{t0_ns}"
    entries = sorted(_entries(rec, t0_ns), key=lambda e: e[0])
    if not entries:
        raise PdrkitError(f"{rec.source}: nothing to replay (no accelerometer, gyroscope, magnetometer or GPS)")
    first = entries[0][0]
    msgs, batch, k = [], [], 0
    for t, e in entries:
        kk = int((t - first) // int(batch_s * 1e9))
        if kk != k and batch:
            msgs.append(batch)
            batch = []
        k = kk
        batch.append(e)
    msgs.append(batch)
    out = [{"messageId": i, "sessionId": session_id, "deviceId": device_id, "payload": b,
            "t_end_s": (b[-1]["time"] - first) / 1e9} for i, b in enumerate(msgs)]
    if end:
        out.append({"messageId": len(out), "sessionId": session_id, "deviceId": device_id, "payload": [],
                    "end": True, "t_end_s": out[-1]["t_end_s"]})
    return out


@dataclass(frozen=True)
class ReplayResult:
    """What :func:`send` did: messages sent, samples, and each push's round-trip time (s)."""

    messages: int
    samples: int
    latency_s: tuple
    responses: tuple


def check_push_url(url: str) -> str:
    """Check a push URL before anything is sent (a typo in ``--url`` is bad input, not an internal
    error).

    Parameters
    ----------
    url : str
        The server's push URL, ``http://HOST:PORT/push`` (or https).

    Returns
    -------
    str
        ``url``, unchanged.

    Raises
    ------
    PdrkitError
        Naming ``--url``: not http(s), no host, a port out of range or not a number, a malformed
        IPv6 address, or spaces or control characters in it.
    """
    if any(c.isspace() or ord(c) < 32 or ord(c) == 127 for c in url):
        raise PdrkitError(f"--url {url!r}: spaces or control characters in a URL")
    try:
        parts = urllib.parse.urlsplit(url)
        parts.port  # noqa: B018 (raises ValueError for a port out of range or not a number)
    except ValueError as e:
        raise PdrkitError(f"--url {url!r}: not a URL ({e})") from None
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise PdrkitError(f"--url {url!r}: give the server's push URL, http://HOST:PORT/push")
    return url


def _reply(raw: bytes) -> dict:
    """A reply body as JSON, or its first line as ``message`` (a server other than pdrkit live)."""
    try:
        out = json.loads(raw or b"{}")
    except ValueError:
        lines = raw.decode("utf-8", "replace").strip().splitlines()
        return {"message": lines[0][:200] if lines else ""}
    return out if isinstance(out, dict) else {"message": out}


def post(url: str, body: bytes, *, token: str | None = None, timeout_s: float = 30.0) -> tuple[int, dict]:
    """POST a JSON body; (status, decoded JSON reply).

    Parameters
    ----------
    url : str
        Where to post (``http://HOST:PORT/push``).
    body : bytes
        The JSON body, sent as ``Content-Type: application/json``.
    token : str or None, optional
        Sent as ``Authorization: Bearer <token>`` when given (not empty).
    timeout_s : float, optional
        For the request, s.

    Returns
    -------
    status : int
        The HTTP status, also for an error status (4xx, 5xx: returned, not raised).
    reply : dict
        The reply's JSON object (``{}`` for an empty body); a reply that is JSON but not an
        object is ``{"message": value}``, one that is not JSON ``{"message": <its first line, at
        most 200 characters>}``.

    Notes
    -----
    A server that cannot be reached raises what :mod:`urllib` raises (``URLError``, ``OSError``,
    ``http.client.HTTPException``); :func:`send` turns those into a :class:`PdrkitError`.
    """
    headers = {"Content-Type": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    req = urllib.request.Request(url, data=body, headers=headers, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as r:
            return r.status, _reply(r.read())
    except urllib.error.HTTPError as e:
        with e:
            return e.code, _reply(e.read())


def send(messages, url: str, *, speed: float = 1.0, token: str | None = None,
         timeout_s: float = 30.0) -> ReplayResult:
    """Send messages at ``speed`` times real time (``inf``: as fast as the server answers).

    Parameters
    ----------
    messages : list of dict
        From :func:`push_messages` (``t_end_s`` paces them).
    url : str
        The server's ``/push`` URL.
    speed : float
        > 0.
    token : str or None
        Sent as ``Authorization: Bearer``.
    timeout_s : float
        Per request, s.

    Returns
    -------
    ReplayResult

    Raises
    ------
    PdrkitError
        The server cannot be reached, or rejects a message.  A 200 answer counts as stored,
        whatever its body: Sensor Logger's protocol asks no more of a receiver.
    """
    if not speed > 0:
        raise PdrkitError(f"--speed must be > 0; got {speed!r}")
    check_push_url(url)
    t_wall0 = time.monotonic()
    latencies, statuses, samples = [], [], 0
    for m in messages:
        due = t_wall0 + m["t_end_s"] / speed
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        body = json.dumps({k: v for k, v in m.items() if k != "t_end_s"}).encode()
        tick = time.monotonic()
        try:
            status, reply = post(url, body, token=token, timeout_s=timeout_s)
        except (urllib.error.URLError, OSError, http.client.HTTPException) as e:
            # HTTPException: what answered is not an HTTP server (a bad status line), or the URL's
            # path cannot be sent
            why = " ".join(str(getattr(e, "reason", e)).split())[:200]  # one line
            if isinstance(e, http.client.BadStatusLine):
                why = f"not an HTTP server: {why}"
            raise PdrkitError(f"{url}: cannot push message {m['messageId']} ({why})") from None
        latencies.append(time.monotonic() - tick)
        if status != 200:
            raise PdrkitError(f"{url}: message {m['messageId']} rejected with {status}: {reply.get('message', reply)}")
        statuses.append(status)
        samples += len(m["payload"])
    return ReplayResult(len(latencies), samples, tuple(latencies), tuple(statuses))
