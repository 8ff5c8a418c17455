"""Sensor Logger HTTP push messages: parse and validate one request body.

The app (``PUSHING.md`` of tszheichoi/awesome-sensor-logger) posts, once per batch period::

    {"messageId": 0, "sessionId": "...", "deviceId": "...",
     "payload": [{"name": "accelerometer", "time": 1698501144401773000, "values": {"x": .., "y": .., "z": ..}}, ...]}

``time`` is UTC epoch nanoseconds; ``messageId`` increases by one per message of a session.  The
per-sensor ``values`` keys are the columns of the app's own CSV export (:data:`SENSOR_FIELDS`).
A message whose ``end`` key is true ends its session (``pdrkit replay`` sends one; the app does not,
so a phone's session ends when it has been idle for ``--idle-s``).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

#: Sensor name in the push payload -> (CSV file of the Sensor Logger export, value fields in order,
#: fields that may be missing).  The stored files are what the app's own export holds, so
#: :mod:`pdrkit.io.sensorlogger` reads a stored session.
SENSOR_FIELDS = {
    "accelerometer": ("Accelerometer.csv", ("z", "y", "x"), ()),
    "gravity": ("Gravity.csv", ("z", "y", "x"), ()),
    "totalacceleration": ("TotalAcceleration.csv", ("z", "y", "x"), ()),
    "gyroscope": ("Gyroscope.csv", ("z", "y", "x"), ()),
    "gyroscopeuncalibrated": ("GyroscopeUncalibrated.csv", ("z", "y", "x"), ()),
    "magnetometer": ("Magnetometer.csv", ("z", "y", "x"), ()),
    "magnetometeruncalibrated": ("MagnetometerUncalibrated.csv", ("z", "y", "x"), ()),
    "orientation": ("Orientation.csv", ("qz", "qy", "qx", "qw", "roll", "pitch", "yaw"), ()),
    "barometer": ("Barometer.csv", ("relativeAltitude", "pressure"), ("relativeAltitude",)),
    "location": ("Location.csv", ("bearingAccuracy", "speedAccuracy", "verticalAccuracy", "horizontalAccuracy",
                                  "speed", "bearing", "altitude", "longitude", "latitude"),
                 ("bearingAccuracy", "speedAccuracy", "verticalAccuracy", "horizontalAccuracy", "speed",
                  "bearing", "altitude")),
}

#: Session and device ids become folder names: letters, digits, ``.``, ``_``, ``-``; 1 to 64
#: characters; not starting with a dot (so never ``..``).
ID_PATTERN = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,63}")
#: Largest epoch time accepted, ns (year 2262, the int64 limit).
MAX_TIME_NS = 2**63 - 1
#: Integers this large (in magnitude) are left to :func:`_row` (past about 2^1024 a float
#: conversion overflows).
_MAX_INT_FLOAT = 2**1023


class PushError(ValueError):
    """A rejected message; ``reason`` is the counter it goes to on ``GET /status``."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class PushMessage:
    """One validated push message.

    Attributes
    ----------
    message_id : int
    session_id, device_id : str
        Safe as folder names (:data:`ID_PATTERN`).
    rows : dict of str to list of tuple
        Sensor name -> rows ``(time_ns, value, ...)`` in :data:`SENSOR_FIELDS` order (None for a
        missing optional field), in payload order.
    unknown : dict of str to int
        Payload entries of sensors not in :data:`SENSOR_FIELDS` (ignored), by name.
    end : bool
        The message ends its session.
    """

    message_id: int
    session_id: str
    device_id: str
    rows: dict
    unknown: dict
    end: bool = False

    @property
    def n_samples(self) -> int:
        return sum(len(r) for r in self.rows.values())


def _reject_constant(name):
    raise PushError("non_finite", f"non-finite number {name} in the JSON body")


def _check_id(value, key: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise PushError("wrong_type", f"'{key}' must be a string; got {type(value).__name__}")
    s = str(value)
    if not ID_PATTERN.fullmatch(s):
        raise PushError("bad_id", f"'{key}' {s[:80]!r} is not a safe name (letters, digits, '.', '_', '-'; at most 64; no leading dot)")
    return s


def _number(v, where: str, optional: bool):
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PushError("wrong_type", f"{where} must be a number; got {type(v).__name__}")
    try:
        v = float(v)
    except OverflowError:  # an integer beyond the float range
        raise PushError("non_finite", f"{where} is not finite") from None
    if not math.isfinite(v):
        raise PushError("non_finite", f"{where} is not finite")
    return v


def _row(item, i: int):
    """(name, row) of one payload entry, or (name, None) for an unknown sensor."""
    if not isinstance(item, dict):
        raise PushError("wrong_type", f"payload[{i}] must be an object; got {type(item).__name__}")
    name = item.get("name")
    if not isinstance(name, str):
        raise PushError("wrong_type", f"payload[{i}].name must be a string")
    if name not in SENSOR_FIELDS:
        return name, None
    t = item.get("time")
    if isinstance(t, bool) or not isinstance(t, int) or not 0 <= t <= MAX_TIME_NS:
        raise PushError("wrong_type", f"payload[{i}].time must be an integer epoch time in ns; got {t!r:.40}")
    values = item.get("values")
    if not isinstance(values, dict):
        raise PushError("wrong_type", f"payload[{i}].values must be an object")
    _, fields, optional = SENSOR_FIELDS[name]
    row = [t]
    for f in fields:
        if f not in values and f not in optional:
            raise PushError("wrong_type", f"payload[{i}] ({name}) has no values.{f}")
        row.append(_number(values.get(f), f"payload[{i}].values.{f}", f in optional))
    return name, tuple(row)


#: Sensors whose value fields are all required (the fast path of :func:`parse_message`).
_ALL_REQUIRED = {name: fields for name, (_, fields, optional) in SENSOR_FIELDS.items() if not optional}


def _plain_row(item: dict, fields: tuple):
    """The row of the common payload entry (what :func:`_row` returns for it), or None when it is
    not one: its time an int epoch ns in range, each field a finite int or float (not bool).  One
    pass with no checks named, as a 1 s batch of four sensors at 100 Hz holds 400 of them."""
    t, values = item.get("time"), item.get("values")
    if type(t) is not int or not 0 <= t <= MAX_TIME_NS or type(values) is not dict:
        return None
    row = [t]
    for f in fields:
        v = values.get(f)
        if type(v) is float:
            if not -math.inf < v < math.inf:
                return None
        elif type(v) is int and -_MAX_INT_FLOAT < v < _MAX_INT_FLOAT:
            v = float(v)
        else:
            return None
        row.append(v)
    return tuple(row)


def parse_message(body: bytes) -> PushMessage:
    """Validate one request body.

    Parameters
    ----------
    body : bytes
        The JSON request body.

    Returns
    -------
    PushMessage

    Raises
    ------
    PushError
        The body is not JSON (``bad_json``), holds NaN or infinities (``non_finite``), has a field of
        the wrong type (``wrong_type``) or an id that is not a safe folder name (``bad_id``).  A
        message is accepted or rejected as a whole.
    """
    try:
        doc = json.loads(body, parse_constant=_reject_constant)
    except PushError:
        raise
    except (ValueError, UnicodeDecodeError) as e:
        raise PushError("bad_json", f"malformed JSON: {e}") from None
    except RecursionError:
        raise PushError("bad_json", "malformed JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise PushError("wrong_type", f"the body must be a JSON object; got {type(doc).__name__}")
    mid = doc.get("messageId")
    if isinstance(mid, bool) or not isinstance(mid, int) or mid < 0:
        raise PushError("wrong_type", f"'messageId' must be a non-negative integer; got {mid!r:.40}")
    session = _check_id(doc.get("sessionId"), "sessionId")
    device = _check_id(doc.get("deviceId", "unknown-device"), "deviceId")
    payload = doc.get("payload", [])
    if not isinstance(payload, list):
        raise PushError("wrong_type", "'payload' must be a list")
    rows: dict = {}
    unknown: dict = {}
    for i, item in enumerate(payload):
        name = item.get("name") if type(item) is dict else None
        fields = _ALL_REQUIRED.get(name) if type(name) is str else None
        row = None if fields is None else _plain_row(item, fields)
        if row is None:  # anything but the common case: _row names what is wrong
            name, row = _row(item, i)
        if row is None:
            unknown[name] = unknown.get(name, 0) + 1
        else:
            rows.setdefault(name, []).append(row)
    end = doc.get("end", False)
    if type(end) is not bool:
        raise PushError("wrong_type", f"'end' must be true or false; got {end!r:.40}")
    return PushMessage(mid, session, device, rows, unknown, end)
