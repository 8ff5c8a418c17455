"""RoNIN sequences (Herath, Yan and Furukawa, "RoNIN: Robust Neural Inertial Navigation in the Wild",
ICRA 2020): a folder ``<subject>_<sequence>/`` (e.g. ``a000_1``) holding ``data.hdf5`` and
``info.json``.  :func:`sniff` accepts the folder or the ``data.hdf5`` file itself.

The layout, units, clock and quaternion order below are taken from the dataset's own README
(``README.txt`` of the data release, "HDF5 data format" and "JSON data description") and from the
authors' loaders and preprocessing in the ``Sachini/ronin`` repository (``source/data_glob_speed.py``,
``source/data_utils.py``, ``source/preprocessing/gen_dataset_v2.py`` and ``compile_dataset_h5.py``):

* ``synced/`` holds the hand-held (IMU) phone's Android sensors resampled by the authors to 200 Hz on
  one time base, ``synced/time`` (the phone's system clock, seconds).  Read, every dataset with one row
  per ``time`` row, Android device axes as the phone gave them (no sign change):
  ``acce`` -> ``accelerometer`` (``TYPE_ACCELEROMETER``, m/s^2 with gravity; the authors' bias and
  scale from ``info.json`` are *not* applied, they are kept in the metadata);
  ``gyro`` -> ``gyroscope`` (``TYPE_GYROSCOPE``, rad/s; ``gyro_uncalib`` only when ``gyro`` is absent);
  ``magnet`` -> ``magnetometer`` (uT); ``grav`` (``gravity`` in the README's listing) -> ``gravity``;
  ``linacce`` -> ``linear_acceleration`` (m/s^2);
  ``rv`` (``TYPE_ROTATION_VECTOR``) -> ``orientation`` (azimuth clockwise from magnetic north, by
  :func:`pdrkit.io._common.orientation_from_quaternion` in the ENU frame;
  ``metadata["orientation_reference"] = "magnetic"``).  The quaternions are stored ``(w, x, y, z)``:
  the preprocessing reorders Android's ``(x, y, z, w)`` and the loaders read them scalar first.
  ``game_rv`` is not read: the game rotation vector has no north (its yaw starts anywhere).
* ``pose/tango_pos`` (one row per ``synced/time`` row, m) is the position of the second phone, a
  Google Tango device worn on the body, from its visual SLAM, in Tango's start-of-service frame:
  gravity-aligned (z up) but **not north-aligned**.  Its horizontal part is kept once a second
  (:data:`REFERENCE_HZ`) as ``reference["tango"]`` (``t_s``, ``x_m``, ``y_m``, ``z_m``), which
  :mod:`pdrkit.evaluation` scores the track against after a rigid alignment only (the truth's
  ``reference`` is ``"tango"``).  A sequence without a pose (unannotated, or the all-zero rows the
  preprocessing writes when the Tango pose is missing) has no reference.  ``tango_ori`` and
  ``ekf_ori`` are not read (the latter "should not be used during testing", says the README).
* ``info.json``: ``start_frame`` marks the end of the pre-calibration and synchronisation (the
  README: "use data from this point forward"); the rows before it are dropped, as the authors'
  loaders do, so ``t_s = 0`` is ``synced/time[start_frame]``.  ``device``, ``date``, ``type``,
  ``length`` and the IMU calibration (``imu_init_gyro_bias``, ``imu_acce_bias``, ``imu_acce_scale``)
  go to the metadata.  Without ``info.json`` every row is read and a note says so.

``raw/`` (each sensor at its own rate, Android nanosecond timestamps, both phones) is not read.
Reading needs ``h5py`` (``pip install 'pdrkit[ronin]'``), imported on first use.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import orientation_from_quaternion, vertical_cosines

NAME = "ronin"

#: The data file of a sequence folder, and its metadata.
DATA_FILE = "data.hdf5"
INFO_FILE = "info.json"

#: The first bytes of an HDF5 file (without a user block).
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

#: Tango positions kept as the recording's reference, per second (as the Tyrex motion capture).
REFERENCE_HZ = 1.0

#: ``synced/`` datasets read as 3-axis streams: stream name -> dataset names, the first present wins.
_VECTORS = {
    "accelerometer": ("acce",),
    "gyroscope": ("gyro", "gyro_uncalib"),
    "magnetometer": ("magnet",),
    "gravity": ("grav", "gravity"),
    "linear_acceleration": ("linacce",),
}

#: The info.json fields kept in the metadata (prefixed ``ronin_`` when not one of the usual keys).
_INFO_KEYS = ("date", "type", "length", "start_frame", "imu_init_gyro_bias", "imu_acce_bias", "imu_acce_scale")


def _data_file(path: Path) -> Path:
    return path / DATA_FILE if path.is_dir() else path


def sniff(path: Path) -> bool:
    """True for a folder holding ``data.hdf5`` or for an HDF5 file named ``*.hdf5``/``*.h5`` (reads
    8 bytes); a file named ``data.hdf5`` is claimed whatever it holds, so that a damaged one is
    reported as such.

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
        return (path / DATA_FILE).is_file()
    if not path.is_file():
        return False
    if path.name == DATA_FILE:
        return True
    if path.suffix.lower() not in (".hdf5", ".h5"):
        return False
    with open(path, "rb") as fh:
        return fh.read(8) == HDF5_SIGNATURE


def _h5py():
    try:
        import h5py  # documented lazy heavy optional import: only RoNIN files need it
    except ImportError:
        return None
    return h5py


def _info(path: Path, notes: list) -> dict:
    """``info.json`` beside the data file as a dict ({} with a note when it is absent)."""
    p = path.parent / INFO_FILE if not path.is_dir() else path / INFO_FILE
    if not p.is_file():
        notes.append(f"no {INFO_FILE}: every synced row read (start_frame unknown)")
        return {}
    try:
        info = json.loads(p.read_text(encoding="utf-8", errors="replace"))
    except (OSError, ValueError) as e:
        raise RecordingError(p, f"not valid JSON ({str(e).splitlines()[0]})") from e
    if not isinstance(info, dict):
        raise RecordingError(p, "must be a JSON object")
    return info


def _array(f, key: str, hdf: Path, rows: int | None, cols: int) -> np.ndarray:
    """Dataset ``key`` as a float array of shape (rows, cols); a RecordingError when it is not one."""
    try:
        a = np.asarray(f[key][()], dtype=float)
    except (TypeError, ValueError) as e:
        raise RecordingError(hdf, f"{key} is not numeric ({e})") from e
    if cols == 1:
        a = a.reshape(-1) if a.ndim == 2 and a.shape[1] == 1 else a
        if a.ndim != 1:
            raise RecordingError(hdf, f"{key} has shape {a.shape}, expected one column")
    elif a.ndim != 2 or a.shape[1] != cols:
        raise RecordingError(hdf, f"{key} has shape {a.shape}, expected (n, {cols})")
    if rows is not None and a.shape[0] != rows:
        raise RecordingError(hdf, f"{key} has {a.shape[0]} rows but synced/time has {rows}")
    return a


def _start_frame(info: dict, n: int, notes: list) -> int:
    sf = info.get("start_frame", 0)
    if (isinstance(sf, bool) or not isinstance(sf, (int, float)) or not np.isfinite(sf) or sf != int(sf)
            or not 0 <= int(sf) < n):  # json.loads accepts NaN and Infinity
        notes.append(f"{INFO_FILE} start_frame {sf!r} is not a frame of the {n} synced rows: every row read")
        return 0
    if sf:
        notes.append(f"the {int(sf)} rows before {INFO_FILE} start_frame (pre-calibration and synchronisation) dropped")
    return int(sf)


def _synced(f, hdf: Path, notes: list) -> tuple[np.ndarray, dict, bool]:
    """``synced/time`` and the raw streams (on its clock), and whether ``rv`` gave the orientation."""
    if "synced" not in f or not hasattr(f["synced"], "keys"):
        raise RecordingError(hdf, "no 'synced' group (a RoNIN data.hdf5 holds synced/time, synced/acce, ...)")
    g = f["synced"]
    if "time" not in g:
        raise RecordingError(hdf, "no synced/time dataset")
    t = _array(f, "synced/time", hdf, None, 1)
    raw = {}
    for name, keys in _VECTORS.items():
        key = next((k for k in keys if k in g), None)
        if key is None:
            continue
        raw[name] = (t, _array(f, f"synced/{key}", hdf, t.size, 3))
        if key != keys[0]:
            notes.append(f"{name}: only synced/{key} present, read instead of synced/{keys[0]}")
    has_rv = "rv" in g
    if has_rv:
        q = _array(f, "synced/rv", hdf, t.size, 4)
        raw["orientation"] = (t, orientation_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3], frame="ENU"))
        up = raw.get("gravity", raw.get("accelerometer", (None, None)))[1]
        if up is not None:
            _check_rv_order(q, up, notes)
    if "game_rv" in g:
        notes.append("synced/game_rv not read: the game rotation vector has no north")
    if not raw:
        raise RecordingError(hdf, "synced holds none of acce, gyro, gyro_uncalib, magnet, grav, gravity, linacce, rv")
    return t, raw, has_rv


def _check_rv_order(q: np.ndarray, up_device: np.ndarray, notes: list) -> None:
    """A note when ``rv`` read (w, x, y, z) does not put the measured gravity (or accelerometer)
    direction on the world vertical, while read (x, y, z, w) it does: the quaternion order the
    reader assumes (from the authors' preprocessing) would then be wrong for this file."""
    def tilt_deg(w, x, y, z):
        cos = vertical_cosines(w, x, y, z, up_device)
        return float(np.degrees(np.arccos(np.clip(np.nanmedian(cos), -1.0, 1.0))))

    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-nan rows
        wxyz, xyzw = tilt_deg(*q.T), tilt_deg(q[:, 3], q[:, 0], q[:, 1], q[:, 2])
    if np.isfinite(wxyz) and wxyz > 20.0 and np.isfinite(xyzw) and xyzw < 10.0:
        notes.append(f"synced/rv read (w, x, y, z) tilts the measured gravity {wxyz:.0f} deg off the vertical, "
                     f"read (x, y, z, w) {xyzw:.0f} deg: its component order may be (x, y, z, w)")


def _tango(f, hdf: Path, n: int, notes: list) -> np.ndarray | None:
    """``pose/tango_pos`` (n, 3), or None with a note when the sequence has no usable Tango pose."""
    if "pose" not in f or not hasattr(f["pose"], "keys") or "tango_pos" not in f["pose"]:
        notes.append("no pose/tango_pos: no reference trajectory")
        return None
    try:
        pos = _array(f, "pose/tango_pos", hdf, n, 3)
    except RecordingError as e:
        notes.append(f"pose/tango_pos not used: {e.problem}")
        return None
    if not np.any(np.isfinite(pos) & (pos != 0)):
        notes.append("pose/tango_pos is all zero (no Tango pose recorded): no reference trajectory")
        return None
    return pos


def _reference(t: np.ndarray, pos: np.ndarray, t0: float):
    """The Tango positions at :data:`REFERENCE_HZ` as a ``t_s, x_m, y_m, z_m`` table on ``t_s``."""
    import pandas as pd

    ok = np.isfinite(t) & np.all(np.isfinite(pos), axis=1)
    t, pos = t[ok], pos[ok]
    if t.size < 2:
        return None
    dt = float(np.median(np.diff(t)))
    step = max(1, int(round(1.0 / (REFERENCE_HZ * dt)))) if dt > 0 else 1
    keep = np.arange(0, t.size, step)
    return pd.DataFrame({"t_s": t[keep] - t0, "x_m": pos[keep, 0], "y_m": pos[keep, 1], "z_m": pos[keep, 2]})


def read(path: Path) -> Recording:
    """Read a RoNIN sequence (its folder, or its ``data.hdf5``).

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
    hdf = _data_file(path)
    h5py = _h5py()
    if h5py is None:
        raise RecordingError(hdf, "reading RoNIN data.hdf5 needs h5py: pip install 'pdrkit[ronin]'")
    notes: list = []
    info = _info(path, notes)
    try:
        f = h5py.File(hdf, "r")
    except OSError as e:
        raise RecordingError(hdf, f"not a readable HDF5 file ({str(e).splitlines()[0]})") from e
    with f:
        t, raw, has_rv = _synced(f, hdf, notes)
        pos = _tango(f, hdf, t.size, notes)
    k = _start_frame(info, t.size, notes) if info else 0
    if k:
        t = t[k:]
        raw = {name: (t, v[k:]) for name, (_, v) in raw.items()}
        pos = None if pos is None else pos[k:]
    metadata = {"platform": "android", "notes": notes, "time_zone": "phone system clock (s)"}
    if has_rv:
        metadata["orientation_reference"] = "magnetic"
    if info.get("device"):
        metadata["device"] = str(info["device"])
    for key in _INFO_KEYS:
        if key in info:
            metadata[f"ronin_{key}"] = info[key]
    rec = build_recording(raw, source=str(path), format=NAME, metadata=metadata)
    if pos is not None:
        ref = _reference(t, pos, float(rec.metadata["clock_offset_s"]))
        if ref is not None:
            rec.reference["tango"] = ref
    return rec
