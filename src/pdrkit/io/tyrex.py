"""Tyrex attitude benchmark recordings (tyrex-team/benchmarks-attitude-smartphones): a folder of
space-separated ``t x y z`` text files, ``t`` in seconds.

* iOS (``attitude.txt`` / ``description.txt`` present): ``accelerometer.txt`` is CoreMotion's raw
  acceleration in g with the CoreMotion sign (a phone face up reads z = -1), converted to m/s^2 with
  the Android sign: ``a = -9.80665 * a_ios``.  ``gyroscope.txt`` rad/s; ``magnetometer-calibrated.txt``
  (``t x y z accuracy``, uT; the raw ``magnetometer.txt`` is used only without it);
  ``attitude.txt`` ``t w x y z`` quaternion, device to a north-west-up frame whose x axis is magnetic
  north (checked against the tilt-compensated magnetometer heading: 0.2 deg median difference).
* Android (``record.properties``): ``accelerometer.txt`` m/s^2, ``gyroscope-calibrated.txt``,
  ``magnetometer-calibrated.txt`` (uncalibrated ``gyroscope.txt`` / ``magnetometer.txt`` as
  fall-backs), ``rotation-vector.txt`` ``t x y z w accuracy``.
* ``timeAlignment.txt`` (phone-to-motion-capture clock offset, s) goes to
  ``metadata["mocap_time_offset_s"]``; the Qualisys reference itself lives in a separate ``.mat``
  (``../qualisys/<name>.mat``): when it is there, its horizontal positions, put on the recording's
  clock by :func:`pdrkit.io.mocap.load_mocap`, are kept once a second as ``reference["mocap"]``
  (``t_s``, ``x_m``, ``y_m`` in the capture room's frame, not north-aligned).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from .mocap import load_mocap, qualisys_mat_path
from ._common import G0, first_lines, is_number, median_norm, orientation_from_quaternion, read_csv

NAME = "tyrex"


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a Tyrex recording folder (cheap: reads at most a few kB).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if not path.is_dir():
        return False
    acc = path / "accelerometer.txt"
    if not acc.is_file():
        return False
    lines = first_lines(acc, 1)
    parts = lines[0].split() if lines else []
    return len(parts) == 4 and all(is_number(x) for x in parts)


def _table(p: Path, min_cols: int) -> np.ndarray:
    df = read_csv(p, p.name, sep=r"\s+", header=None)
    if df.shape[1] < min_cols:
        raise RecordingError(p, f"expected at least {min_cols} space-separated columns, got {df.shape[1]}")
    try:
        return df.to_numpy(float)
    except (TypeError, ValueError) as e:
        raise RecordingError(p, f"non-numeric values ({e})") from e


def _first(path: Path, *names: str) -> Path | None:
    for n in names:
        p = path / n
        if p.is_file() and p.stat().st_size:
            return p
    return None


def read(path: Path) -> Recording:
    """Read a Tyrex recording folder.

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
    ios = (path / "attitude.txt").is_file() or (path / "description.txt").is_file()
    notes = []
    raw = {}
    a = _table(path / "accelerometer.txt", 4)
    acc = a[:, 1:4]
    if ios:
        scale = G0 if median_norm(acc) < 3.0 else 1.0
        acc = -scale * acc
        notes.append("iOS CoreMotion acceleration" + (" in g" if scale != 1.0 else "") + " converted to m/s^2, Android sign")
    raw["accelerometer"] = (a[:, 0], acc)
    gyro = _first(path, "gyroscope-calibrated.txt", "gyroscope.txt")
    if gyro is not None:
        g = _table(gyro, 4)
        raw["gyroscope"] = (g[:, 0], g[:, 1:4])
    mag = _first(path, "magnetometer-calibrated.txt", "magnetometer.txt")
    if mag is not None:
        m = _table(mag, 4)
        raw["magnetometer"] = (m[:, 0], m[:, 1:4])
        if mag.name == "magnetometer.txt":
            notes.append("only the uncalibrated magnetometer.txt is present")
    att = _first(path, "attitude.txt")
    rv = _first(path, "rotation-vector.txt")
    if att is not None:
        q = _table(att, 5)
        raw["orientation"] = (q[:, 0], orientation_from_quaternion(q[:, 1], q[:, 2], q[:, 3], q[:, 4], frame="NWU"))
    elif rv is not None:
        q = _table(rv, 5)
        raw["orientation"] = (q[:, 0], orientation_from_quaternion(q[:, 4], q[:, 1], q[:, 2], q[:, 3], frame="ENU"))
    metadata = {"platform": "ios" if ios else "android", "notes": notes, "time_zone": "phone clock (s)"}
    if "orientation" in raw:
        metadata["orientation_reference"] = "magnetic"
    align = path / "timeAlignment.txt"
    if align.is_file():
        txt = align.read_text(errors="replace").split()
        if txt and is_number(txt[0]):
            metadata["mocap_time_offset_s"] = float(txt[0])
    props = path / "record.properties"
    if props.is_file():
        kv = dict(ln.split("=", 1) for ln in props.read_text(errors="replace").splitlines() if "=" in ln)
        kv = {k.strip(): v.strip() for k, v in kv.items()}
        metadata["device"] = " ".join(x for x in (kv.get("Manufacturer", ""), kv.get("Model", "")) if x)
    rec = build_recording(raw, source=str(path), format=NAME, metadata=metadata)
    mocap = _mocap_positions(path, rec)
    if mocap is None:
        return rec
    return build_recording(raw, source=str(path), format=NAME, metadata=metadata, reference={"mocap": mocap})


#: Motion-capture positions kept as the recording's reference, per second (the capture runs at
#: 100-200 Hz; a report draws and scores them as reference positions).
MOCAP_REFERENCE_HZ = 1.0


def _mocap_positions(path: Path, rec: Recording):
    """The Qualisys trajectory beside the recording (:func:`pdrkit.io.mocap.load_mocap`, on the
    recording's clock) as a ``t_s, x_m, y_m`` table at :data:`MOCAP_REFERENCE_HZ`, or None."""
    mat = qualisys_mat_path(path)
    if mat is None or rec.gyroscope is None:
        return None
    try:
        ref = load_mocap(mat, rec)
    except RecordingError:
        return None
    keep = np.isfinite(ref.t_s) & np.all(np.isfinite(ref.en_m), axis=1)
    t, en = ref.t_s[keep], ref.en_m[keep]
    if t.size < 2:
        return None
    step = max(1, int(round(1.0 / (MOCAP_REFERENCE_HZ * float(np.median(np.diff(t)))))))
    import pandas as pd  # on first use: sniffing a recording of another format does not import pandas

    return pd.DataFrame({"t_s": t[::step], "x_m": en[::step, 0], "y_m": en[::step, 1]})
