"""Sensor Logger (Kelvin Choi's iOS/Android app): CSV export folder (or its zip) and JSON export.

The JSON export is an array of row objects ``{"sensor": ..., "time": ..., ...}`` with values as
strings; a single CSV with a leading ``sensor`` column holding the same rows is read the same way.

One CSV per sensor plus ``Metadata.csv``.  Schema v3 headers are ``time,seconds_elapsed,z,y,x``
(``time`` = UTC epoch ns); v2 has no ``seconds_elapsed``.  Columns are read by name.

Translation (with "Standardise Units & Frames" off, the app's default):

* ``Accelerometer.csv`` EXCLUDES gravity -> ``linear_acceleration``.  The gravity-inclusive
  ``accelerometer`` is ``TotalAcceleration.csv`` when present, else ``Accelerometer + Gravity``
  (gravity interpolated onto the accelerometer times when they differ).  Without either, there is no
  ``accelerometer`` stream and ``metadata["notes"]`` says why.
* iOS acceleration and gravity have the opposite sign to Android (CoreMotion: gravity points down, a
  phone face up reads z = -1 g): they are negated.  Readings whose gravity magnitude is ~1 are in g
  and are scaled by 9.80665.  Gyroscope (rad/s) and magnetometer (uT) are the same on both.
* ``Orientation.csv`` quaternion ``(qw, qx, qy, qz)`` maps device to world: ENU on Android (azimuth
  clockwise from magnetic north), north-west-up on iOS (reference frame x = true north; the app's
  iOS ``yaw`` is counter-clockwise, ``azimuth = -yaw - pi/2``).  The stream is (azimuth, pitch,
  roll) as Android's getOrientation.
* ``Barometer.csv`` pressure hPa -> Pa; ``Location.csv`` -> GPS (negative speed/bearing = unknown);
  ``Pedometer.csv`` cumulative steps -> ``reference["pedometer"]`` (``t_s``, ``steps``).

The platform comes from ``Metadata.csv``; without it, from the sign of gravity against the
orientation quaternion's vertical; without those, Android is assumed (and noted).  An iOS export
whose gravity already has Android's sign by that test was recorded with "Standardise Units &
Frames" on, and its acceleration is not negated (noted); without an orientation table, the
``standardisation`` column of ``Metadata.csv`` (app >= 1.29) says whether it was on, and without
that the app's default (off) is assumed and noted.  (Whether the setting also changes the iOS
orientation quaternion's frame is not known here: no such export has been seen.)  A sensor CSV holding only its header
(the app writes one for every enabled sensor, e.g. Location indoors) is skipped with a note.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from ..angles import wrap_pi_modulo
from ..arrays import interp_columns
from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import (G0, first_lines, head_text, load_json, median_norm, near_median, numeric_columns,
                      orientation_from_quaternion, quaternion_to_matrix, read_csv)

NAME = "sensorlogger"

_SENSORS = (
    "accelerometer",
    "gravity",
    "totalacceleration",
    "gyroscope",
    "gyroscopeuncalibrated",
    "magnetometer",
    "magnetometeruncalibrated",
    "orientation",
    "barometer",
    "location",
    "pedometer",
)
_MOTION = ("accelerometer", "gravity", "totalacceleration", "gyroscope", "gyroscopeuncalibrated",
           "magnetometer", "magnetometeruncalibrated", "orientation", "barometer")
_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
#: GPS clocks further than this from the motion clock are considered a different clock.
_GPS_CLOCK_MISMATCH_S = 600.0


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a Sensor Logger export folder or JSON export (cheap: reads at
    most a few kB).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if path.is_file():
        if path.suffix.lower() == ".csv":
            lines = first_lines(path, 1)
            cols = [c.strip().strip('"') for c in lines[0].split(",")] if lines else []
            return bool(cols) and cols[0] == "sensor" and "time" in cols
        if path.suffix.lower() != ".json":
            return False
        head = head_text(path, 2048).lstrip()
        return head.startswith("[") and '"sensor"' in head
    if not path.is_dir():
        return False
    files = {p.stem.lower(): p for p in path.glob("*.csv")}
    meta = files.get("metadata")
    if meta is not None:
        lines = first_lines(meta, 1)
        if lines and ("device name" in lines[0] or "platform" in lines[0]):
            return True
    for name in ("accelerometer", "gravity", "totalacceleration", "gyroscope"):
        p = files.get(name)
        if p is not None and p.stat().st_size:
            lines = first_lines(p, 1)
            cols = [c.strip() for c in lines[0].split(",")] if lines else []
            if cols and cols[0] == "time" and {"x", "y", "z"} <= set(cols):
                return True
    return False


def read(path: Path) -> Recording:
    """Read a Sensor Logger export folder or JSON export.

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
    notes: list[str] = []
    if path.is_file():
        tables, meta = _load_json(path) if path.suffix.lower() == ".json" else _load_combined_csv(path)
    else:
        tables, meta = _load_folder(path, notes)
    motion = {k: v for k, v in tables.items() if k in _MOTION and len(v)}
    if not motion:
        found = ", ".join(sorted(tables)) or "no sensor tables"
        raise RecordingError(path, f"Sensor Logger export without motion sensor samples (found {found})")

    times = {k: _time_ns(df, path, k) for k, df in tables.items()}
    ref_ns = min(int(times[k][near_median(times[k], 1e9)].min()) for k in motion)
    rel = {k: (t - ref_ns).astype(float) / 1e9 for k, t in times.items()}

    platform = str(meta.get("platform", "")).strip().lower()
    # gravity's sign against the orientation quaternion ("" without them); Android's needs no test
    measured = "" if platform == "android" else _infer_platform(tables, path)
    if platform not in ("ios", "android"):
        platform = measured
        if platform:
            notes.append(f"platform not stated; inferred {platform} from gravity against the orientation quaternion")
        else:
            platform = "android"
            notes.append("platform not stated and not inferable; Android sign conventions assumed")
    sign = -1.0 if platform == "ios" else 1.0
    if platform == "ios":
        # "Standardise Units & Frames" (app >= 1.29, off by default) already gives iOS gravity and
        # acceleration Android's sign.  Gravity against the orientation quaternion's vertical shows
        # it; without an orientation table, the Metadata.csv column the app writes says it.
        stated = str(meta.get("standardisation", "")).strip().lower()
        if measured == "android":
            sign = 1.0
            notes.append("iOS export whose gravity already has Android's sign (\"Standardise Units & Frames\" on): "
                         "acceleration not negated")
        elif not measured and stated == "true":
            sign = 1.0
            notes.append("iOS export recorded with \"Standardise Units & Frames\" on (Metadata.csv standardisation=true): "
                         "acceleration not negated")
        elif not measured:
            notes.append("iOS acceleration negated to Android's sign, as the app writes it with \"Standardise Units & "
                         "Frames\" off" + (" (Metadata.csv standardisation=false)" if stated == "false" else
                                            "; neither Metadata.csv nor an orientation table says which it was"))

    def xyz(name):
        return numeric_columns(tables[name], ["x", "y", "z"], path, f"{name} table")

    raw: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    acc_scale = 1.0
    for probe in ("gravity", "totalacceleration"):
        if probe in motion and 0.5 < median_norm(xyz(probe)) < 2.0:
            acc_scale = G0
            notes.append(f"{probe} magnitude ~1: acceleration read in g and converted to m/s^2")
            break
    if "gravity" in motion:
        raw["gravity"] = (rel["gravity"], sign * acc_scale * xyz("gravity"))
    if "accelerometer" in motion:
        raw["linear_acceleration"] = (rel["accelerometer"], sign * acc_scale * xyz("accelerometer"))
    if "totalacceleration" in motion:
        raw["accelerometer"] = (rel["totalacceleration"], sign * acc_scale * xyz("totalacceleration"))
    elif "linear_acceleration" in raw and "gravity" in raw:
        raw["accelerometer"] = _add_gravity(raw["linear_acceleration"], raw["gravity"])
    elif "linear_acceleration" in raw:
        notes.append(
            "no gravity-inclusive acceleration: Accelerometer.csv excludes gravity and the export has "
            "neither Gravity.csv nor TotalAcceleration.csv to rebuild it"
        )
    for name in ("gyroscope", "gyroscopeuncalibrated"):
        if name in motion:
            raw["gyroscope"] = (rel[name], xyz(name))
            break
    for name in ("magnetometer", "magnetometeruncalibrated"):
        if name in motion:
            raw["magnetometer"] = (rel[name], xyz(name))
            break
    orientation_reference = None
    if "orientation" in motion:
        raw["orientation"], orientation_reference = _orientation(tables["orientation"], rel["orientation"], platform, path)
    if "barometer" in motion:
        raw["pressure"] = (rel["barometer"], 100.0 * numeric_columns(tables["barometer"], ["pressure"], path, "barometer table"))

    clock_origin = _EPOCH + _dt.timedelta(microseconds=ref_ns // 1000)
    gps = None
    if "location" in tables and len(tables["location"]):
        gps = _gps(tables["location"], rel["location"], path)
        t_motion = np.concatenate([t for t, _ in raw.values()])
        lo, hi = float(np.nanmin(t_motion)), float(np.nanmax(t_motion))
        g0, g1 = float(np.nanmin(gps["t"])), float(np.nanmax(gps["t"]))
        if g0 > hi + _GPS_CLOCK_MISMATCH_S or g1 < lo - _GPS_CLOCK_MISMATCH_S:
            notes.append(
                f"Location.csv timestamps are {g0 - lo:.0f} s away from the motion sensors' clock "
                "(seen in iOS schema-v2 exports); GPS times were shifted so the first fix coincides "
                "with the first motion sample: GPS-to-motion alignment is approximate"
            )
            gps["t"] = gps["t"] - g0 + lo
            clock_origin = _EPOCH + _dt.timedelta(microseconds=(int(times["location"].min()) // 1000)) - _dt.timedelta(seconds=lo)

    reference = {}
    if "pedometer" in tables and len(tables["pedometer"]):
        reference["pedometer"] = (rel["pedometer"], numeric_columns(tables["pedometer"], ["steps"], path, "pedometer table")[:, 0])

    metadata = {
        "platform": platform,
        "schema_version": str(meta.get("version", "")),
        "device": str(meta.get("device name", "")),
        "app_version": str(meta.get("appVersion", "")),
        "time_zone": str(meta.get("recording timezone", "")) or "UTC (epoch timestamps)",
        "notes": notes,
    }
    if orientation_reference:
        metadata["orientation_reference"] = orientation_reference
    rec = build_recording(
        raw,
        gps=gps,
        source=str(path),
        format=NAME,
        clock_origin=clock_origin,
        metadata=metadata,
    )
    _attach_reference(rec, reference)
    return rec


def _attach_reference(rec: Recording, reference: dict) -> None:
    import pandas as pd

    off = rec.metadata["clock_offset_s"]
    for key, (t, steps) in reference.items():
        rec.reference[key] = pd.DataFrame({"t_s": t - off, "steps": steps})


def _load_folder(path: Path, notes: list[str]):
    files = {p.stem.lower(): p for p in path.glob("*.csv")}
    meta = {}
    if "metadata" in files and files["metadata"].stat().st_size:
        df = read_csv(files["metadata"], "Metadata.csv", dtype=str, keep_default_na=False)
        if len(df):
            meta = {str(k).strip(): str(v).strip() for k, v in df.iloc[0].items()}
    tables = {}
    for name in _SENSORS:
        p = files.get(name)
        if p is None:
            continue
        if p.stat().st_size == 0:
            notes.append(f"{p.name} is empty")
            continue
        df = read_csv(p, p.name)
        df.columns = [str(c).strip().lstrip("\ufeff") for c in df.columns]
        if "time" not in df.columns:
            raise RecordingError(p, "no 'time' column in a Sensor Logger sensor file")
        if not len(df):
            # The app writes the header of every enabled sensor, samples or not (GPS indoors).
            notes.append(f"{p.name} has a header but no samples")
            continue
        tables[name] = df
    return tables, meta


def _load_json(path: Path):
    import pandas as pd

    items = load_json(path, "Sensor Logger JSON export")
    if not isinstance(items, list) or not items or not all(isinstance(i, dict) for i in items):
        raise RecordingError(path, "Sensor Logger JSON export must be a non-empty array of objects")
    df = pd.DataFrame(items)
    if "sensor" not in df.columns:
        raise RecordingError(path, "Sensor Logger JSON export: objects have no 'sensor' key")
    return _split_by_sensor(df, path, "JSON export")


def _load_combined_csv(path: Path):
    """One CSV holding the rows of the JSON export: a ``sensor`` column, then the union of columns."""
    df = read_csv(path, path.name, dtype=str, keep_default_na=False)
    df.columns = [str(c).strip() for c in df.columns]
    df = df.replace("", None)
    return _split_by_sensor(df, path, "CSV export")


def _split_by_sensor(df, path: Path, what: str):
    key = df["sensor"].astype(str).str.replace(" ", "", regex=False).str.lower()
    meta = {}
    tables = {}
    for name, part in df.groupby(key, sort=False):
        part = part.dropna(axis=1, how="all").drop(columns=["sensor"])
        if name == "metadata":
            meta = {str(k): str(v) for k, v in part.iloc[0].items()}
        elif name in _SENSORS:
            if "time" not in part.columns:
                raise RecordingError(path, f"Sensor Logger {what}: {name} rows have no 'time'")
            tables[name] = part.reset_index(drop=True)
    return tables, meta


def _time_ns(df, path: Path, name: str) -> np.ndarray:
    import pandas as pd

    col = df["time"]
    try:
        t = col.astype("int64").to_numpy()
    except (ValueError, TypeError):
        t = pd.to_numeric(col, errors="coerce").to_numpy(float)
        if not np.all(np.abs(t) < 9e18):  # nan, inf, or beyond int64 nanoseconds
            raise RecordingError(path, f"{name}: 'time' column holds non-numeric or impossible values") from None
        t = t.astype(np.int64)
    if len(t) == 0:
        raise RecordingError(path, f"{name}: no samples")
    return t


def _add_gravity(lin, grav):
    t, a = lin
    tg, g = grav
    if len(tg) == len(t) and np.array_equal(tg, t):
        return t, a + g
    order = np.argsort(tg, kind="stable")
    tg, g = tg[order], g[order]
    gi = interp_columns(t, tg, g, left=np.nan, right=np.nan)
    return t, a + gi


def _orientation(df, t, platform: str, path: Path):
    frame = "NWU" if platform == "ios" else "ENU"
    reference = "true" if platform == "ios" else "magnetic"
    if {"qw", "qx", "qy", "qz"} <= set(df.columns):
        q = numeric_columns(df, ["qw", "qx", "qy", "qz"], path, "orientation table")
        return (t, orientation_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3], frame=frame)), reference
    v = numeric_columns(df, ["yaw", "pitch", "roll"], path, "orientation table")
    az = wrap_pi_modulo(-v[:, 0] - np.pi / 2) if platform == "ios" else v[:, 0]
    return (t, np.column_stack([az, v[:, 1], v[:, 2]])), reference


def _infer_platform(tables, path: Path) -> str:
    if "gravity" not in tables or "orientation" not in tables:
        return ""
    o, g = tables["orientation"], tables["gravity"]
    if not {"qw", "qx", "qy", "qz"} <= set(o.columns):
        return ""
    n = min(len(o), len(g), 500)
    q = numeric_columns(o.iloc[:n], ["qw", "qx", "qy", "qz"], path, "orientation table")
    gv = numeric_columns(g.iloc[:n], ["x", "y", "z"], path, "gravity table")
    s = gravity_sign(q, gv)
    return "android" if s > 0 else "ios" if s < 0 else ""


def gravity_sign(q_wxyz, gravity) -> float:
    """+1 when Sensor Logger's gravity rows have Android's sign against its orientation quaternions'
    vertical (gravity as a specific force, up), -1 when they have CoreMotion's (iOS with
    "Standardise Units & Frames" off), 0 when the median cannot tell.

    Parameters
    ----------
    q_wxyz : array_like, shape (n, 4)
        Device-to-world quaternions ``(w, x, y, z)``, world z up.
    gravity : array_like, shape (n, 3)
        Gravity at the same times, device axes, m/s^2.
    """
    q = np.asarray(q_wxyz, dtype=float).reshape(-1, 4)
    r = quaternion_to_matrix(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    s = np.nanmedian(np.einsum("nj,nj->n", r[:, 2, :], np.asarray(gravity, dtype=float).reshape(-1, 3)))
    return 1.0 if s > 0 else -1.0 if s < 0 else 0.0


def _gps(df, t, path: Path) -> dict:
    cols = set(df.columns)

    def col(name):
        return numeric_columns(df, [name], path, "location table")[:, 0] if name in cols else None

    if "latitude" not in cols or "longitude" not in cols:
        raise RecordingError(path, "Location table has no latitude/longitude columns")
    speed, bearing = col("speed"), col("bearing")
    if speed is not None:
        speed = np.where(speed < 0, np.nan, speed)
    if bearing is not None:
        bearing = np.where(bearing < 0, np.nan, bearing)
    gps = {
        "t": t,
        "lat_deg": col("latitude"),
        "lon_deg": col("longitude"),
        "alt_m": col("altitude"),
        "speed_mps": speed,
        "course_deg": bearing,
        "accuracy_m": col("horizontalAccuracy"),
    }
    return {k: v for k, v in gps.items() if v is not None}
