"""GetSensorData logfiles (the Android app of the IPIN competitions): ``;``-separated typed lines.

Lines read (the ``%`` header documents them): ``ACCE``/``GYRO``/``MAGN;AppTs;SensorTs;x;y;z;acc``
(m/s^2 with gravity, rad/s, uT), ``AHRS;AppTs;SensorTs;PitchX;RollY;YawZ;q2;q3;q4;acc`` (degrees),
``PRES;AppTs;SensorTs;mbar;acc``, ``GNSS;AppTs;SensorTs;lat;lon;alt;bearing;accuracy;speed;...`` and
the ground truth ``POSI;AppTs;counter;lat;lon;floor;building``.  Other line types (WIFI, BLE4, LIGH,
SOUN, ...) are skipped.

Clock: ``AppTimestamp`` is the common clock of all lines.  Its spacing is jittery (events arrive in
bursts), while ``SensorTimestamp`` spacing is the accurate sample interval, so each motion sample's
time is ``SensorTimestamp + c`` with one offset ``c`` from the low end of AppTs - SensorTs over
ACCE/GYRO/MAGN lines (see ``_common.sensor_clock_offset``): sensor spacing, on the app clock.  ``t_s = 0`` is the earliest such sample.  (The truth
sidecars count from the first sensor line's AppTimestamp instead, which was stamped with the
delivery latency of the first burst, so the two bases differ by a constant of up to ~0.1 s, reported
in ``metadata["truth_base_offset_s"]`` = our t_s of that first AppTimestamp.)  GNSS and POSI use their
AppTimestamp.

Translation: AHRS is the phone's rotation-vector attitude with YawZ counter-clockwise and PitchX
negated relative to Android's getOrientation (checked: ``-YawZ`` equals the quaternion's azimuth
exactly and the tilt-compensated magnetometer heading within 0.1 deg median), so the orientation
stream is ``(-YawZ, -PitchX, RollY)`` in rad, azimuth clockwise from magnetic north.  PRES mbar ->
Pa.  POSI -> ``reference["landmarks"]``: DataFrame ``t_s, lat_deg, lon_deg, floor, building, counter``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..angles import wrap_pi_modulo
from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import head_text, parse_block, read_text, sensor_clock_offset, time_reference

NAME = "getsensordata"

_FIELDS = {"ACCE": 7, "GYRO": 7, "MAGN": 7, "AHRS": 10, "PRES": 5, "GNSS": 11, "POSI": 7}
_STREAMS = {"ACCE": "accelerometer", "GYRO": "gyroscope", "MAGN": "magnetometer"}
_LINE = re.compile(r"^(ACCE|GYRO|MAGN|AHRS|PRES|GNSS|POSI);", re.M)
#: Sensor-minus-app offsets spreading more than this (IQR) mean SensorTimestamp is not one clock.
_MAX_OFFSET_IQR_S = 0.5


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a GetSensorData logfile (cheap: reads at most a few kB).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if not path.is_file():
        return False
    head = head_text(path, 16384)
    return "GetSensorData" in head[:300] or len(_LINE.findall(head)) >= 3


def read(path: Path) -> Recording:
    """Read a GetSensorData logfile.

    The reader protocol of :mod:`pdrkit.io` (path as :func:`sniff` accepted it; a Recording;
    RecordingError naming the file); the translation is in the module docstring.

    Parameters
    ----------
    path : pathlib.Path
        The file or folder :func:`sniff` accepted.

    Returns
    -------
    Recording
        Built by :func:`pdrkit.recording.build_recording`: package units, Android device axes,
        ``t_s`` in s since the first sample of any sensor; ``format`` is this module's ``NAME``.

    Raises
    ------
    RecordingError
        Damaged or unusable input (unreadable file, missing tables or columns, no sensor data);
        the message is ``"<path>: <problem>"``.
    """
    import pandas as pd

    text = read_text(path)
    lines = text.splitlines()
    header = [ln for ln in lines[:80] if ln.startswith("%")]
    prefix = np.array([ln[:5] for ln in lines])
    tables = {}
    for kind, n in _FIELDS.items():
        idx = np.flatnonzero(prefix == kind + ";")
        if not idx.size:
            continue
        tables[kind] = parse_block([lines[i] for i in idx], ";", list(range(1, n)), n + 8)
    sensors = [k for k in ("ACCE", "GYRO", "MAGN", "AHRS", "PRES") if k in tables]
    if not sensors:
        raise RecordingError(path, "GetSensorData logfile without ACCE, GYRO, MAGN, AHRS or PRES lines")

    notes = []
    offset_src = [k for k in ("ACCE", "GYRO", "MAGN") if k in tables] or sensors
    offset = _offset(tables, offset_src)
    raw = {}
    for kind in sensors:
        a = tables[kind]
        t = _sample_times(a, offset, kind, notes)
        if kind in _STREAMS:
            raw[_STREAMS[kind]] = (t, a[:, 2:5])
        elif kind == "AHRS":
            pitch, roll, yaw = np.deg2rad(a[:, 2]), np.deg2rad(a[:, 3]), np.deg2rad(a[:, 4])
            raw["orientation"] = (t, np.column_stack([wrap_pi_modulo(-yaw), -pitch, roll]))
        elif kind == "PRES":
            raw["pressure"] = (t, 100.0 * a[:, 2:3])
    first_app = time_reference(*(tables[k][:, 0] for k in sensors))

    gps = None
    if "GNSS" in tables:
        g = tables["GNSS"]
        # The app logs some fixes twice (same SensorTimestamp and position).
        _, keep = np.unique(g[:, [1, 2, 3]], axis=0, return_index=True)
        g = g[np.sort(keep)]
        gps = {"t": g[:, 0], "lat_deg": g[:, 2], "lon_deg": g[:, 3], "alt_m": g[:, 4], "course_deg": g[:, 5],
               "accuracy_m": g[:, 6], "speed_mps": g[:, 7]}
    metadata = {"notes": notes, "sensor_clock_offset_s": offset, "orientation_reference": "magnetic",
                "time_zone": "app clock (seconds since logging started)"}
    metadata.update(_device(header))
    rec = build_recording(raw, gps=gps, source=str(path), format=NAME, metadata=metadata)
    off = rec.metadata["clock_offset_s"]
    rec.metadata["truth_base_offset_s"] = first_app - off
    if "POSI" in tables:
        p = tables["POSI"]
        p = p[np.isfinite(p[:, 0])]
        rec.reference["landmarks"] = pd.DataFrame({
            "t_s": p[:, 0] - off,
            "lat_deg": p[:, 2],
            "lon_deg": p[:, 3],
            "floor": p[:, 4],
            "building": p[:, 5],
            "counter": p[:, 1],
        })
    return rec


def _offset(tables, kinds) -> float:
    return sensor_clock_offset([tables[k][:, 0] for k in kinds], [tables[k][:, 1] for k in kinds])


def _sample_times(a: np.ndarray, offset: float, kind: str, notes: list) -> np.ndarray:
    app, sensor = a[:, 0], a[:, 1]
    d = app - sensor
    ok = np.isfinite(d)
    if ok.sum() >= 2:
        q1, q3 = np.percentile(d[ok], [25, 75])
        s = sensor[ok]
        if q3 - q1 <= _MAX_OFFSET_IQR_S and np.all(np.diff(s) > 0):
            return sensor + offset
    notes.append(f"{kind}: SensorTimestamp not usable as a clock, AppTimestamp used")
    return app


def _device(header: list[str]) -> dict:
    info = {}
    for ln in header:
        m = re.match(r"%\s*(Manufacturer|Model|Android version Release|API Android version):\s*(.*)", ln)
        if m:
            info[m.group(1)] = m.group(2).strip()
    out = {"platform": "android"}
    if info.get("Model"):
        out["device"] = " ".join(x for x in (info.get("Manufacturer", ""), info["Model"]) if x)
    if info.get("Android version Release"):
        out["os_version"] = "Android " + info["Android version Release"]
    return out
