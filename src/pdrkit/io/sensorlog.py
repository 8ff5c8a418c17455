"""SensorLog (Bernd Thomas's iOS and watchOS app): one wide CSV, or its JSON export.

The CSV has a header row and one row per logging tick.  Column names carry their unit in
parentheses (``accelerometerAccelerationX(G)``, ``motionHeading(°)``, ``locationLatitude(WGS84)``);
columns are read by the name without the unit, so re-saved headers whose unit was mangled
(``motionMagneticFieldX(T)`` for ``(µT)``) or dropped still read.  Every sensor has its own columns
and its own timestamp column, any subset may be present (an Apple Watch log may hold only the
accelerometer), and between a sensor's updates its cells repeat the last values: each sensor is
kept at the rows where its own timestamp changes.  The JSON export is an array of objects with the
same names without units and string values, a sensor's keys present only in the ticks it updated.
A folder (an unzipped ``SensorLogFiles_<device>_<date>.zip``, one log per session or device) is
read as its largest log; the others are named in ``metadata["notes"]``.

Separators: comma (the app's default); semicolon, tab and pipe are recognised from the header (a
semicolon variant is seen in a published Apple Watch dataset), with a decimal comma when the cells
use one.  A row with more or fewer fields than the header is dropped (its values would land in the
wrong columns: the ``null`` pedometer cells of some app versions drop a field) and counted in the
sanity notes; so is a cut last line.

Translation (iOS CoreMotion to pdrkit):

* ``accelerometerAcceleration*(G)``: specific force in g with the opposite sign to Android (a phone
  face up reads z = -1 g) -> ``accelerometer`` = -9.80665 x value, m/s^2.
* ``motionGravity*`` and ``motionUserAcceleration*`` (g, same sign; raw = gravity + user
  acceleration) -> ``gravity`` and ``linear_acceleration``, negated and scaled the same way.
  Without the raw accelerometer, ``accelerometer`` is their sum (noted).
* Rotation rate (rad/s, right-handed about the device axes, which are Android's): the
  bias-compensated ``motionRotationRate*`` -> ``gyroscope``; without it the raw ``gyroRotation*``.
* Magnetic field (uT): the calibrated ``motionMagneticField*`` where its
  ``motionMagneticFieldCalibrationAccuracy`` is not -1 and it is not all zero (CoreMotion writes
  zeros and -1 in ``XArbitraryZVertical``, which uses no magnetometer; published
  ``XArbitraryCorrectedZVertical`` samples carry a calibrated field with accuracy 2) ->
  ``magnetometer``; else the raw
  ``magnetometer*`` (hard iron included; pdrkit calibrates it).  Values below 0.01 in magnitude
  are taken as tesla.
* ``motionQuaternion{W,X,Y,Z}`` is CMAttitude's device-to-reference rotation; in the
  ``XMagneticNorthZVertical`` and ``XTrueNorthZVertical`` frames the reference is north-west-up,
  so the ``orientation`` stream is Android's (azimuth clockwise from north, pitch, roll) of it, and
  ``metadata["orientation_reference"]`` is ``"magnetic"`` or ``"true"`` from
  ``motionAttitudeReferenceFrame``.  In the ``XArbitrary...`` frames the attitude has no north:
  no ``orientation`` stream (noted).  Without the quaternion, ``motionYaw`` (counter-clockwise
  from the frame's x = north) gives azimuth = -yaw - pi/2, pitch = -``motionPitch`` and roll =
  ``motionRoll`` (CoreMotion's Z-X-Y Euler angles against Android's; derived, not checked on a
  file).  ``motionHeading`` is not used for the azimuth; without the frame column, valid
  (non-negative) headings say the frame had a north, assumed magnetic (noted).
* ``altimeterPressure(kPa)`` -> ``pressure`` in Pa (a median near 1000 is read as hPa); zero
  readings (before the first update) are dropped.
* Location -> GPS fixes: a negative ``locationHorizontalAccuracy`` marks an invalid fix (dropped);
  negative speed, course or vertical accuracy mark those values unknown (nan altitude for the
  latter).
* ``pedometerNumberofSteps(N)`` (CMPedometer's steps since logging started) at each
  ``pedometerEndDate`` -> ``reference["pedometer"]`` (``t_s``, cumulative ``steps``), as Sensor
  Logger's Pedometer is kept.

Time base: every ``*Timestamp_sinceReboot`` column is one clock (seconds since the phone booted),
used as is.  ``loggingTime`` (the local wall-clock time of the row, with its UTC offset, ms
resolution, e.g. ``2024-08-22 14:12:07.869 +0200`` or ``2024-08-22T14:12:07.869+02:00``) is
written after the samples of the row were captured, so the offset from the boot clock to UTC is
the 1st percentile of ``loggingTime - sensor timestamp`` over the rows where a sensor updated
(:func:`~pdrkit.io._common.sensor_clock_offset`).  It puts the since-1970 clocks
(``locationTimestamp_since1970``, the pedometer's dates) on the boot clock and gives
``start_time`` (in the logging time's UTC offset, which ``metadata["time_zone"]`` names; the
declination uses that date).  Without ``loggingTime`` there is no wall clock: GPS fixes and
pedometer counts are not kept (noted).  The offset is one for the whole log: the boot clock
(``mach_absolute_time``) stops while the device sleeps, so a log spanning a sleep would place the
fixes after it wrongly (not seen in the logs studied; not detected).

Sources relied on (formats, not code): the app's published example logs as described by its
site; the header lists and values in users' loaders and notebooks (Apple Watch and iPhone logs
with ``T``-separated ISO logging times and ``+0200``-style offsets, altimeter zeros before the
first update, semicolon-separated watch files in a published children's-movement dataset); an R
reader (actiread) that repairs rows shifted by ``null`` pedometer cells; the DiSPEL library's
SensorLog JSON example (keys without units, ``XArbitraryZVertical`` with zero calibrated field
and accuracy -1, ``locationFloor`` -9999, ``locationCourse`` -1); and Apple's CoreMotion
documentation of the reference frames and calibration accuracy.
"""

from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path

import numpy as np

from ..angles import wrap_pi_modulo
from ..errors import RecordingError
from ..recording import Recording, build_recording
from ..sanity import rows_dropped
from ._common import (G0, epoch_plus, head_text, load_json, median_norm, orientation_from_quaternion,
                      read_csv, read_text, sensor_clock_offset, unit_from_header, vertical_cosines)

NAME = "sensorlog"

_SEPARATORS = (",", ";", "\t", "|")
_MARK = re.compile(r"Timestamp_sinceReboot|loggingTime|Timestamp_since1970")
_XYZ = ("X", "Y", "Z")
_TEXT = ("loggingTime", "motionAttitudeReferenceFrame", "pedometerEndDate")
_NUMERIC = (
    ["accelerometerTimestamp_sinceReboot", "gyroTimestamp_sinceReboot", "magnetometerTimestamp_sinceReboot",
     "motionTimestamp_sinceReboot", "altimeterTimestamp_sinceReboot", "locationTimestamp_since1970",
     "motionMagneticFieldCalibrationAccuracy", "motionYaw", "motionPitch", "motionRoll", "motionHeading",
     "altimeterPressure", "pedometerNumberofSteps", "locationLatitude", "locationLongitude", "locationAltitude",
     "locationSpeed", "locationCourse", "locationHorizontalAccuracy", "locationVerticalAccuracy"]
    + [f"{p}{a}" for p in ("accelerometerAcceleration", "gyroRotation", "magnetometer", "motionRotationRate",
                           "motionUserAcceleration", "motionGravity", "motionMagneticField") for a in _XYZ]
    + [f"motionQuaternion{a}" for a in "WXYZ"]
)
#: Boot-clock sensors: (timestamp stem, value stems).
_BOOT = {
    "accelerometer": "accelerometerTimestamp_sinceReboot",
    "gyro": "gyroTimestamp_sinceReboot",
    "magnetometer": "magnetometerTimestamp_sinceReboot",
    "motion": "motionTimestamp_sinceReboot",
    "altimeter": "altimeterTimestamp_sinceReboot",
}


def sniff(path: Path) -> bool:
    """True when ``path`` is a SensorLog CSV (a header naming its timestamp columns) or JSON export,
    or a folder holding one (cheap: reads at most a few kB per file).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if path.is_dir():
        return any(_is_sensorlog(p) for p in sorted(path.iterdir()))
    return _is_sensorlog(path)


def _is_sensorlog(path: Path) -> bool:
    if not path.is_file():
        return False
    suffix = path.suffix.lower()
    if suffix == ".json":
        head = head_text(path, 4096).lstrip()
        return head[:1] in ("[", "{") and bool(re.search(r'"(\w*Timestamp_sinceReboot|loggingTime)"', head))
    if suffix not in (".csv", ".txt", ".tsv"):
        return False
    text = head_text(path, 8192)
    header = text.splitlines()[0] if text.strip() else ""
    return bool(_MARK.search(header)) and any(s in header for s in _SEPARATORS)


def read(path: Path) -> Recording:
    """Read a SensorLog CSV or JSON export, or the largest of a folder's (an unzipped
    ``SensorLogFiles_...zip`` holds one log per session or device; the others are named in
    ``metadata["notes"]``).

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
    if not path.is_dir():
        return _read_file(path)
    files = sorted(p for p in path.iterdir() if _is_sensorlog(p))
    if not files:
        raise RecordingError(path, "no SensorLog files in the folder")
    best = max(files, key=lambda p: p.stat().st_size)
    rec = _read_file(best)
    others = [p.name for p in files if p != best]
    if others:
        rec.metadata["notes"].append(f"folder holds {len(files)} SensorLog logs; read the largest, {best.name}; "
                                     f"not read: {', '.join(others)}")
    rec.source = str(path)
    return rec


def _read_file(path: Path) -> Recording:
    """One SensorLog CSV or JSON file (see :func:`read`)."""
    notes: list[str] = []
    table, sanity = _load_json(path) if path.suffix.lower() == ".json" else _load_csv(path)
    log_epoch = _epoch_seconds(table.text("loggingTime"))
    fresh = {name: _fresh(table.num(stem), _values(table, name)) for name, stem in _BOOT.items()}
    fresh = {name: rows for name, rows in fresh.items() if rows.any()}
    if not fresh:
        found = ", ".join(sorted(table.stems)) or "nothing"
        raise RecordingError(path, f"SensorLog file without motion sensor samples (columns: {found[:120]})")
    boot = {name: table.num(_BOOT[name])[rows] for name, rows in fresh.items()}
    offset = None
    if log_epoch is not None and np.isfinite(log_epoch).any():
        offset = sensor_clock_offset([log_epoch[rows] for rows in fresh.values()], list(boot.values()))
    elif log_epoch is not None:
        notes.append("loggingTime unreadable in every row: no wall clock; GPS fixes and pedometer counts not kept")
    else:
        notes.append("no loggingTime column: no wall clock; GPS fixes and pedometer counts not kept")

    raw = _motion_streams(table, fresh, boot, notes)
    reference_frame = None
    if "motion" in fresh:
        ori, reference_frame = _orientation(table, fresh["motion"], boot["motion"], notes)
        if ori is not None:
            raw["orientation"] = ori
    if "altimeter" in fresh:
        p = table.num("altimeterPressure")
        if p is not None:
            t, p = boot["altimeter"], p[fresh["altimeter"]]
            keep = p > 0
            if keep.any():
                med = float(np.median(p[keep]))
                raw["pressure"] = (t[keep], p[keep] * (1000.0 if med < 200 else 100.0 if med < 2000 else 1.0))
    if not raw:
        raise RecordingError(path, "SensorLog file whose sensor columns hold no values")

    gps, steps = None, None
    if offset is not None:
        gps = _gps(table, offset, notes)
        steps = _pedometer(table, log_epoch, offset)
    sanity += tuple(rows_dropped("file", n, f"unreadable {stem} cells") for stem, n in table.bad_cells.items())
    metadata = {"platform": "ios", "notes": notes, "sanity": sanity, "time_zone": _time_zone(table.text("loggingTime"))}
    if reference_frame:
        metadata["orientation_reference"] = reference_frame
    origin = epoch_plus(offset) if offset is not None else None  # None for a clock beyond a date
    if origin is not None:
        origin = origin.astimezone(_tzinfo(metadata["time_zone"]))
    rec = build_recording(raw, gps=gps, source=str(path), format=NAME, clock_origin=origin, metadata=metadata)
    if steps is not None:
        import pandas as pd

        rec.reference["pedometer"] = pd.DataFrame({"t_s": steps[0] - rec.metadata["clock_offset_s"], "steps": steps[1]})
    return rec


class _Table:
    """Columns of a SensorLog table by the name without its unit (``stems``: stem -> column)."""

    def __init__(self, df, path: Path):
        self.df, self.path = df, path
        self.stems: dict[str, str] = {}
        for col in df.columns:
            stem = re.sub(r"\([^()]*\)\s*$", "", str(col)).strip()
            self.stems.setdefault(stem, col)
        # Capitalisation differs between exports (the JSON's ``pedometerNumberOfSteps`` against the
        # CSV's ``pedometerNumberofSteps(N)``): a stem not found as written is looked up without case.
        folded: dict[str, str] = {}
        for stem, col in list(self.stems.items()):
            folded.setdefault(stem.lower(), col)
        for stem in set(_NUMERIC) | set(_TEXT):
            if stem not in self.stems and stem.lower() in folded:
                self.stems[stem] = folded[stem.lower()]
        self.bad_cells: dict[str, int] = {}
        self._cache: dict[tuple, np.ndarray | None] = {}

    def unit(self, stem: str) -> str:
        return unit_from_header(str(self.stems.get(stem, "")))

    def num(self, stem: str) -> np.ndarray | None:
        """Column ``stem`` as floats (nan for empty or unreadable cells), or None when absent."""
        if ("num", stem) not in self._cache:
            self._cache[("num", stem)] = self._num(stem)
        return self._cache[("num", stem)]

    def _num(self, stem: str) -> np.ndarray | None:
        import pandas as pd

        col = self.stems.get(stem)
        if col is None:
            return None
        s = self.df[col]
        if s.dtype.kind in "fiu":
            return s.to_numpy(float)
        v = pd.to_numeric(s, errors="coerce").to_numpy(float)
        text = s.astype(str).str.strip()
        bad = int((np.isnan(v) & ~text.isin(["", "nan", "None", "null", "NaN"]).to_numpy()).sum())
        if bad:
            self.bad_cells[stem] = bad
        return v

    def nums(self, stems) -> np.ndarray | None:
        cols = [self.num(s) for s in stems]
        return None if any(c is None for c in cols) else np.column_stack(cols)

    def text(self, stem: str) -> np.ndarray | None:
        """Column ``stem`` as stripped strings ("" for empty cells), or None when absent."""
        col = self.stems.get(stem)
        if col is None:
            return None
        if ("text", stem) not in self._cache:
            self._cache[("text", stem)] = self.df[col].fillna("").astype(str).str.strip().to_numpy()
        return self._cache[("text", stem)]


def _load_csv(path: Path):
    """The CSV's table and the sanity actions of the rows dropped for a wrong number of fields."""
    text = read_text(path).lstrip("\ufeff")
    eol = "\n" if "\n" in text else "\r"  # line ends as pandas reads them
    header = text[: text.find(eol)] if eol in text else text
    header = header.rstrip("\r")
    n_lines = text.count(eol) + (0 if text.endswith(eol) else 1)
    # No final newline: a cut last line when it lacks fields (whether SensorLog always ends its files
    # with a newline is not documented, so a whole last row without one is kept).
    unended = n_lines > 2 and not text.endswith(("\n", "\r"))
    sep = max(_SEPARATORS, key=header.count)
    names = [c.strip().strip('"') for c in header.split(sep)]
    if len(names) < 2:
        raise RecordingError(path, "SensorLog header without separated column names")
    width = len(names) - 1
    bad = []
    if '"' not in text and text.count(sep) != width * n_lines:  # some line has another number of fields
        lines = text.split(eol)
        bad = [i for i, ln in enumerate(lines[1:n_lines], 1) if ln.strip() and ln.count(sep) != width]
    if unended and text[text.rfind(eol) + 1:].count(sep) < width and (not bad or bad[-1] != n_lines - 1):
        bad.append(n_lines - 1)  # a quoted file skips the field count above
    cut = unended and bool(bad) and bad[-1] == n_lines - 1
    if n_lines - 1 - len(bad) <= 0:
        raise RecordingError(path, "SensorLog file with a header but no data rows")
    decimal = "."
    if sep != ",":
        sample = "\n".join(text[:20000].split(eol)[1:20])
        if re.search(rf"(^|[{re.escape(sep)}])-?\d+,\d+([{re.escape(sep)}]|$)", sample, re.M):
            decimal = ","
    wanted = {w.lower() for w in set(_NUMERIC) | set(_TEXT)}  # any capitalisation (see _Table)
    usecols = [c for c in names if re.sub(r"\([^()]*\)\s*$", "", c).strip().lower() in wanted]
    if not usecols:
        raise RecordingError(path, "SensorLog header names none of the sensor columns pdrkit reads")
    df = read_csv(path, "the SensorLog file", sep=sep, decimal=decimal, usecols=usecols, skiprows=set(bad),
                  dtype={c: str for c in usecols if re.sub(r"\([^()]*\)\s*$", "", c).strip().lower()
                         in {t.lower() for t in _TEXT}},
                  encoding="utf-8", encoding_errors="replace", skipinitialspace=True)
    df.columns = [str(c).strip().lstrip("\ufeff") for c in df.columns]
    sanity = ()
    if bad:
        short = len(bad) - (1 if cut else 0)
        if cut:
            sanity += (rows_dropped("file", 1, "the cut last line"),)
        if short:
            sanity += (rows_dropped("file", short, f"lines without the header's {len(names)} fields"),)
    return _Table(df, path), sanity


def _load_json(path: Path):
    import pandas as pd

    items = load_json(path, "SensorLog JSON export")
    if isinstance(items, dict):
        items = [items]
    if not isinstance(items, list) or not items or not all(isinstance(i, dict) for i in items):
        raise RecordingError(path, "SensorLog JSON export must be a non-empty array of objects")
    return _Table(pd.DataFrame(items), path), ()


def _fresh(t: np.ndarray | None, v: np.ndarray | None = None) -> np.ndarray:
    """Rows holding a new sample of a sensor whose timestamps are ``t`` and values ``v`` (n, k).

    SensorLog repeats a sensor's cells until its next update, so a row is new when its timestamp
    or a value differs from the last row that held the sensor (nan equal to nan).  Rows where the
    time and every value are empty (before the first update; the JSON's absent keys) or the
    time is 0 with zero or empty values (an altimeter not yet delivering) hold none.  Other rows,
    damaged times included, are kept for the sanity layer to judge and report.
    """
    if t is None:
        return np.zeros(0, bool)
    v = np.empty((t.size, 0)) if v is None else v
    x = np.column_stack([t, v])
    empty_v = ~np.isfinite(v) | (v == 0)
    present = ~(~np.isfinite(x)).all(axis=1) & ~((t == 0) & empty_v.all(axis=1))
    last = np.maximum.accumulate(np.where(present, np.arange(t.size), -1))
    before = np.r_[-1, last[:-1]]
    prev = x[np.maximum(before, 0)]
    same = (prev == x) | (np.isnan(prev) & np.isnan(x))
    return present & ((before < 0) | ~same.all(axis=1))


def _epoch_seconds(text: np.ndarray | None) -> np.ndarray | None:
    """ISO local times with a UTC offset (``2024-08-22 14:12:07.869 +0200`` or the ``T``/``+02:00``
    form) as seconds since 1970 UTC; nan where unreadable (a time without an offset is read as UTC)."""
    import pandas as pd

    if text is None:
        return None
    s = pd.Series(text).astype(str).str.replace(r"(:\d{2}),(\d)", r"\1.\2", regex=True)  # decimal-comma seconds
    best = None
    for fmt in ("ISO8601", "%Y-%m-%d %H:%M:%S.%f %z", "%Y-%m-%d %H:%M:%S %z"):
        t = pd.to_datetime(s, utc=True, errors="coerce", format=fmt)
        if best is None or t.isna().sum() < best.isna().sum():
            best = t
        if not best.isna().any():
            break
    return (best - pd.Timestamp("1970-01-01", tz="UTC")).dt.total_seconds().to_numpy(float)


def _time_zone(text: np.ndarray | None) -> str:
    """``metadata["time_zone"]``: the UTC offset of the first logging time."""
    first = next((x for x in text if x), "") if text is not None else ""
    m = re.search(r"([+-])(\d{2}):?(\d{2})$", first)
    if m:
        return f"UTC{m.group(1)}{m.group(2)}:{m.group(3)} (loggingTime offset)"
    if first.endswith("Z"):
        return "UTC+00:00 (loggingTime offset)"
    return "UTC (loggingTime without a UTC offset, read as UTC)" if first else "unknown (no loggingTime)"


def _tzinfo(time_zone: str) -> _dt.tzinfo:
    m = re.match(r"UTC([+-])(\d{2}):(\d{2})", time_zone)
    if not m:
        return _dt.timezone.utc
    minutes = int(m.group(2)) * 60 + int(m.group(3))
    if minutes >= 24 * 60:  # a damaged offset (datetime.timezone refuses it)
        return _dt.timezone.utc
    return _dt.timezone(_dt.timedelta(minutes=-minutes if m.group(1) == "-" else minutes))


def _values(table: _Table, sensor: str) -> np.ndarray | None:
    """The value columns of a boot-clock sensor that tell its samples apart (those present)."""
    stems = {"accelerometer": [f"accelerometerAcceleration{a}" for a in _XYZ],
             "gyro": [f"gyroRotation{a}" for a in _XYZ], "magnetometer": [f"magnetometer{a}" for a in _XYZ],
             "motion": [f"{p}{a}" for p in ("motionRotationRate", "motionGravity", "motionUserAcceleration") for a in _XYZ]
             + [f"motionQuaternion{a}" for a in "WXYZ"], "altimeter": ["altimeterPressure"]}[sensor]
    cols = [c for c in (table.num(s) for s in stems) if c is not None]
    return np.column_stack(cols) if cols else None


def _motion_streams(table: _Table, fresh: dict, boot: dict, notes: list) -> dict:
    """Accelerometer, gravity, linear acceleration, gyroscope and magnetometer in package units."""
    raw = {}

    def xyz(prefix, sensor):
        v = table.nums([prefix + a for a in _XYZ])
        return None if v is None else v[fresh[sensor]]

    if "accelerometer" in fresh:
        acc = xyz("accelerometerAcceleration", "accelerometer")
        if acc is not None:
            raw["accelerometer"] = (boot["accelerometer"], -_g_scale(acc, notes, "accelerometer") * acc)
    if "motion" in fresh:
        t = boot["motion"]
        grav, user = xyz("motionGravity", "motion"), xyz("motionUserAcceleration", "motion")
        scale = G0 if grav is None else _g_scale(grav, notes, "motionGravity")  # user acceleration: gravity's unit
        if grav is not None:
            raw["gravity"] = (t, -scale * grav)
        if user is not None:
            raw["linear_acceleration"] = (t, -scale * user)
        if "accelerometer" not in raw and grav is not None and user is not None:
            raw["accelerometer"] = (t, raw["gravity"][1] + raw["linear_acceleration"][1])
            notes.append("no raw accelerometer columns: accelerometer = CoreMotion gravity + user acceleration")
        rate = xyz("motionRotationRate", "motion")
        if rate is not None:
            raw["gyroscope"] = (t, rate)
        field = _calibrated_field(table, fresh["motion"])
        if field is not None:
            raw["magnetometer"] = (t[field[0]], field[1])
    if "gyroscope" not in raw and "gyro" in fresh:
        rate = xyz("gyroRotation", "gyro")
        if rate is not None:
            raw["gyroscope"] = (boot["gyro"], rate)
    if "magnetometer" not in raw and "magnetometer" in fresh:
        m = xyz("magnetometer", "magnetometer")
        if m is not None:
            raw["magnetometer"] = (boot["magnetometer"], m)
            if "motion" in fresh and table.num("motionMagneticFieldX") is not None:
                notes.append("CoreMotion's calibrated field is uncalibrated (accuracy -1) or zero: raw magnetometer used")
    if "magnetometer" in raw and 0 < median_norm(raw["magnetometer"][1]) < 0.01:
        raw["magnetometer"] = (raw["magnetometer"][0], raw["magnetometer"][1] * 1e6)
        notes.append("magnetic field below 0.01 in magnitude: read in tesla and converted to uT")
    return raw


def _g_scale(v: np.ndarray, notes: list, what: str) -> float:
    """9.80665 for readings in g (SensorLog's unit); 1 when their magnitude says m/s^2 (noted)."""
    if median_norm(v) > 3.0:
        if what:
            notes.append(f"{what} magnitude above 3: read as m/s^2, not g")
        return 1.0
    return G0


def _calibrated_field(table: _Table, rows: np.ndarray):
    """(row mask within the motion rows, values uT) of CoreMotion's calibrated field where it is
    usable, or None when most of it is not (accuracy -1, zeros: the arbitrary frames)."""
    v = table.nums([f"motionMagneticField{a}" for a in _XYZ])
    if v is None:
        return None
    v = v[rows]
    ok = np.all(np.isfinite(v), axis=1) & np.any(v != 0, axis=1)
    acc = table.num("motionMagneticFieldCalibrationAccuracy")
    if acc is not None:
        ok &= acc[rows] != -1
    if ok.sum() < 0.5 * len(v):
        return None
    return ok, v[ok]


def _orientation(table: _Table, rows: np.ndarray, t: np.ndarray, notes: list):
    """((t, azimuth/pitch/roll rad) or None, "magnetic"/"true"/None) from the motion rows."""
    frames = table.text("motionAttitudeReferenceFrame")
    if frames is not None:
        f = np.char.lower(frames[rows].astype(str))
        kind = np.where(np.char.find(f, "truenorth") >= 0, "true",
                        np.where(np.char.find(f, "magneticnorth") >= 0, "magnetic", ""))
        north = kind[kind != ""]
        if north.size == 0:
            name = next((x for x in frames[rows] if x), "none")
            notes.append(f"attitude in the {name} reference frame (no north): no orientation stream")
            return None, None
        reference = "true" if np.count_nonzero(north == "true") > north.size / 2 else "magnetic"
        keep = kind == reference
        if not keep.all():
            notes.append(f"{np.count_nonzero(~keep)} motion rows in another reference frame: not in the orientation stream")
    else:
        heading = table.num("motionHeading")
        if heading is None or not np.any(heading[rows] >= 0):
            notes.append("no motionAttitudeReferenceFrame column and no valid motionHeading: no orientation stream")
            return None, None
        reference, keep = "magnetic", np.ones(rows.sum(), bool)
        notes.append("no motionAttitudeReferenceFrame column: attitude assumed referred to magnetic north")
    q = table.nums([f"motionQuaternion{a}" for a in "WXYZ"])
    if q is not None:
        q = q[rows][keep]
        _check_quaternion_by_gravity(q, table.nums([f"motionGravity{a}" for a in _XYZ]), rows, keep, notes)
        ori = orientation_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3], frame="NWU")
    else:
        e = table.nums(["motionYaw", "motionPitch", "motionRoll"])
        if e is None:
            notes.append("no motionQuaternion or motionYaw/Pitch/Roll columns: no orientation stream")
            return None, None
        e = e[rows][keep]
        ori = np.column_stack([wrap_pi_modulo(-e[:, 0] - np.pi / 2), -e[:, 1], e[:, 2]])
    return (t[keep], ori), reference


def _check_quaternion_by_gravity(q: np.ndarray, grav: np.ndarray | None, rows: np.ndarray, keep: np.ndarray,
                                 notes: list) -> None:
    """A note when the quaternion, read as the device-to-reference rotation, does not put
    CoreMotion's gravity (device axes, g) along the reference's -z.

    Both conventions agree for a phone lying flat, so only tilted rows (gravity more than 20 deg
    from the device's z axis) are compared; the read convention gives a few degrees at most (two
    published SensorLog rows: 0.0 deg), the inverse one twice the tilt times the sine of the yaw.
    """
    if grav is None:
        return
    g = grav[rows][keep]
    cos = vertical_cosines(q[:, 0], q[:, 1], q[:, 2], q[:, 3], -g)  # CoreMotion's gravity points down
    with np.errstate(invalid="ignore", divide="ignore"):
        tilted = np.isfinite(cos) & (np.abs(g[:, 2] / np.linalg.norm(g, axis=1)) < np.cos(np.radians(20)))
    if tilted.sum() < 10:
        return
    angle = np.degrees(np.arccos(np.clip(cos[tilted], -1.0, 1.0)))
    med = float(np.median(angle))
    if med > 10.0:
        notes.append(f"motionQuaternion read as device-to-reference puts gravity {med:.0f} deg (median, "
                     f"{int(tilted.sum())} tilted rows) from motionGravity: the attitude convention may differ "
                     "and the orientation stream may be wrong")


def _gps(table: _Table, offset: float, notes: list) -> dict | None:
    """GPS fixes on the boot clock (since-1970 times minus ``offset``), invalid ones dropped."""
    t = table.num("locationTimestamp_since1970")
    lat, lon = table.num("locationLatitude"), table.num("locationLongitude")
    if t is None or lat is None or lon is None:
        return None
    rows = _fresh(t, np.column_stack([lat, lon]))
    acc = table.num("locationHorizontalAccuracy")
    if acc is not None:
        invalid = rows & ~(acc >= 0)
        if invalid.any():
            notes.append(f"{int(invalid.sum())} location fix(es) with invalid (negative) horizontal accuracy dropped")
        rows &= acc >= 0
    if not rows.any():
        return None

    def col(stem, invalid_below=None):
        v = table.num(stem)
        if v is None:
            return None
        v = v[rows]
        return np.where(v < invalid_below, np.nan, v) if invalid_below is not None else v

    alt = col("locationAltitude")
    vacc = col("locationVerticalAccuracy")
    if alt is not None and vacc is not None:
        alt = np.where(vacc < 0, np.nan, alt)
    gps = {"t": t[rows] - offset, "lat_deg": lat[rows], "lon_deg": lon[rows], "alt_m": alt,
           "speed_mps": col("locationSpeed", 0.0), "course_deg": col("locationCourse", 0.0),
           "accuracy_m": None if acc is None else acc[rows]}
    return {k: v for k, v in gps.items() if v is not None}


def _pedometer(table: _Table, log_epoch: np.ndarray, offset: float):
    """(boot-clock times, cumulative steps) at each new pedometer count, or None."""
    steps = table.num("pedometerNumberofSteps")
    if steps is None:
        return None
    end = _epoch_seconds(table.text("pedometerEndDate"))
    when = end if end is not None and np.isfinite(end).any() else log_epoch
    ok = np.isfinite(steps) & np.isfinite(when) & (steps >= 0)
    if not ok.any():
        return None
    s, w = steps[ok], when[ok]
    new = np.r_[True, (s[1:] != s[:-1]) | (w[1:] != w[:-1])]
    return w[new] - offset, s[new]
