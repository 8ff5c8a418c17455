"""MATLAB Mobile sensor logs: ``.mat`` files of timetables, and CSV exports of those timetables.

The ``.mat`` holds any subset of the timetables ``Acceleration`` (m/s^2, with gravity),
``AngularVelocity`` (rad/s), ``MagneticField`` (uT), ``Orientation`` (degrees: X azimuth clockwise
from magnetic north, Y pitch, Z roll) and ``Position`` (latitude, longitude, altitude, speed, course,
hacc).  Timestamps are local wall-clock date-times; rates are whatever the user picked, with jitter.
The CSV export has a header such as ``Acceleration_Timestamp,X,Y,Z`` and date-times like
``21-Mar-2023 11:32:12.032``; ``writetimetable`` writes a bare ``Timestamp`` header, and then the file
name (``AngularVelocity.csv``, ``gyro.csv``...) says which timetable it is.  A folder (or zip) of such
CSVs, one per sensor, is read as one recording.  Repeated or slightly backward timestamps are
sorted and de-duplicated by ``build_recording``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ..sanity import rows_dropped

NAME = "matlab-mobile"

_STREAMS = {
    "Acceleration": "accelerometer",
    "AngularVelocity": "gyroscope",
    "MagneticField": "magnetometer",
    "Orientation": "orientation",
}
_MAT_MAGIC = b"MATLAB 5.0 MAT-file"


def sniff(path: Path) -> bool:
    """True for a ``.mat``, a CSV export of a timetable, or a folder of such CSVs (reads a few kB).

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
        csvs = [p for p in path.glob("*.csv") if p.is_file()]
        return bool(csvs) and all(_is_timetable_csv(p) for p in csvs)
    if not path.is_file():
        return False
    if path.suffix.lower() == ".mat":
        return True
    if path.suffix.lower() in (".csv", ".txt"):
        return _is_timetable_csv(path)
    return False


def _header(path: Path) -> list[str]:
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        header = fh.readline().strip().lstrip("\ufeff")
    return [c.strip().strip('"') for c in header.split(",")]


def _is_timetable_csv(path: Path) -> bool:
    cols = _header(path)
    if not cols or not cols[0].endswith("Timestamp"):
        return False
    rest = set(cols[1:])
    return {"X", "Y", "Z"} <= rest or {"latitude", "longitude"} <= rest


def read(path: Path) -> Recording:
    """Read a MATLAB Mobile ``.mat``, one CSV export of a timetable, or a folder of them.

    The reader protocol of :mod:`pdrkit.io`.  ``accelerometer`` (m/s^2 with gravity),
    ``gyroscope`` (rad/s), ``magnetometer`` (uT) and ``orientation`` (rad) come from whichever
    timetables are present, GPS from ``Position``; ``metadata["notes"]`` names what was absent or
    ignored; no sensor timetable at all is a RecordingError.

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
    if path.is_dir():
        tables = {}
        for p in sorted(path.glob("*.csv")):
            var = _csv_variable(p, default=None)
            if var is None:
                notes.append(f"{p.name}: not one of MATLAB Mobile's tables (named by neither its header nor its file name), ignored")
                continue
            if var in tables:
                notes.append(f"{p.name}: a second {var} table, ignored")
                continue
            df = _load_csv(p, allow_empty=True)
            if df is None:  # writetimetable of an empty timetable (Position indoors)
                notes.append(f"{p.name}: a header but no data rows, ignored")
                continue
            tables[var] = df
        others = sorted(
            x.name for x in path.iterdir()
            if not x.name.startswith((".", "__")) and x.suffix.lower() != ".csv"
            and not x.name.lower().startswith("readme") and not x.name.endswith(".truth.json")
            and x.suffix.lower() not in (".md", ".pdf", ".png", ".jpg", ".jpeg")
        )
        if others:
            notes.append("also in the folder, not read: " + ", ".join(others))
    elif path.suffix.lower() == ".mat":
        tables = _load_mat(path)
    else:
        var = _csv_variable(path)
        if var is None:
            raise RecordingError(path, "a timetable CSV whose file name names none of Acceleration, AngularVelocity, "
                                       "MagneticField, Orientation, Position (rename it, or give it a <Var>_Timestamp header)")
        tables = {var: _load_csv(path)}
    tables = {k: v for k, v in tables.items() if len(v)} or tables
    raw, gps, times = {}, None, []
    origin = None
    for var, df in tables.items():
        t_abs = df.index.values.astype("datetime64[ns]")
        if origin is None or (len(t_abs) and t_abs.min() < origin):
            origin = t_abs.min() if len(t_abs) else origin
    if origin is None:
        raise RecordingError(path, "no timetables with samples found")
    for var, df in tables.items():
        t = (df.index.values.astype("datetime64[ns]") - origin).astype(np.int64) / 1e9
        if var in _STREAMS:
            vals = _xyz(df, path, var)
            if var == "Orientation":
                vals = np.deg2rad(vals)
            raw[_STREAMS[var]] = (t, vals)
        elif var == "Position":
            cols = {c.lower(): c for c in df.columns}
            if "latitude" not in cols or "longitude" not in cols:
                raise RecordingError(path, "Position timetable has no latitude/longitude columns")

            def col(name):
                return _numeric(df[[cols[name]]])[:, 0] if name in cols else None

            gps = {
                "t": t,
                "lat_deg": col("latitude"),
                "lon_deg": col("longitude"),
                "alt_m": col("altitude"),
                "speed_mps": col("speed"),
                "course_deg": col("course"),
                "accuracy_m": col("hacc"),
            }
            gps = {k: v for k, v in gps.items() if v is not None}
            times.append(t)
    if not raw:
        found = ", ".join(tables) or "nothing"
        raise RecordingError(
            path,
            "no sensor timetables (Acceleration, AngularVelocity, MagneticField, Orientation) "
            f"in the {'folder' if path.is_dir() else 'file'}; found {found}",
        )
    absent = [v for v in _STREAMS if v not in tables]
    if absent:
        notes.append("not logged: " + ", ".join(absent) + ("" if "Position" in tables else ", Position"))
    import pandas as pd

    dropped = tuple(rows_dropped(_STREAMS.get(var, "gps" if var == "Position" else var), df.attrs["unreadable_time_rows"],
                                 f"rows of {var} whose timestamp is not a date-time")
                    for var, df in tables.items() if df.attrs.get("unreadable_time_rows"))
    return build_recording(
        raw,
        gps=gps,
        source=str(path),
        format=NAME,
        clock_origin=pd.Timestamp(origin).to_pydatetime(),
        metadata={"orientation_reference": "magnetic", "time_zone": "local (as logged)", "notes": notes,
                  "sanity": dropped},
    )


def _load_mat(path: Path) -> dict:
    with open(path, "rb") as fh:
        head = fh.read(128)
    if not head.startswith(_MAT_MAGIC):
        raise RecordingError(path, "not a MATLAB v5 .mat file (header does not start with 'MATLAB 5.0 MAT-file')")
    import pandas as pd

    try:
        with warnings.catch_warnings():
            # mat-io warns about pandas options and MATLAB date formats it ignores; not the user's concern.
            warnings.simplefilter("ignore")
            import matio

            data = matio.load_from_mat(str(path))
    except ImportError as e:  # the environment, not the file: say which package
        raise RecordingError(path, f"cannot read .mat files here: a package mat-io needs is missing or too old ({e})") from e
    except Exception as e:
        raise RecordingError(path, f"cannot decode the .mat file, it may be truncated or damaged ({type(e).__name__}: {e})") from e
    tables = {}
    for k, v in data.items():
        if k.startswith("__"):
            continue
        if isinstance(v, pd.DataFrame) and isinstance(v.index, pd.DatetimeIndex):
            tables[k] = v
    if not tables:
        names = ", ".join(k for k in data if not k.startswith("__")) or "no variables"
        raise RecordingError(path, f"no MATLAB Mobile timetables in the file (found {names})")
    return tables


#: File-name words naming a timetable when the header is a bare ``Timestamp`` (``writetimetable``).
_STEM_WORDS = {
    "Acceleration": ("acceleration", "accel", "acc"),
    "AngularVelocity": ("angularvelocity", "angular", "gyro"),
    "MagneticField": ("magneticfield", "magnetic", "magnet", "mag"),
    "Orientation": ("orientation", "orient"),
    "Position": ("position", "gps", "location"),
}


#: File-name words of tables that are not one of MATLAB Mobile's five (other apps' exports in the
#: same folder): never guessed to be a sensor they are not.
_OTHER_WORDS = ("linear", "gravity", "rotationrate", "attitude", "uncalibrated", "heading", "compass",
                "quaternion", "rotationvector")


def _csv_variable(path: Path, *, default: str | None = "Acceleration") -> str | None:
    """The timetable a CSV holds: the header's ``<Var>_Timestamp`` prefix, else the file name's
    longest sensor word (``location_accuracy`` is Position, not Acceleration), else ``default``
    (None: not a MATLAB Mobile table)."""
    cols = _header(path)
    var = cols[0][: -len("Timestamp")].rstrip("_") if cols else ""
    if var:
        return var
    if {"latitude", "longitude"} <= set(cols[1:]):
        return "Position"
    stem = path.stem.lower().replace("_", "").replace(" ", "").replace("-", "")
    if any(w in stem for w in _OTHER_WORDS):
        return None
    matches = [(len(w), name) for name, words in _STEM_WORDS.items() for w in words if w in stem]
    return max(matches)[1] if matches else default


def _load_csv(path: Path, *, allow_empty: bool = False):
    """One timetable CSV as a frame indexed by its date-times; a header without rows is a
    RecordingError, or None with ``allow_empty`` (a folder's other tables are still read)."""
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except Exception as e:
        raise RecordingError(path, f"cannot parse CSV ({e})") from e
    tcol = df.columns[0]
    if not len(df):
        if allow_empty:
            return None
        raise RecordingError(path, "the CSV has a header but no data rows")
    raw = df[tcol].astype(str)
    ts = pd.to_datetime(raw, format="%d-%b-%Y %H:%M:%S.%f", errors="coerce")
    if ts.isna().mean() > 0.5:
        ts = pd.to_datetime(raw, errors="coerce", format="mixed")
    if ts.isna().all():
        raise RecordingError(path, f"column {tcol!r} holds no date-times")
    bad = int(ts.isna().sum())
    df = df.loc[~ts.isna().to_numpy()].copy()
    df.index = pd.DatetimeIndex(ts.dropna())
    df = df.drop(columns=[tcol])
    df.attrs["unreadable_time_rows"] = bad
    return df


def _xyz(df, path, var) -> np.ndarray:
    missing = [c for c in ("X", "Y", "Z") if c not in df.columns]
    if missing:
        raise RecordingError(path, f"{var} has no column(s) {', '.join(missing)}")
    return _numeric(df[["X", "Y", "Z"]])


def _numeric(df) -> np.ndarray:
    """A table's cells as floats; a text or otherwise unparsable cell becomes nan (its row is then
    dropped and counted by the sanity layer)."""
    import pandas as pd

    return df.apply(pd.to_numeric, errors="coerce").to_numpy(float)
