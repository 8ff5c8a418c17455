"""phyphox exports: a folder (or zip) of one CSV per sensor plus ``meta/``, a single CSV, or Excel.

CSV variants: comma, tab or semicolon separated; decimal point or decimal comma; quoted headers such
as ``"Time (s)","Acceleration x (m/s^2)"`` (Android) or ``"Time (s)","X (m/s^2)"`` (iOS).  Each table
is recognised by its column names (file or sheet names only break ties), so renamed files such as
``walk.csv`` or ``GPS.csv`` are read too.  Excel exports hold one sheet per sensor plus
``Metadata Device`` / ``Metadata Time``.

Translation:

* ``Time (s)`` counts from the experiment start; ``meta/time.csv`` (or the ``Metadata Time`` sheet)
  gives the wall clock of the START event, which sets ``start_time`` (UTC).
* Acceleration is already in the Android convention on both platforms (phyphox iOS multiplies
  CoreMotion's g by -9.81), so nothing is negated.  Linear acceleration (without g) becomes
  ``linear_acceleration``; phyphox exports no gravity, so when it is the only acceleration there is
  no ``accelerometer`` stream and ``metadata["notes"]`` says so.
* Gyroscope rad/s, magnetic field uT, pressure hPa -> Pa, Location -> GPS.  Other units in a
  column's parentheses are converted where they are unambiguous (:data:`_UNITS`: g, deg/s, mT, nT,
  mG/G for the field, Pa/kPa, a time column in ms, us or ns); a table in a unit pdrkit does not know
  is left out and ``metadata["notes"]`` names it (none left: a one-line error naming the unit).
* A folder holding several exports (sub-folders, or CSVs beside an Excel file) is read as the one
  with the most useful motion data; the others are listed in ``metadata["notes"]`` (separate
  experiments have separate clocks and are not merged).
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import G0, first_lines, median_norm, read_csv, unit_from_header

NAME = "phyphox"

#: unit in a column's parentheses (lower case) -> factor to pdrkit's units, by what the table holds;
#: ``""`` (no unit given) is phyphox's own unit.  ``acceleration`` covers both acceleration kinds
#: ("mg" is milli-g there, milligauss for the field).
_UNITS = {
    "time": {"": 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9},
    "acceleration": {"": 1.0, "m/s^2": 1.0, "m/s²": 1.0, "m/s2": 1.0, "g": G0, "mg": G0 * 1e-3},
    "gyroscope": {"": 1.0, "rad/s": 1.0, "deg/s": np.pi / 180, "°/s": np.pi / 180},
    "magnetometer": {"": 1.0, "µt": 1.0, "μt": 1.0, "ut": 1.0, "mt": 1000.0, "nt": 1e-3, "mg": 0.1, "g": 100.0},
    "pressure": {"": 100.0, "hpa": 100.0, "mbar": 100.0, "pa": 1.0, "kpa": 1000.0},
}

_EXCEL = (".xls", ".xlsx")
_OLE_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"
_AXIS = re.compile(r"(?:^|[\s_])([xyz])(?:[\s_(]|$)")


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a phyphox export (folder, CSV file or Excel workbook) (cheap:
    reads at most a few kB).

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
        suffix = path.suffix.lower()
        if suffix in _EXCEL:
            # A workbook that cannot be opened is still claimed, so its damage is reported.
            return bool(_excel_sheet_names(path)) or _excel_magic(path)
        if suffix in (".csv", ".txt", ".tsv"):
            return _is_phyphox_csv(path)
        return False
    if not path.is_dir():
        return False
    if (path / "meta" / "device.csv").is_file() or (path / "meta" / "time.csv").is_file():
        return True
    if any(_is_phyphox_csv(p, in_folder=True) for p in path.glob("*.csv")):
        return True
    if any(p.suffix.lower() in _EXCEL and _excel_sheet_names(p) for p in path.iterdir() if p.is_file()):
        return True
    return any(p.is_dir() and not p.name.startswith((".", "__")) and sniff(p) for p in path.iterdir())


def read(path: Path) -> Recording:
    """Read a phyphox export (folder, CSV file or Excel workbook).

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
    candidates = _exports(path)
    if not candidates:
        raise RecordingError(path, "no phyphox sensor tables found")
    parsed = []
    for src, kind in candidates:
        try:
            parsed.append((src, _read_export(src, kind)))
        except RecordingError as e:
            if len(candidates) == 1:
                raise
            parsed.append((src, e))
    ok = [(src, rec) for src, rec in parsed if isinstance(rec, Recording)]
    if not ok:
        raise parsed[0][1]
    best_src, best = max(ok, key=lambda item: _usefulness(item[1]))
    notes = best.metadata.setdefault("notes", [])
    for src, rec in parsed:
        if src is best_src:
            continue
        name = src.name if isinstance(src, Path) else ", ".join(p.name for p in src)
        if isinstance(rec, Recording):
            when = f" recorded {rec.start_time.isoformat()}" if rec.start_time else ""
            streams = ", ".join(rec.streams) or ("GPS only" if rec.gps is not None else "nothing")
            notes.append(f"also in the folder: separate phyphox export {name}{when} ({streams}); not merged")
        else:
            notes.append(f"also in the folder: {name}, unreadable ({rec.problem})")
    best.source = str(path)
    return best


def _usefulness(rec: Recording):
    score = 4 * ("accelerometer" in rec) + 2 * ("linear_acceleration" in rec) + ("gyroscope" in rec)
    return (score, sum(len(s) for s in rec.streams.values()))


def _exports(path: Path):
    """Candidate exports under ``path``: ``(paths, kind)`` with kind ``"csv"`` or ``"excel"``."""
    if path.is_file():
        return [(path, "excel" if path.suffix.lower() in _EXCEL else "csv")]
    out = []
    csvs = sorted(p for p in path.glob("*.csv") if _is_phyphox_csv(p, in_folder=True))
    if csvs:
        out.append((path, "csv"))
    out += [(p, "excel") for p in sorted(path.iterdir()) if p.is_file() and p.suffix.lower() in _EXCEL and _excel_sheet_names(p)]
    for sub in sorted(p for p in path.iterdir() if p.is_dir() and p.name != "meta" and not p.name.startswith((".", "__"))):
        if sniff(sub):
            out.append((sub, "folder"))
    return out


def _read_export(src: Path, kind: str) -> Recording:
    if kind == "folder":
        return read(src)
    if kind == "excel":
        tables, meta_time, device = _load_excel(src)
    elif src.is_dir():
        tables = [(p.stem, _load_csv(p)) for p in sorted(src.glob("*.csv")) if _is_phyphox_csv(p, in_folder=True)]
        meta_time = _load_csv(src / "meta" / "time.csv") if (src / "meta" / "time.csv").is_file() else None
        device = _load_csv(src / "meta" / "device.csv") if (src / "meta" / "device.csv").is_file() else None
    else:
        tables, meta_time, device = [(src.stem, _load_csv(src))], None, None
    return _assemble(src, tables, meta_time, device)


def _is_phyphox_csv(p: Path, *, in_folder: bool = False) -> bool:
    """A phyphox table: quoted header starting ``"Time (``.

    phyphox always quotes its header cells, so a lone file with an unquoted ``time (s)`` header is
    left to the generic CSV reader.  Inside an export folder (``in_folder``), a table re-saved by a
    spreadsheet (quotes dropped) is accepted when its header is phyphox's own: ``Time (s)`` then
    columns with units in parentheses.
    """
    if not p.is_file() or p.stat().st_size == 0:
        return False
    lines = first_lines(p, 1)
    if not lines:
        return False
    cells = [c.strip() for c in re.split(r"[,;\t]", lines[0])]
    first = cells[0]
    if first.startswith('"') and first.strip('"').strip().lower().startswith("time ("):
        return True
    if not (in_folder and first == "Time (s)" and len(cells) >= 2):  # 2: a pressure table
        return False
    # phyphox's own column names ("X (m/s^2)", "Gyroscope x (rad/s)", "Latitude (°)"): units in
    # parentheses, words without underscores (a generic CSV's "acc_x (m/s^2)" is not one), in a
    # folder that is an export (meta/) or a table named after a phyphox sensor.
    if not all(re.search(r"\(.*\)$", c) and "_" not in c for c in cells[1:]):
        return False
    return (p.parent / "meta").is_dir() or bool(_SENSOR_WORDS.search(p.stem))


_SENSOR_WORDS = re.compile(r"accel|gyro|magnet|location|gps|pressure|baromet", re.IGNORECASE)


def _excel_sheet_names(p: Path) -> list[str]:
    try:
        if p.suffix.lower() == ".xls":
            import xlrd

            with open(p, "rb") as fh:
                if fh.read(8) != _OLE_MAGIC:
                    return []
            with open(os.devnull, "w") as quiet:
                book = xlrd.open_workbook(str(p), on_demand=True, logfile=quiet)
                names = book.sheet_names()
                book.release_resources()
        else:
            import openpyxl

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                book = openpyxl.load_workbook(str(p), read_only=True)
            names = book.sheetnames
            book.close()
    except ImportError as e:
        raise RecordingError(p, f"reading Excel files needs {e.name} (a pdrkit dependency): pip install {e.name}") from e
    except Exception:
        return []
    return names if any(n.lower().startswith("metadata") for n in names) else []


def _excel_magic(p: Path) -> bool:
    with open(p, "rb") as fh:
        head = fh.read(8)
    return head == _OLE_MAGIC or head.startswith(b"PK\x03\x04")


def _dialect(p: Path) -> tuple[str, str]:
    lines = first_lines(p, 3)
    header = lines[0] if lines else ""
    unquoted = re.sub(r'"[^"]*"', "", header)
    counts = {sep: unquoted.count(sep) for sep in (",", "\t", ";")}
    sep = max(counts, key=counts.get) if any(counts.values()) else ","
    data = " ".join(lines[1:])
    decimal = "," if sep != "," and re.search(r"\d,\d", data) else "."
    return sep, decimal


def _load_csv(p: Path):
    sep, decimal = _dialect(p)
    df = read_csv(p, p.name, sep=sep, decimal=decimal, quotechar='"', skipinitialspace=True)
    df.columns = [str(c).strip().strip('"') for c in df.columns]
    return df


def _load_excel(p: Path):
    import pandas as pd

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if p.suffix.lower() == ".xls":
                with open(os.devnull, "w") as quiet:
                    sheets = pd.read_excel(p, sheet_name=None, engine_kwargs={"logfile": quiet})
            else:
                sheets = pd.read_excel(p, sheet_name=None)
    except ImportError as e:  # the environment, not the file: pandas names the engine it needs
        raise RecordingError(p, f"cannot read Excel workbooks here: {e}") from e
    except Exception as e:
        raise RecordingError(p, f"cannot read the Excel workbook, it may be truncated or damaged ({type(e).__name__}: {e})") from e
    tables, meta_time, device = [], None, None
    for name, df in sheets.items():
        df.columns = [str(c).strip() for c in df.columns]
        low = name.lower()
        if low == "metadata time":
            meta_time = df
        elif low == "metadata device":
            device = df
        elif not low.startswith("metadata"):
            tables.append((name, df))
    return tables, meta_time, device


def _classify(name: str, df) -> tuple[str, dict]:
    """What a table holds: ``(kind, columns)``; kind in accelerometer, linear_acceleration, gyroscope,
    magnetometer, pressure, location or '' (not a sensor table phyphox reads)."""
    cols = list(df.columns)
    low = [c.lower() for c in cols]
    tcol = next((c for c, lc in zip(cols, low) if lc.startswith("time")), None)
    if tcol is None:
        return "", {}
    if any("latitude" in lc for lc in low):
        return "location", {"t": tcol}
    press = [c for c, lc in zip(cols, low) if lc.startswith("pressure")]
    if press:
        return "pressure", {"t": tcol, "v": [press[0]]}
    axes = {}
    for c, lc in zip(cols, low):
        if lc.startswith("time") or "absolute" in lc:
            continue
        m = _AXIS.search(lc.split("(")[0] + " ")
        if m and m.group(1) not in axes:
            axes[m.group(1)] = c
    if set(axes) != {"x", "y", "z"}:
        return "", {}
    v = [axes["x"], axes["y"], axes["z"]]
    text = " ".join(low) + " " + name.lower()
    unit = unit_from_header(axes["x"]).lower()
    if "gyro" in text or unit in ("rad/s", "deg/s", "°/s"):
        kind = "gyroscope"
    elif "magnet" in text or unit in ("µt", "μt", "ut", "mt"):
        kind = "magnetometer"
    elif "linear" in text or "without g" in text:
        kind = "linear_acceleration"
    elif "acceler" in text or unit in ("m/s^2", "m/s²", "g"):
        kind = "acceleration?"
    else:
        return "", {}
    return kind, {"t": tcol, "v": v}


def _factors(kind: str, c: dict):
    """``(time factor, value factor)`` of a table's columns to seconds and pdrkit's units, or a
    message naming the column and unit pdrkit does not convert."""
    group = "acceleration" if kind in ("acceleration?", "linear_acceleration") else kind
    units = {unit_from_header(col).lower() for col in c["v"]}
    tunit = unit_from_header(c["t"]).lower()
    if tunit not in _UNITS["time"]:
        return f"time column {c['t']!r} in {tunit!r} (expected one of s, ms, us, ns)"
    if len(units) != 1:
        return f"columns {', '.join(map(repr, c['v']))} in different units ({', '.join(sorted(units))})"
    unit = units.pop()
    if unit not in _UNITS[group]:
        known = ", ".join(u for u in _UNITS[group] if u)
        return f"column {c['v'][0]!r} in {unit!r}, which pdrkit does not convert (expected one of {known})"
    return _UNITS["time"][tunit], _UNITS[group][unit]


def _assemble(src: Path, tables, meta_time, device) -> Recording:
    import pandas as pd

    raw: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    gps = None
    notes: list[str] = []
    unconverted: list[str] = []
    for name, df in tables:
        kind, c = _classify(name, df)
        if not kind:
            continue
        if kind == "location":
            t = pd.to_numeric(df[c["t"]], errors="coerce").to_numpy(float)
            gps = _gps(df, t * _UNITS["time"].get(unit_from_header(c["t"]).lower(), 1.0))
            continue
        factors = _factors(kind, c)
        if isinstance(factors, str):
            unconverted.append(f"table {name!r}: {factors}")
            continue
        t = pd.to_numeric(df[c["t"]], errors="coerce").to_numpy(float)
        v = np.column_stack([pd.to_numeric(df[k], errors="coerce").to_numpy(float) for k in c["v"]])
        # A first row of exact zeros is a sensor that has not delivered yet.
        if len(v) and np.all(v[0] == 0):
            t, v = t[1:], v[1:]
        t_factor, v_factor = factors
        if t_factor != 1.0:
            t = t * t_factor
        if v_factor != 1.0:
            v = v * v_factor  # (deg/s: the bits of np.deg2rad, which multiplies by the same pi / 180)
        if kind == "acceleration?":
            # "Acceleration x" is the with-g experiment; an unlabelled X (m/s^2) decides by magnitude.
            labelled = any("acceleration" in k.lower() and "linear" not in k.lower() for k in c["v"])
            kind = "accelerometer" if labelled or median_norm(v[np.isfinite(v).all(axis=1)]) > 4.9 else "linear_acceleration"
        if kind in raw:
            notes.append(f"second {kind} table {name!r} ignored")
            continue
        raw[kind] = (t, v)
    notes.extend(f"left out {u}" for u in unconverted)
    origin = _clock_origin(meta_time)
    if not raw:
        if unconverted:
            raise RecordingError(src, f"no phyphox sensor table in units pdrkit converts: {'; '.join(unconverted)}")
        if gps is not None:
            when = f", recorded {origin.isoformat()}" if origin else ""
            raise RecordingError(src, f"phyphox export holds only Location (GPS){when}, no motion sensor tables")
        raise RecordingError(src, "no phyphox sensor tables (acceleration, gyroscope, magnetic field, pressure, location)")
    if "linear_acceleration" in raw and "accelerometer" not in raw:
        notes.append(
            "only linear acceleration (gravity removed by the phone) was exported and phyphox exports no "
            "gravity: no gravity-inclusive accelerometer stream can be rebuilt"
        )
    metadata = {"notes": notes, "time_zone": "UTC"}
    metadata.update(_device(device))
    return build_recording(raw, gps=gps, source=str(src), format=NAME, clock_origin=origin, metadata=metadata)


def _gps(df, t):
    import pandas as pd

    def col(*keys, avoid="wgs84"):
        for c in df.columns:
            lc = c.lower()
            if any(lc.startswith(k) for k in keys) and avoid not in lc:
                return pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        return None

    g = {
        "t": t,
        "lat_deg": col("latitude"),
        "lon_deg": col("longitude"),
        "alt_m": col("height", "altitude"),
        "speed_mps": col("velocity", "speed"),
        "course_deg": col("direction"),
        "accuracy_m": col("horizontal accuracy"),
    }
    return {k: v for k, v in g.items() if v is not None}


def _clock_origin(meta_time):
    if meta_time is None or not len(meta_time):
        return None
    cols = {str(c).strip().lower(): c for c in meta_time.columns}
    if not {"event", "experiment time", "system time"} <= set(cols):
        return None
    ev = meta_time[cols["event"]].astype(str).str.strip().str.upper()
    starts = meta_time[ev == "START"]
    if not len(starts):
        return None
    row = starts.iloc[0]
    try:
        sys_t = float(str(row[cols["system time"]]).replace(",", "."))
        exp_t = float(str(row[cols["experiment time"]]).replace(",", "."))
    except ValueError:
        return None
    try:  # a cut row (nan) or an absurd system time is no date: no wall-clock start
        return _dt.datetime.fromtimestamp(sys_t, tz=_dt.timezone.utc) - _dt.timedelta(seconds=exp_t)
    except (OverflowError, ValueError, OSError):
        return None


def _device(device) -> dict:
    if device is None or device.shape[1] < 2:
        return {}
    d = {str(k).strip(): str(v).strip() for k, v in zip(device.iloc[:, 0], device.iloc[:, 1])}
    out = {}
    if d.get("deviceModel"):
        out["device"] = " ".join(x for x in (d.get("deviceBrand", ""), d["deviceModel"]) if x)
    if d.get("version"):
        out["app_version"] = d["version"]
    brand = d.get("deviceBrand", "").lower()
    if brand:
        out["platform"] = "ios" if brand == "apple" else "android"
    return out
