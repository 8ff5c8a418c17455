"""HyperIMU (ianovir) CSV files, or a folder of them.

``@`` header lines (app, date, ``Sampling Time: 50ms``, and in old files ``@Sensors: A - B``), then
either a column header ``[timestamp,]<Sensor>.x,<Sensor>.y,<Sensor>.z,...`` (``timestamp`` = unix
ms) or, in old files, headerless rows of three columns per listed sensor.  Without a timestamp
column, sample ``i`` is at ``i * sampling time``.

Sensors by name: accelerometer (m/s^2 with gravity), linear acceleration, gravity, gyroscope
(rad/s), magnetic field (uT), pressure (hPa -> Pa), rotation vector (-> orientation, azimuth
clockwise from magnetic north) or, without it, the legacy orientation sensor (degrees azimuth,
pitch, roll; its roll has the opposite sign to getOrientation's and its pitch/roll ranges differ, so
it is converted as ``(azimuth, pitch, -roll)`` in rad, exact only for small tilts).  Leading all-zero
rows (sensors not yet delivering) are dropped.  A folder holding several HyperIMU files (separate
sessions) is read as its longest file; the others are named in ``metadata["notes"]``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import drop_leading_zero_rows, first_lines, orientation_from_rotation_vector, read_csv, epoch_plus, time_reference

NAME = "hyperimu"


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a HyperIMU CSV file or a folder of them (cheap: reads at most a few kB).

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
        return any(_is_himu(p) for p in path.glob("*.csv"))
    return _is_himu(path)


def _is_himu(p: Path) -> bool:
    if not p.is_file() or p.suffix.lower() not in (".csv", ".txt"):
        return False
    lines = first_lines(p, 2)
    return bool(lines) and lines[0].startswith("@") and "HyperIMU" in lines[0]


def read(path: Path) -> Recording:
    """Read a HyperIMU CSV file or a folder of them.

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
    if path.is_dir():
        files = sorted(p for p in path.glob("*.csv") if _is_himu(p))
        if not files:
            raise RecordingError(path, "no HyperIMU CSV files in the folder")
        sizes = [p.stat().st_size for p in files]
        best = files[int(np.argmax(sizes))]
        rec = _read_file(best)
        others = [p.name for p in files if p != best]
        if others:
            rec.metadata["notes"].append(
                f"folder holds {len(files)} HyperIMU sessions; read the longest, {best.name}; not read: {', '.join(others)}"
            )
        rec.source = str(path)
        return rec
    return _read_file(path)


def _kind(base: str) -> str:
    b = re.sub(r"[^a-z]", "", base.lower())
    if "uncalibrated" in b or "game" in b or "geomagnetic" in b:
        return ""
    for key, kind in (("linear", "linear_acceleration"), ("gravity", "gravity"), ("rotationvector", "rotation_vector"),
                      ("orientation", "legacy_orientation"), ("gyro", "gyroscope"), ("magnet", "magnetometer"),
                      ("acceler", "accelerometer"), ("pressure", "pressure"), ("baromet", "pressure")):
        if key in b:
            return kind
    return ""


def _read_file(path: Path) -> Recording:
    with open(path, "r", encoding="utf-8-sig", errors="replace") as fh:
        lines = fh.read().splitlines()
    at = [ln for ln in lines if ln.startswith("@")]
    body_start = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("@")), None)
    if body_start is None:
        raise RecordingError(path, "HyperIMU file without data rows")
    header_text = " ".join(at)
    m = re.search(r"Sampling\s*Time:\s*([\d.]+)\s*ms", header_text, re.I)
    dt_s = float(m.group(1)) / 1e3 if m else None
    first = lines[body_start]
    has_header = bool(re.search(r"[A-Za-z]", first))
    if has_header:
        df = read_csv(path, path.name, skiprows=body_start, header=0)
        names = [str(c).strip() for c in df.columns]
    else:
        sm = re.search(r"@\s*Sensors:\s*(.*)", header_text)
        sensors = [s.strip() for s in sm.group(1).split(" - ")] if sm else []
        df = read_csv(path, path.name, skiprows=body_start, header=None)
        if not sensors or df.shape[1] != 3 * len(sensors):
            raise RecordingError(path, f"headerless HyperIMU rows have {df.shape[1]} columns; the '@Sensors' line lists {len(sensors)} sensors")
        names = [f"{s}.{ax}" for s in sensors for ax in "xyz"]
    import pandas as pd

    a = np.column_stack([pd.to_numeric(df.iloc[:, i], errors="coerce").to_numpy(float) for i in range(df.shape[1])])
    tcol = next((i for i, n in enumerate(names) if n.lower() in ("timestamp", "time", "t")), None)
    value_cols = [i for i in range(len(names)) if i != tcol]
    t_all, v_all = (a[:, tcol] if tcol is not None else np.arange(len(a), dtype=float)), a[:, value_cols]
    t_all, v_all = drop_leading_zero_rows(t_all, v_all)
    a = a[len(a) - len(t_all):]
    if tcol is not None:
        ref_ms = time_reference(a[:, tcol], per_second=1e3)
        t = (a[:, tcol] - ref_ms) / 1e3
        origin = epoch_plus(ref_ms, "milliseconds")
    elif dt_s:
        t = np.arange(len(a)) * dt_s
        origin = None
    else:
        raise RecordingError(path, "no timestamp column and no 'Sampling Time' in the '@' header: sample times unknown")
    groups: dict[str, dict[str, int]] = {}
    for i, n in enumerate(names):
        if i == tcol:
            continue
        base, _, axis = n.rpartition(".")
        if not base:
            base, axis = n, "x"
        groups.setdefault(base, {})[axis.lower()] = i
    raw = {}
    notes = []
    legacy = None
    for base, axes in groups.items():
        kind = _kind(base)
        if not kind:
            continue
        if kind == "pressure":
            raw["pressure"] = (t, 100.0 * a[:, [axes.get("x", next(iter(axes.values())))]])
            continue
        if not {"x", "y", "z"} <= set(axes):
            continue
        v = a[:, [axes["x"], axes["y"], axes["z"]]]
        if kind == "rotation_vector":
            w = a[:, axes["w"]] if "w" in axes else None
            raw["orientation"] = (t, orientation_from_rotation_vector(v[:, 0], v[:, 1], v[:, 2], w))
        elif kind == "legacy_orientation":
            legacy = (t, np.column_stack([np.deg2rad(v[:, 0]), np.deg2rad(v[:, 1]), -np.deg2rad(v[:, 2])]))
        elif kind not in raw:
            raw[kind] = (t, v)
    if "orientation" not in raw and legacy is not None:
        raw["orientation"] = legacy
        notes.append("orientation from the legacy orientation sensor (pitch/roll exact only for small tilts)")
    if not raw:
        raise RecordingError(path, f"no known sensor columns (found {', '.join(groups) or 'none'})")
    if "accelerometer" not in raw and "linear_acceleration" in raw and "gravity" in raw:
        (tl, lin), (_, grav) = raw["linear_acceleration"], raw["gravity"]
        raw["accelerometer"] = (tl, lin + grav)
        notes.append("accelerometer rebuilt as linear acceleration + gravity")
    metadata = {"platform": "android", "notes": notes,
                "time_zone": "UTC (unix ms)" if tcol is not None else "none (sample index x sampling time)"}
    if "orientation" in raw:
        metadata["orientation_reference"] = "magnetic"
    for ln in at:
        dm = re.search(r"Date:\s*([^,]+)", ln)
        if dm:
            metadata["header_date"] = dm.group(1).strip()
            break
    return build_recording(raw, source=str(path), format=NAME, clock_origin=origin, metadata=metadata)
