"""HCU Hamburg IPIN 2021 recordings (Hossein-Shoushtari/IPIN21Data): a folder of space-separated files.

``acc.csv`` (m/s^2 with gravity), ``gyr.csv`` (rad/s), ``mag.csv`` (uT): ``t_ms x y z``;
``bar.csv``: ``t_ms hPa`` -> ``pressure`` in Pa; ``ref.csv``: ``t_ms utm_east utm_north height``
reference points -> ``reference["waypoints"]`` (DataFrame ``t_s, utm_east_m, utm_north_m, height_m``;
the file does not state the UTM zone).  ``t_ms`` is unix milliseconds (written as floats).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import first_lines, is_number, read_csv, epoch_plus, time_reference

NAME = "hcu-hamburg"

_FILES = {"acc.csv": ("accelerometer", 3), "gyr.csv": ("gyroscope", 3), "mag.csv": ("magnetometer", 3), "bar.csv": ("pressure", 1)}


def sniff(path: Path) -> bool:
    """True when ``path`` looks like an HCU Hamburg recording folder (cheap: reads at most a few kB).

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
    for name in ("acc.csv", "gyr.csv"):
        p = path / name
        if p.is_file():
            lines = first_lines(p, 1)
            parts = lines[0].split() if lines else []
            return len(parts) == 4 and all(is_number(x) for x in parts) and float(parts[0]) > 1e11
    return False


def _table(p: Path, ncols: int) -> np.ndarray:
    df = read_csv(p, p.name, sep=r"\s+", header=None)
    if df.shape[1] != ncols:
        raise RecordingError(p, f"expected {ncols} space-separated columns, got {df.shape[1]}")
    try:
        return df.to_numpy(float)
    except (TypeError, ValueError) as e:
        raise RecordingError(p, f"non-numeric values ({e})") from e


def read(path: Path) -> Recording:
    """Read an HCU Hamburg recording folder.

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

    tables = {}
    for fname, (name, k) in _FILES.items():
        p = path / fname
        if p.is_file() and p.stat().st_size:
            tables[name] = _table(p, 1 + k)
    if not tables:
        raise RecordingError(path, "no acc.csv, gyr.csv, mag.csv or bar.csv with samples")
    ref_ms = time_reference(*(a[:, 0] for a in tables.values()), per_second=1e3)
    raw = {}
    for name, a in tables.items():
        v = a[:, 1:] * (100.0 if name == "pressure" else 1.0)
        raw[name] = ((a[:, 0] - ref_ms) / 1e3, v)
    rec = build_recording(
        raw, source=str(path), format=NAME,
        clock_origin=epoch_plus(ref_ms, "milliseconds"),
        metadata={"platform": "android", "time_zone": "UTC (unix ms)", "notes": []},
    )
    ref = path / "ref.csv"
    if ref.is_file() and ref.stat().st_size:
        w = _table(ref, 4)
        off = rec.metadata["clock_offset_s"]
        rec.reference["waypoints"] = pd.DataFrame({
            "t_s": (w[:, 0] - ref_ms) / 1e3 - off,
            "utm_east_m": w[:, 1],
            "utm_north_m": w[:, 2],
            "height_m": w[:, 3],
        })
    return rec
