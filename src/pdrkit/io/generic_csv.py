"""Generic CSV: one file, a time column and named axis columns with units in the header.

This is the format ``pdrkit simulate`` writes, and the way to bring any other logger's data in.

Header rules (case-insensitive; ``_``, ``.``, ``-`` and spaces separate words)
------------------------------------------------------------------------------
* Time: ``t_s``, ``time_s``, ``time (s)``, ``timestamp_ms``, ``time_ms``, ``t_us``, ``t_ns``,
  or a bare ``time``/``timestamp`` whose unit is inferred from its magnitude (epoch s, ms, us or
  ns) or which holds ISO date-times.  When the magnitude's unit would make the median step of the
  times implausible for a sensor (outside 0.1 ms - 1 s) and another unit makes it plausible,
  that unit is used (the nearer 10 ms when two do), and noted: Android's sensor clock (``SensorEvent.timestamp``, ns since boot)
  is too small for epoch ns.
* Sensors: ``<sensor>_<axis>[_<unit>]`` or ``<sensor> <axis> (<unit>)``, sensor one of
  ``acc``/``accel``/``accelerometer``/``acceleration`` (gravity-inclusive), ``gravity``,
  ``linacc``/``linear_acceleration``/``user_acceleration`` (gravity removed), ``gyro``/``gyroscope``/
  ``angular_velocity``, ``mag``/``magnetometer``/``magnetic_field``; axis x, y, z.  Units:
  ``mps2``, ``m/s^2``, ``m/s2``, ``g`` (standard gravity); ``radps``, ``rad/s``, ``dps``, ``deg/s``;
  ``uT``, ``nT``, ``mG``, ``G``.  Without a unit: m/s^2, rad/s, uT, except where the values
  themselves say otherwise (noted): a gravity-inclusive acceleration (or gravity) whose median
  magnitude is 0.5-2 is in g (a phone at rest reads 1 g; in m/s^2 it is 9.81), a gyroscope whose
  90th-percentile rate is over 10 (rad/s: 570 deg/s, beyond what a walking phone sustains) is in
  deg/s.
* Orientation: ``azimuth``/``yaw``, ``pitch``, ``roll`` with ``_deg``/``_rad`` (default degrees);
  azimuth clockwise from magnetic north.
* Pressure: ``pressure``/``pres``/``baro``/``barometer`` with ``_pa``, ``_hpa``, ``_mbar`` or ``_kpa``
  (default hPa, what phones report) -> ``pressure`` in Pa.
* GPS: ``lat``/``latitude``, ``lon``/``lng``/``longitude`` (degrees), ``alt``/``altitude`` (m),
  ``speed`` (m/s), ``course``/``bearing`` (degrees clockwise from true north), ``accuracy``/``hacc``
  (m).
* Rows may leave a sensor's cells empty: each sensor keeps the rows where all its axes have values.
  Axes are Android's; gravity-inclusive acceleration is +9.81 m/s^2 on z when the phone lies face up.
"""

from __future__ import annotations

import datetime as dt
import itertools
import re
from pathlib import Path

import numpy as np

from ..arrays import finite_rows, interp_columns
from ..errors import RecordingError
from ..recording import Recording, build_recording

NAME = "generic-csv"

_SENSORS = {
    "accelerometer": ("acc", "accel", "accelerometer", "acceleration", "totalacceleration", "total_acceleration"),
    "gravity": ("gravity", "grav"),
    "linear_acceleration": ("linacc", "linear_acceleration", "linearacceleration", "user_acceleration", "useracceleration", "lin_acc"),
    "gyroscope": ("gyro", "gyroscope", "angular_velocity", "angularvelocity", "gyr"),
    "magnetometer": ("mag", "magnetometer", "magnetic_field", "magneticfield"),
}
_SCALE = {
    "accel": {"": 1.0, "mps2": 1.0, "m/s^2": 1.0, "m/s2": 1.0, "ms2": 1.0, "ms^-2": 1.0, "g": 9.80665},
    "gyro": {"": 1.0, "radps": 1.0, "rad/s": 1.0, "dps": np.pi / 180, "deg/s": np.pi / 180, "degps": np.pi / 180, "°/s": np.pi / 180},
    "mag": {"": 1.0, "ut": 1.0, "µt": 1.0, "nt": 1e-3, "mg": 0.1, "g": 100.0},
}
_KIND = {"accelerometer": "accel", "gravity": "accel", "linear_acceleration": "accel", "gyroscope": "gyro", "magnetometer": "mag"}
_PRESSURE_UNITS = {"pa": 1.0, "hpa": 100.0, "mbar": 100.0, "kpa": 1000.0}
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}


def _norm(col: str) -> tuple[str, str]:
    """Split a header cell into (words joined by '_', unit)."""
    c = col.strip().strip('"').strip()
    unit = ""
    m = re.search(r"[\(\[]([^\)\]]*)[\)\]]\s*$", c)
    if m:
        unit = m.group(1).strip()
        c = c[: m.start()]
    words = [w for w in re.split(r"[\s_.\-]+", c.lower()) if w]
    return "_".join(words), unit.lower()


def _parse_header(columns) -> dict:
    """Map header cells to roles: ('time', unit) / (stream, axis, unit) / ('gps', key)."""
    roles = {}
    for col in columns:
        key, unit = _norm(col)
        if not key:
            continue
        words = key.split("_")
        if words[0] in ("t", "time", "timestamp", "ts") and len(words) <= 2:
            u = unit or (words[1] if len(words) == 2 else "")
            if u in _TIME_UNITS or u == "":
                roles[col] = ("time", u)
                continue
        matched = False
        for stream, names in _SENSORS.items():
            for nm in sorted(names, key=len, reverse=True):
                nw = nm.split("_")
                if words[: len(nw)] == nw and len(words) > len(nw) and words[len(nw)] in ("x", "y", "z"):
                    rest = words[len(nw) + 1 :]
                    u = unit or "_".join(rest)
                    roles[col] = (stream, words[len(nw)], u)
                    matched = True
                    break
                joined = "".join(words)
                if joined[:-1] == nm.replace("_", "") and joined[-1] in "xyz" and len(words) == 1:
                    roles[col] = (stream, joined[-1], unit)
                    matched = True
                    break
            if matched:
                break
        if matched:
            continue
        head = words[0]
        u = unit or ("_".join(words[1:]) if len(words) > 1 else "")
        if head in ("azimuth", "yaw", "pitch", "roll"):
            roles[col] = ("orientation", {"yaw": "azimuth"}.get(head, head), u or "deg")
        elif head in ("pressure", "pres", "baro", "barometer"):
            roles[col] = ("pressure", u or "hpa")
        elif head in ("lat", "latitude"):
            roles[col] = ("gps", "lat_deg")
        elif head in ("lon", "lng", "long", "longitude"):
            roles[col] = ("gps", "lon_deg")
        elif head in ("alt", "altitude", "height"):
            roles[col] = ("gps", "alt_m")
        elif head == "speed":
            roles[col] = ("gps", "speed_mps")
        elif head in ("course", "bearing"):
            roles[col] = ("gps", "course_deg")
        elif head in ("accuracy", "hacc", "horizontal_accuracy", "horizontalaccuracy"):
            roles[col] = ("gps", "accuracy_m")
    return roles


def _first_line(path: Path) -> str:
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        return fh.readline().lstrip("\ufeff")


def sniff(path: Path) -> bool:
    """True when ``path`` is a ``.csv``/``.txt``/``.tsv`` file whose first line names a time
    column and at least one sensor column (reads one line).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if not path.is_file() or path.suffix.lower() not in (".csv", ".txt", ".tsv"):
        return False
    line = _first_line(path)
    sep = _separator(line)
    roles = _parse_header(line.rstrip("\r\n").split(sep))
    kinds = {r[0] for r in roles.values()}
    return "time" in kinds and bool(kinds & set(_SENSORS))


def _separator(line: str) -> str:
    counts = {s: line.count(s) for s in (",", ";", "\t")}
    return max(counts, key=counts.get)


#: Rows parsed at a time by :func:`read`: memory holds the output arrays and one block of this
#: many rows, not a pandas frame of the whole file (ten hours at 100 Hz peaked at 1.74 GB in the
#: whole-file frame and its parser).
CHUNK_ROWS = 1 << 16


def read(path: Path) -> Recording:
    """Read a generic CSV (header rules in the module docstring).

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
    sep = _separator(_first_line(path))
    cols = _read_blocks(path, sep)
    if cols is None:
        cols = _read_whole(path, sep)
    t, origin, raw, gps, found = cols
    t_ok = np.isfinite(t)
    notes = list(found["notes"])
    for stream in list(raw):  # one stream at a time: each full array is freed once compacted
        raw[stream] = _finite_rows(t, t_ok, raw.pop(stream), stream, notes)
    _infer_units(raw, found["unitless"], notes)
    if "accelerometer" not in raw and "linear_acceleration" in raw and "gravity" in raw:
        _rebuild_total(raw)
    if not raw:
        raise RecordingError(path, "no sensor columns recognised (see pdrkit.io.generic_csv for the header rules)")
    metadata = {"orientation_reference": "magnetic"}
    if notes:
        metadata["notes"] = notes
    return build_recording(raw, gps=gps, source=str(path), format=NAME, clock_origin=origin, metadata=metadata)


def _time_column(path: Path, roles: dict) -> str:
    tcols = [c for c, r in roles.items() if r[0] == "time"]
    if not tcols:
        raise RecordingError(path, "no time column (expected t_s, time_s, timestamp_ms, ...)")
    return tcols[0]


def _layout(path: Path, roles: dict) -> tuple[dict, dict, set]:
    """The streams' columns and factors (stream -> ([column per axis], factor for :func:`_scaled`),
    pressure included), the GPS columns (key -> column; empty without latitude and longitude),
    checked, and the sensor streams whose header gives no unit."""
    groups: dict[str, dict[str, tuple[str, str]]] = {}
    for col, r in roles.items():
        if r[0] in _SENSORS or r[0] == "orientation":
            groups.setdefault(r[0], {})[r[1]] = (col, r[2])
    streams, unitless = {}, set()
    for stream, axes in groups.items():
        order = ("azimuth", "pitch", "roll") if stream == "orientation" else ("x", "y", "z")
        missing = [a for a in order if a not in axes]
        if missing:
            raise RecordingError(path, f"{stream} lacks column(s) for {', '.join(missing)}")
        units = {axes[a][1] for a in order}
        if len(units) != 1:
            raise RecordingError(path, f"{stream} columns have different units {sorted(units)}")
        unit = units.pop()
        streams[stream] = ([axes[a][0] for a in order], _stream_factor(path, stream, unit))
        if not unit and stream != "orientation":
            unitless.add(stream)
    pcols = [(c, r[1]) for c, r in roles.items() if r[0] == "pressure"]
    if pcols:
        col, unit = pcols[0]
        if unit not in _PRESSURE_UNITS:
            raise RecordingError(path, f"pressure unit {unit!r} not understood (expected one of {', '.join(_PRESSURE_UNITS)})")
        streams["pressure"] = ([col], _PRESSURE_UNITS[unit])
    gcols = {r[1]: c for c, r in roles.items() if r[0] == "gps"}
    if not ("lat_deg" in gcols and "lon_deg" in gcols):
        gcols = {}
    return streams, gcols, unitless


def _stream_factor(path: Path, stream: str, unit: str):
    """What a stream's values are multiplied by: ``"deg"`` (to radians), a unit factor, or 1.0."""
    if stream == "orientation":
        if unit not in ("deg", "rad", "°"):
            raise RecordingError(path, f"orientation unit {unit!r} not understood (use _deg or _rad)")
        return 1.0 if unit == "rad" else "deg"
    table = _SCALE[_KIND[stream]]
    if unit not in table:
        raise RecordingError(path, f"{stream} unit {unit!r} not understood (expected one of {', '.join(k for k in table if k)})")
    return table[unit]


def _scaled(values: np.ndarray, factor) -> np.ndarray:
    """``values`` in package units, in place: degrees to radians, or times a unit factor (x * 1.0 is x)."""
    if factor == "deg":
        np.deg2rad(values, out=values)
    elif factor != 1.0:
        values *= factor
    return values


def _read_whole(path: Path, sep: str):
    """The whole file as one pandas frame (any column types; date-time clocks).  Returns ``(t,
    origin, {stream: values (n, k)}, gps columns or None)``."""
    import pandas as pd

    try:
        df = pd.read_csv(path, sep=sep, engine="c", low_memory=False)
    except Exception as e:
        raise RecordingError(path, f"cannot parse CSV ({e})") from e
    roles = _parse_header(df.columns)
    tcol = _time_column(path, roles)
    if not len(df):
        raise RecordingError(path, "the CSV has a header but no data rows")
    notes: list[str] = []
    t, origin = _times(df[tcol], roles[tcol][1], path, notes)
    streams, gcols, unitless = _layout(path, roles)
    raw = {}
    for stream, (names, factor) in streams.items():
        values = np.empty((len(df), len(names)))
        for i, c in enumerate(names):
            values[:, i] = _numeric(df[c])
        raw[stream] = _scaled(values, factor)
    gps = None
    if gcols:
        g = {k: _numeric(df[c]) for k, c in gcols.items()}
        ok = np.isfinite(g["lat_deg"]) & np.isfinite(g["lon_deg"]) & np.isfinite(t)
        gps = {"t": t[ok], **{k: v[ok] for k, v in g.items()}}
    return t, origin, raw, gps, {"unitless": unitless, "notes": notes}


def _read_blocks(path: Path, sep: str):
    """The file parsed :data:`CHUNK_ROWS` rows at a time into preallocated arrays, or None when the
    whole-file path must read it (a block with a needed column neither float64 nor int64, a clock
    that is not numbers, no data rows, or any parse error: that path reports it).

    Each block goes through the same C parser and float conversion as the whole file, so the values
    are the same bits; int64 blocks are converted to float64 exactly as ``pd.to_numeric`` then
    ``to_numpy(float)`` would.
    """
    import pandas as pd

    try:
        reader = pd.read_csv(path, sep=sep, engine="c", chunksize=CHUNK_ROWS)
    except Exception:  # noqa: BLE001 - the whole-file path raises the one-line error
        return None
    with reader:
        try:
            return _fill_blocks(path, reader)
        except (_NotBlockwise, RecordingError):
            return None
        except Exception:  # noqa: BLE001 - as above
            return None


class _NotBlockwise(Exception):
    """This file needs the whole-file path."""


def _fill_blocks(path: Path, reader):
    blocks = iter(reader)
    first = next(blocks, None)
    if first is None or not len(first):
        raise _NotBlockwise
    roles = _parse_header(first.columns)
    tcol = _time_column(path, roles)
    streams, gcols, unitless = _layout(path, roles)
    cap = _row_bound(path, len(first.columns))
    x = np.empty(cap)
    raw = {stream: np.empty((cap, len(names))) for stream, (names, _) in streams.items()}
    gps_parts = {k: [] for k in (*gcols, "_x")}
    n = 0
    for block in itertools.chain([first], blocks):
        m = len(block)
        if n + m > cap:  # more rows than line ends (lone '\r' line ends): grow
            cap = max(2 * cap, n + m)
            x = _grown(x, cap)
            raw = {k: _grown(v, cap) for k, v in raw.items()}
        xb = x[n:n + m]
        xb[:] = _block_column(block, tcol)
        for stream, (names, _) in streams.items():
            for i, c in enumerate(names):
                raw[stream][n:n + m, i] = _block_column(block, c)
        if gcols:
            g = {k: _block_column(block, c) for k, c in gcols.items()}
            ok = np.isfinite(g["lat_deg"]) & np.isfinite(g["lon_deg"]) & np.isfinite(xb)
            for k, v in g.items():
                gps_parts[k].append(v[ok])
            gps_parts["_x"].append(xb[ok])
        n += m
    for a in (x, *raw.values()):  # own arrays of n rows (shrunk in place, no copy)
        a.resize((n, *a.shape[1:]), refcheck=False)
    if np.isfinite(x).mean() < 0.5:  # not a numeric clock: the whole-file path parses date-times
        raise _NotBlockwise
    notes: list[str] = []
    scale = _clock_scale(x, roles[tcol][1], tcol, notes)
    t, origin = _numeric_times(x, scale)
    raw = {stream: _scaled(v, streams[stream][1]) for stream, v in raw.items()}
    gps = None
    if gcols:
        gps = {"t": np.concatenate(gps_parts["_x"]) * scale, **{k: np.concatenate(gps_parts[k]) for k in gcols}}
    return t, origin, raw, gps, {"unitless": unitless, "notes": notes}


def _block_column(block, name: str) -> np.ndarray:
    """One column of a block as float64 (int64 converted as ``pd.to_numeric(...).to_numpy(float)``
    does), or :class:`_NotBlockwise` for any other dtype."""
    col = block[name]
    if col.dtype == np.float64:
        return col.to_numpy()
    if col.dtype == np.int64:
        return col.to_numpy().astype(np.float64)
    raise _NotBlockwise


def _row_bound(path: Path, n_columns: int) -> int:
    """Rows a file of this size can hold when every row has all its separators and a line end (at
    least ``n_columns`` bytes).  The arrays are allocated that long and shrunk at the end: pages never
    written are never resident; shorter rows make them grow (:func:`_grown`)."""
    return path.stat().st_size // max(1, n_columns) + 1


def _grown(a: np.ndarray, rows: int) -> np.ndarray:
    out = np.empty((rows, *a.shape[1:]))
    out[: a.shape[0]] = a
    return out


def _numeric(col) -> np.ndarray:
    """A column as float64, unparsable cells NaN (``pd.to_numeric(errors="coerce")``); float64
    columns, the usual case, pass through without a copy."""
    if col.dtype == np.float64:
        return col.to_numpy()
    import pandas as pd

    return pd.to_numeric(col, errors="coerce").to_numpy(float)


def _finite_rows(t, t_ok, values, stream: str, notes: list):
    """``(t[ok], values[ok])`` for the rows where the time and every column of ``values`` (n, k) are
    finite; ``(t, values)`` themselves when every row is.

    A row whose cells of this stream are all empty is another sensor's row (rows may leave a
    sensor's cells empty); any other row left out (an infinite, unparsable or missing cell beside
    values, or no time) is counted in a note appended to ``notes``.
    """
    ok = t_ok & finite_rows(values)
    if ok.all():
        return t, values
    damaged = int(np.count_nonzero(~ok & ~np.isnan(values).all(axis=1)))
    if damaged:
        notes.append(f"{stream}: {damaged} row(s) dropped: a cell infinite, unparsable or missing beside "
                     f"values, or no time")
    return t[ok], values[ok]


def _rebuild_total(raw: dict) -> None:
    tl, vl = raw["linear_acceleration"]
    tg, vg = raw["gravity"]
    g = interp_columns(tl, tg, vg)
    raw["accelerometer"] = (tl, vl + g)


def _times(col, unit: str, path: Path, notes: list):
    import pandas as pd

    x = pd.to_numeric(col, errors="coerce").to_numpy(float)
    if np.isfinite(x).mean() < 0.5:
        ts = pd.to_datetime(col, errors="coerce", utc=True, format="mixed")
        if ts.isna().all():
            raise RecordingError(path, f"time column {col.name!r} holds neither numbers nor date-times")
        ns = ts.to_numpy(dtype="datetime64[ns]").astype("int64").astype(float)
        ns[ts.isna().to_numpy()] = np.nan
        return ns * 1e-9, dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
    return _numeric_times(x, _clock_scale(x, unit, col.name, notes), copy=True)


#: Median steps of a sensor's times a clock unit must give to be taken without a header unit, s
#: (10 kHz to 1 Hz).
_PLAUSIBLE_STEP_S = (1e-4, 1.0)
_CLOCK_UNITS = {1e-9: "nanoseconds", 1e-6: "microseconds", 1e-3: "milliseconds", 1.0: "seconds"}
_TYPICAL_STEP_S = 0.01


def _clock_scale(x: np.ndarray, unit: str, column: str, notes: list) -> float:
    """Seconds per clock unit: the header's unit, else inferred from the magnitude (epoch s, ms,
    us, ns), unless that unit makes the median step of the times implausible and another unit makes
    it plausible (then that one, the nearer 10 ms when two do, noted in ``notes``)."""
    if unit:
        return _TIME_UNITS[unit]
    finite = x[np.isfinite(x)]
    big = np.max(np.abs(finite)) if finite.size else 0.0
    guess = 1e-9 if big > 1e17 else 1e-6 if big > 1e14 else 1e-3 if big > 1e11 else 1.0
    d = np.diff(np.sort(finite[:10_000]))
    d = d[d > 0]
    if not d.size:
        return guess
    step = float(np.median(d))
    lo, hi = _PLAUSIBLE_STEP_S
    plausible = [s for s in _CLOCK_UNITS if lo <= step * s <= hi]
    if guess in plausible or not plausible:
        return guess
    # two units can both pass (rows of three 400 Hz sensors, 0.8 ms apart: 0.8 ms as ns, 0.8 s as
    # us); the one nearer a phone sensor's usual period, 10 ms, is taken
    scale = min(plausible, key=lambda s: abs(np.log10(step * s / _TYPICAL_STEP_S)))
    notes.append(f"time column {column!r} has no unit: read as {_CLOCK_UNITS[scale]} (median step "
                 f"{step * scale:.3g} s), not as {_CLOCK_UNITS[guess]} as its magnitude suggests "
                 f"(median step {step * guess:.3g} s); e.g. Android's sensor clock, ns since boot")
    return scale


#: A gravity-inclusive acceleration without a unit whose median magnitude is in this range is in g.
_G_MEDIAN_RANGE = (0.5, 2.0)
#: A gyroscope without a unit whose 90th-percentile rate is above this is in deg/s.
_DEG_P90 = 10.0
_G = 9.80665


def _infer_units(raw: dict, unitless: set, notes: list) -> None:
    """Convert, in place, unit-less streams whose values say they are in g or deg/s (noted)."""
    in_g = set()
    for stream in ("accelerometer", "gravity"):
        if stream in unitless and stream in raw and len(raw[stream][1]):
            med = float(np.median(np.linalg.norm(raw[stream][1], axis=1)))
            if _G_MEDIAN_RANGE[0] <= med <= _G_MEDIAN_RANGE[1]:
                in_g.add(stream)
                notes.append(f"{stream}: no unit in the header and a median magnitude of {med:.3g}: read as g "
                             f"(x {_G} m/s^2; a phone at rest reads 9.81 m/s^2)")
    if "gravity" in in_g and "linear_acceleration" in unitless and "linear_acceleration" in raw:
        in_g.add("linear_acceleration")
        notes.append("linear_acceleration: no unit in the header, read as g as the gravity beside it")
    for stream in in_g:
        raw[stream][1][...] *= _G
    gyro = raw.get("gyroscope")
    if "gyroscope" in unitless and gyro is not None and len(gyro[1]):
        p90 = float(np.percentile(np.linalg.norm(gyro[1], axis=1), 90))
        if p90 > _DEG_P90:
            np.deg2rad(gyro[1], out=gyro[1])
            notes.append(f"gyroscope: no unit in the header and a 90th-percentile rate of {p90:.3g}: read as deg/s "
                         f"(as rad/s that is {np.degrees(p90):.0f} deg/s, beyond a walking phone)")


def _numeric_times(x: np.ndarray, scale: float, copy: bool = False):
    """``(x * scale, origin)``: the epoch as origin when the times are epoch times (in place unless
    ``copy``)."""
    t = x * scale if copy else np.multiply(x, scale, out=x)
    origin = None
    if np.nanmin(t) > 1e8:  # epoch time
        origin = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
    return t, origin
