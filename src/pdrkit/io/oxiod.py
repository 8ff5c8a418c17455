"""Oxford Inertial Odometry Dataset (OxIOD: Chen, Zhao, Lu, Wang, Markham and Trigoni, "OxIOD: The
Dataset for Deep Inertial Odometry", 2018, http://deepio.cs.ox.ac.uk/): phones held in hand, in a
pocket, a handbag, on a trolley, with a Vicon motion-capture reference.

Layout: ``<mode>/data<k>/raw/`` and ``.../syn/``, each holding ``imu<j>.csv`` and ``vi<j>.csv``
(``hand<j>.csv`` in one trolley folder); ``raw/`` is as recorded (two clocks, precise times),
``syn/`` has the IMU and Vicon rows synchronised one for one (imprecise times).  All files are
headerless CSV.

* ``imu<j>.csv``, 16 columns (iPhone, CoreMotion device motion, about 100 Hz): time; attitude roll,
  pitch, yaw (rad); rotation rate x, y, z (rad/s); gravity x, y, z (g); user acceleration x, y, z
  (g); magnetic field x, y, z (uT).  CoreMotion's accelerations have the opposite sign to Android's
  (at rest face up gravity is z = -1 g), on the same device axes, so ``accelerometer = -9.80665 *
  (gravity + user acceleration)`` (specific force, +9.81 on z face up), ``gravity = -9.80665 *
  gravity`` and ``linear_acceleration = -9.80665 * user acceleration``; the rotation rate (already
  right-handed about the device axes) is the gyroscope and the field the magnetometer, as they are
  (all-zero field columns give no magnetometer, and a note).
* The attitude is not read: CoreMotion's yaw is counter-clockwise in an arbitrary reference frame,
  a heading relative to the start, which the ``orientation`` stream (azimuth clockwise from
  magnetic or true north) cannot hold; ``metadata["notes"]`` says so.
* Nexus 5 files (``multi devices/nexus 5/raw``), 5 columns: time (ms), the Android sensor type
  (1 accelerometer m/s^2 with gravity, 4 gyroscope rad/s, 2 magnetic field uT), x, y, z: already in
  Android's units, axes and signs.  A Nexus 5 file in the 16-column layout is refused: its sign
  convention is not documented.
* Time: in ``raw/``, unix seconds (iPhone, 0.01 s resolution; Nexus 5 ms), so ``start_time`` is
  set (UTC).  A time column that does not resolve the samples (the ``syn/`` files are written with
  a few significant digits: fewer distinct rising times than 90 % of the rows, or a median step
  outside 1-100 ms) is replaced by the row number at the dataset's nominal 100 Hz
  (:data:`NOMINAL_RATE_HZ`), and the notes say so.
* ``vi<j>.csv``, 9 columns: time (unix ns in ``raw/``), frame number, translation x, y, z (m, the
  Vicon room's frame: z up, x and y not north-aligned), rotation quaternion x, y, z, w.  The
  horizontal translation is kept as ``reference["mocap"]`` (``t_s``, ``x_m``, ``y_m``) at
  :data:`MOCAP_REFERENCE_HZ`, as the Tyrex reader keeps its motion capture, so the evaluation
  scores tracks against it after a rigid alignment only (``pdr-truth`` ``reference: "mocap"``).
  Rows with a non-finite or all-zero translation (the target lost) are left out.  In ``syn/`` row
  ``i`` of the Vicon file is at the time of IMU row ``i``; in ``raw/`` the Vicon times are used
  (their unit chosen by magnitude against the IMU's), on a clock the phone's is not synchronised
  with (offsets up to about 0.3 s, 1.7 s in a few running and slow-walking sequences), which the
  notes say; raw Vicon rows whose times (or the IMU's) do not resolve the samples are not placed
  on the phone's clock (no reference, and a note).  Adjacent IMU rows written out of order (a few
  per cent of the raw iPhone 6 rows) are put back in order by the sanity layer.
* A ``data<k>`` folder is read through ``syn/`` (``raw/`` without it, or when ``syn/`` holds a
  Nexus 5 file in the 16-column layout), a ``syn/`` or ``raw/``
  folder as its lowest-numbered ``imu<j>.csv`` with its ``vi<j>.csv``; the other sequences are
  named in the notes (point at an ``imu<j>.csv`` to read another one).  An ``imu<j>.csv`` without
  its Vicon file is read without a reference.  Not read: ``large scale`` (Tango poses, another
  layout).

Sources: the dataset's ReadMe column list (quoted in the public loaders of the IONet/6-DoF inertial
odometry projects, the AHRS package's OxIOD loader and several dataset write-ups), and a public
OxIOD converter's dataset card, which measured the units and signs (unix seconds and nanoseconds in
``raw/``, the specific-force sign by the world-frame gravity, the degraded ``syn/`` times, the
Nexus 5 long format, the clock offsets).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ..sanity import rows_dropped
from ._common import G0, epoch_plus, first_lines, is_number, read_csv, time_reference

NAME = "oxiod"

#: Columns of an iPhone ``imu<j>.csv``, of a Nexus 5 one, and of a ``vi<j>.csv``.
IMU_COLUMNS = 16
NEXUS_COLUMNS = 5
VICON_COLUMNS = 9

#: The dataset's IMU rate, Hz: the times of files whose own times do not resolve the samples.
NOMINAL_RATE_HZ = 100.0

#: Motion-capture positions kept as the reference, per second (as :mod:`pdrkit.io.tyrex`).
MOCAP_REFERENCE_HZ = 1.0

#: Android sensor types of the Nexus 5 long format, and the stream each one is.
_NEXUS_TYPES = {1: "accelerometer", 4: "gyroscope", 2: "magnetometer"}

_IMU_NAME = re.compile(r"^imu(\d+)\.csv$", re.IGNORECASE)
_VICON_NAMES = ("vi{}.csv", "hand{}.csv")
_SUBFOLDERS = ("syn", "raw")


def _fields(path: Path) -> list[str] | None:
    """The first line's comma-separated fields when all are numbers, else None."""
    lines = [ln for ln in first_lines(path, 3) if ln.strip()]
    if not lines:
        return None
    parts = [x.strip() for x in lines[0].split(",")]
    return parts if all(is_number(x) for x in parts) else None


def _is_imu_file(path: Path) -> bool:
    """An ``imu<j>.csv`` with a headerless numeric first line: 16 columns, or 5 whose second is a
    Nexus 5 sensor type, or any number of them beside its Vicon file or in a ``syn``/``raw``
    folder (a damaged OxIOD file, refused by :func:`read` with the reason)."""
    m = _IMU_NAME.match(path.name)
    if m is None or not path.is_file():
        return False
    parts = _fields(path)
    if parts is None:
        return False
    if len(parts) == IMU_COLUMNS or (len(parts) == NEXUS_COLUMNS and float(parts[1]) in _NEXUS_TYPES):
        return True
    return _vicon_path(path) is not None or path.parent.name.lower() in _SUBFOLDERS


def _imu_files(folder: Path) -> list[Path]:
    """The ``imu<j>.csv`` of a folder, by sequence number."""
    files = [p for p in folder.glob("*") if _IMU_NAME.match(p.name) and p.is_file()]
    return sorted(files, key=lambda p: int(_IMU_NAME.match(p.name).group(1)))


def _vicon_path(imu: Path) -> Path | None:
    j = _IMU_NAME.match(imu.name).group(1)
    for pattern in _VICON_NAMES:
        cand = imu.parent / pattern.format(j)
        if cand.is_file():
            return cand
    return None


def _sequence_folder(path: Path) -> Path | None:
    """The folder whose imu files a folder ``path`` is read through: ``syn/``, else ``raw/``, else
    ``path`` itself; None when none holds an OxIOD imu file."""
    for sub in [path / s for s in _SUBFOLDERS] + [path]:
        first = _imu_files(sub)[:1] if sub.is_dir() else []
        if first and _is_imu_file(first[0]) and not _nexus_iphone_layout(first[0]):
            return sub
    return None


def _nexus_iphone_layout(imu: Path) -> bool:
    """A Nexus 5 file in the 16-column iPhone layout (refused: see the module docstring)."""
    return _is_nexus(imu) and len(_fields(imu) or ()) == IMU_COLUMNS


def is_synchronised_sequence(path: Path) -> bool:
    """Whether ``path`` is a ``syn/imu<j>.csv`` with its Vicon file beside it: a sequence whose IMU
    and Vicon rows are synchronised, which carries its own reference (cheap: reads a few kB).

    A Nexus 5 file in the iPhone's 16-column layout is not one (the reader refuses it).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    bool
    """
    path = Path(path)
    return (path.parent.name.lower() == "syn" and _IMU_NAME.match(path.name) is not None and path.is_file()
            and _vicon_path(path) is not None and _is_imu_file(path) and not _nexus_iphone_layout(path))


def companions(path: Path) -> list[Path]:
    """The files :func:`read` takes from beside an ``imu<j>.csv`` (its Vicon file), for copying a
    sequence elsewhere whole; none for anything else.

    Parameters
    ----------
    path : str or path-like
        A recording file.

    Returns
    -------
    list of pathlib.Path
        The Vicon file beside it when ``path`` is an existing ``imu<j>.csv`` that has one,
        else empty.
    """
    path = Path(path)
    if not (path.is_file() and _IMU_NAME.match(path.name)):
        return []
    vicon = _vicon_path(path)
    return [] if vicon is None else [vicon]


def synchronised_sequences(root: Path) -> list[Path]:
    """Every :func:`is_synchronised_sequence` file below ``root``, sorted.

    Parameters
    ----------
    root : str or path-like
        A folder, searched recursively.

    Returns
    -------
    list of pathlib.Path
    """
    return sorted(p for p in Path(root).rglob("*.csv") if _IMU_NAME.match(p.name) and is_synchronised_sequence(p))


def sniff(path: Path) -> bool:
    """True when ``path`` is an OxIOD ``imu<j>.csv`` or a folder of them (``data<k>`` with
    ``syn/``/``raw/``, or one of those); cheap: reads at most a few kB.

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
        return _sequence_folder(path) is not None
    return _is_imu_file(path)


def _is_nexus(path: Path) -> bool:
    return any("nexus" in part.lower() for part in path.parts[-4:-1])


def _numeric_table(path: Path, what: str) -> tuple[np.ndarray, int]:
    """A headerless CSV as floats, and the number of rows with an unparsable cell (dropped); a file
    with such cells in half its rows or more is refused."""
    import pandas as pd

    df = read_csv(path, what, header=None, skip_blank_lines=True)
    if not len(df):
        raise RecordingError(path, f"{what} has no rows")
    if all(pd.api.types.is_numeric_dtype(d) for d in df.dtypes):
        return df.to_numpy(float), 0
    a = df.apply(pd.to_numeric, errors="coerce").to_numpy(float)
    bad = np.isnan(a).any(axis=1) & df.notna().all(axis=1).to_numpy()
    if bad.sum() * 2 >= len(a):
        raise RecordingError(path, f"non-numeric values in {int(bad.sum())} of {len(a)} rows of a headerless numeric table")
    return a[~bad], int(bad.sum())


def _resolves(t: np.ndarray) -> bool:
    """Whether times (s) resolve the samples: at least 90 % of the steps rising, the median one
    within 1-100 ms (10-1000 Hz)."""
    d = np.diff(t[np.isfinite(t)])
    if d.size < 1:
        return False
    step = float(np.median(d))
    return bool(np.count_nonzero(d > 0) >= 0.9 * d.size and 1e-3 <= step <= 0.1)


def _times(t: np.ndarray, notes: list, what: str) -> tuple[np.ndarray, bool]:
    """Seconds on the file's clock, or the row number at :data:`NOMINAL_RATE_HZ` when ``t`` does
    not resolve the samples; the flag says whether the file's own times were used."""
    if _resolves(t):
        return t, True
    notes.append(f"{what}: its time column does not resolve the samples ({np.unique(t).size} distinct "
                 f"value(s) in {t.size} rows); samples placed at the nominal {NOMINAL_RATE_HZ:g} Hz")
    return np.arange(t.size) / NOMINAL_RATE_HZ, False


def _iphone_streams(imu: Path, a: np.ndarray, notes: list) -> dict:
    if a.shape[1] != IMU_COLUMNS:
        raise RecordingError(imu, f"expected {IMU_COLUMNS} columns (OxIOD iPhone layout) or {NEXUS_COLUMNS} "
                                  f"(Nexus 5 layout), got {a.shape[1]}")
    if _is_nexus(imu):
        raise RecordingError(imu, "a Nexus 5 (Android) file in the 16-column iPhone layout: its sign "
                                  "convention is not documented; read the raw/ Nexus 5 file instead")
    t, gravity, user = a[:, 0], a[:, 7:10], a[:, 10:13]
    raw = {
        "accelerometer": (t, -G0 * (gravity + user)),
        "gravity": (t, -G0 * gravity),
        "linear_acceleration": (t, -G0 * user),
        "gyroscope": (t, a[:, 4:7]),
    }
    mag = a[:, 13:16]
    if np.any(mag[np.isfinite(mag)] != 0):
        raw["magnetometer"] = (t, mag)
        _check_sign_by_dip(imu, -gravity, mag, notes)
    else:
        notes.append(f"{imu.name}: the magnetic field columns are all zero (not recorded): no magnetometer")
    notes.append(f"{imu.name}: CoreMotion attitude not read (its yaw is relative to an arbitrary start, "
                 "not north): no orientation stream")
    return raw


def _check_sign_by_dip(imu: Path, up: np.ndarray, mag: np.ndarray, notes: list) -> None:
    """A note when the assumed sign puts 'up' along the magnetic field's vertical component.

    Oxford's field dips about 66 deg below the horizontal (about 44 uT down, 19 uT north), so the
    calibrated field (a physical vector, the same on iOS and Android) must have a negative
    component along the true up; a positive median one means the gravity columns do not hold
    CoreMotion's sign (gravity pointing down) in this file."""
    ok = np.all(np.isfinite(up), axis=1) & np.all(np.isfinite(mag), axis=1)
    n = np.linalg.norm(up[ok], axis=1)
    if ok.sum() < 100 or not np.any(n > 0):
        return
    along = np.einsum("ij,ij->i", up[ok][n > 0] / n[n > 0, None], mag[ok][n > 0])
    if float(np.median(along)) > 10.0:
        notes.append(f"{imu.name}: the magnetic field points {float(np.median(along)):.0f} uT along 'up' "
                     "(Oxford's field points down): the gravity columns may not hold CoreMotion's sign")


#: Units per second of a Nexus 5 time column, tried in this order (the dataset's is ms).
_NEXUS_TIME_UNITS = (1e3, 1e9, 1e6, 1.0)


def _nexus_streams(imu: Path, a: np.ndarray, notes: list | None = None) -> dict:
    raw = {}
    kind = np.round(a[:, 1])
    per_s = 1e3
    for code in _NEXUS_TYPES:  # the unit that gives the first present sensor a 1-100 ms step
        t = a[kind == code, 0]
        if t.size > 2:
            step = float(np.median(np.diff(np.sort(t))))
            fits = [u for u in _NEXUS_TIME_UNITS if 1e-3 <= step / u <= 0.1]
            if fits and fits[0] != 1e3:
                per_s = fits[0]
                if notes is not None:
                    notes.append(f"{imu.name}: time column read as 1/{per_s:g} s (a {step:g}-unit median step), not ms")
            break
    for code, name in _NEXUS_TYPES.items():
        rows = a[kind == code]
        if len(rows):
            raw[name] = (rows[:, 0] / per_s, rows[:, 2:5])
    if not raw:
        raise RecordingError(imu, "Nexus 5 layout without accelerometer (1), gyroscope (4) or magnetic field (2) rows")
    return raw


def read(path: Path) -> Recording:
    """Read an OxIOD ``imu<j>.csv`` (with its ``vi<j>.csv`` when present) or a folder of them.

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
    imu = path
    if path.is_dir():
        folder = _sequence_folder(path)
        files = [p for p in _imu_files(folder) if _is_imu_file(p)]
        imu = files[0]
        if folder.name.lower() == "raw" and (path / "syn").is_dir():
            notes.append("syn/ holds no readable imu file: raw/ read")
        if len(files) > 1:
            notes.append(f"{folder.name}/{imu.name} read; the folder holds {len(files)} sequences "
                         f"({', '.join(p.name for p in files[1:])} not read: point at one to read it)")
    a, bad = _numeric_table(imu, imu.name)
    sanity = (rows_dropped("file", bad, f"{imu.name}: rows with a non-numeric cell"),) if bad else ()
    nexus = a.shape[1] == NEXUS_COLUMNS
    raw = _nexus_streams(imu, a, notes) if nexus else _iphone_streams(imu, a, notes)
    row_t = None
    if not nexus:
        t, own = _times(a[:, 0], notes, imu.name)
        raw = {k: (t, v) for k, (_, v) in raw.items()}
        row_t = t
    else:
        own = True
    ref_s = time_reference(*(t for t, _ in raw.values())) if own else 0.0
    unix = own and 1e8 < ref_s < 4e9  # a date after 1973 (and before 2096): the file's clock is unix time
    raw = {k: (t - ref_s, v) for k, (t, v) in raw.items()}
    metadata = {"platform": "android" if nexus else "ios", "device": "Nexus 5" if nexus else "iPhone",
                "time_zone": "UTC (unix time)" if unix else ("file clock (s)" if own else "none (row number at the nominal rate)"),
                "notes": notes,
                "oxiod_files": [imu.name], "sanity": sanity}
    rec = build_recording(raw, source=str(path), format=NAME, metadata=metadata,
                          clock_origin=epoch_plus(ref_s) if unix else None)
    vicon = _vicon_path(imu)
    if vicon is None:
        notes.append(f"{imu.name}: no vi file beside it: no motion-capture reference")
        return rec
    mocap = _mocap(vicon, imu, None if row_t is None else row_t - ref_s, ref_s, own, notes)
    if mocap is not None:
        rec.reference["mocap"] = mocap.assign(t_s=mocap["t_s"] - rec.metadata["clock_offset_s"])
        rec.metadata["oxiod_files"].append(vicon.name)
    return rec


def _mocap(vicon: Path, imu: Path, row_t, ref_s: float, own: bool, notes: list):
    """The Vicon translation as a ``t_s, x_m, y_m`` table (times on the reader's clock before
    :func:`~pdrkit.recording.build_recording` re-bases them), or None with a note."""
    import pandas as pd

    try:
        v, _ = _numeric_table(vicon, vicon.name)
    except RecordingError as e:
        notes.append(f"{vicon.name}: not read ({e.problem}): no motion-capture reference")
        return None
    if v.shape[1] != VICON_COLUMNS:
        notes.append(f"{vicon.name}: expected {VICON_COLUMNS} columns, got {v.shape[1]}: no motion-capture reference")
        return None
    # syn/ pairs the rows one for one; so does a renamed syn/ folder: unresolved times, equal rows.
    synced = row_t is not None and (imu.parent.name.lower() == "syn" or (not own and len(v) == len(row_t)))
    if synced:
        if abs(len(v) - len(row_t)) > 0.02 * max(len(v), len(row_t)):  # e.g. 200 Hz Vicon rows beside 100 Hz IMU rows
            notes.append(f"{vicon.name}: {len(v)} rows against {imu.name}'s {len(row_t)}: not a row-for-row pair, "
                         "no motion-capture reference")
            return None
        if len(v) != len(row_t):
            notes.append(f"{vicon.name}: {len(v)} rows against {imu.name}'s {len(row_t)}, paired row by row "
                         "over the shorter")
        n = min(len(v), len(row_t))
        t, v = row_t[:n], v[:n]
    else:
        t = _vicon_seconds(v[:, 0], ref_s)
        if not own or not _resolves(t):
            notes.append(f"{vicon.name}: its rows cannot be placed on {imu.name}'s clock (times that do not "
                         "resolve the samples, not a syn/ pair): no motion-capture reference")
            return None
        t = t - ref_s
        notes.append(f"{vicon.name}: raw Vicon clock, not synchronised with the phone's (offsets of "
                     "0.01-0.3 s are usual, 1.7 s in a few sequences); syn/ has both on one clock")
    xy = v[:, 2:4]
    keep = np.isfinite(t) & np.all(np.isfinite(v[:, 2:5]), axis=1) & np.any(v[:, 2:5] != 0, axis=1)
    t, xy = t[keep], xy[keep]
    if t.size < 2:
        notes.append(f"{vicon.name}: fewer than two usable positions: no motion-capture reference")
        return None
    dt = float(np.median(np.diff(t)))
    step = max(1, int(round(1.0 / (MOCAP_REFERENCE_HZ * dt)))) if dt > 0 else 1
    return pd.DataFrame({"t_s": t[::step], "x_m": xy[::step, 0], "y_m": xy[::step, 1]})


def _vicon_seconds(t: np.ndarray, imu_ref_s: float) -> np.ndarray:
    """Vicon times in seconds: the power of 1000 that brings them nearest the IMU's clock."""
    fin = t[np.isfinite(t)]
    med = float(np.median(fin)) if fin.size else 0.0
    scales = (1.0, 1e3, 1e6, 1e9)
    if med <= 0 or imu_ref_s <= 0:
        return t
    best = min(scales, key=lambda s: abs(np.log10(med / s) - np.log10(imu_ref_s)))
    return t / best
