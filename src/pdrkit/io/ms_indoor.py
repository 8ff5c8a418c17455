"""Microsoft Indoor Location Competition 2020 logs: tab-separated ``unix_ms TYPE_* values`` lines.

Read: ``TYPE_ACCELEROMETER`` (m/s^2 with gravity), ``TYPE_GYROSCOPE`` (rad/s), ``TYPE_MAGNETIC_FIELD``
(uT), ``TYPE_ROTATION_VECTOR`` (x, y, z of Android's rotation vector -> orientation, azimuth clockwise
from magnetic north), and the surveyor's ``TYPE_WAYPOINT x y`` -> ``reference["waypoints"]``
(DataFrame ``t_s, x_m, y_m``: floor-map metres, a frame that is not north-aligned).  The
``*_UNCALIBRATED`` variants are used only when the calibrated line type is absent (first three
values, bias not removed).  WiFi/iBeacon lines are skipped.  ``#`` header lines give the site and
floor.  The first column (unix ms) is the clock; ``t_s = 0`` at the first motion sample.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import head_text, orientation_from_rotation_vector, parse_block, read_text, epoch_plus, time_reference

NAME = "ms-indoor-2020"

_STREAMS = {
    "accelerometer": ("TYPE_ACCELEROMETER", "TYPE_ACCELEROMETER_UNCALIBRATED"),
    "gyroscope": ("TYPE_GYROSCOPE", "TYPE_GYROSCOPE_UNCALIBRATED"),
    "magnetometer": ("TYPE_MAGNETIC_FIELD", "TYPE_MAGNETIC_FIELD_UNCALIBRATED"),
}


def sniff(path: Path) -> bool:
    """True when ``path`` looks like a Microsoft indoor 2020 log (cheap: reads at most a few kB).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if not path.is_file():
        return False
    head = head_text(path, 8192)
    return bool(re.search(r"^\d{10,13}\tTYPE_[A-Z_]+\t", head, re.M)) or (
        head.startswith("#\tstartTime:") and "TYPE_" in head
    )


def _block(text: str, kind: str, nvalues: int) -> np.ndarray:
    """Rows ``(t_ms, v1..vn)`` of one line type, shape (m, 1 + nvalues); short rows padded with nan."""
    lines = re.findall(rf"^[^\t\n]*\t{kind}\t[^\n]*$", text, re.M)
    return parse_block(lines, "\t", [0] + list(range(2, 2 + nvalues)), 2 + nvalues + 8)


def read(path: Path) -> Recording:
    """Read a Microsoft indoor 2020 log.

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

    text = read_text(path)
    notes = []
    raw = {}
    ref_ms = None
    blocks = {}
    for name, kinds in _STREAMS.items():
        for kind in kinds:
            b = _block(text, kind, 3)
            if len(b):
                if kind.endswith("UNCALIBRATED"):
                    notes.append(f"{name}: only {kind} in the log, raw values used")
                blocks[name] = b
                break
    rv = _block(text, "TYPE_ROTATION_VECTOR", 3)
    if len(rv):
        blocks["orientation"] = rv
    if not blocks:
        raise RecordingError(path, "no TYPE_ACCELEROMETER, TYPE_GYROSCOPE, TYPE_MAGNETIC_FIELD or TYPE_ROTATION_VECTOR lines")
    ref_ms = time_reference(*(b[:, 0] for b in blocks.values()), per_second=1e3)
    for name, b in blocks.items():
        t = (b[:, 0] - ref_ms) / 1e3
        if name == "orientation":
            raw[name] = (t, orientation_from_rotation_vector(b[:, 1], b[:, 2], b[:, 3]))
        else:
            raw[name] = (t, b[:, 1:4])
    header = _header(text)
    metadata = {
        "notes": notes,
        "orientation_reference": "magnetic",
        "platform": "android",
        "time_zone": "UTC (unix ms)",
        "site": header.get("SiteName", header.get("SiteID", "")),
        "floor": header.get("FloorName", ""),
        "device": " ".join(x for x in (header.get("Brand", ""), header.get("Model", "")) if x),
    }
    rec = build_recording(raw, source=str(path), format=NAME, metadata=metadata,
                          clock_origin=epoch_plus(ref_ms, "milliseconds"))
    wp = _block(text, "TYPE_WAYPOINT", 2)
    if len(wp):
        off = rec.metadata["clock_offset_s"]
        rec.reference["waypoints"] = pd.DataFrame({"t_s": (wp[:, 0] - ref_ms) / 1e3 - off, "x_m": wp[:, 1], "y_m": wp[:, 2]})
    return rec


def _header(text: str) -> dict:
    """``key:value`` pairs of the ``#`` header lines (the first type/name lines describe sensors)."""
    out = {}
    for ln in text[:8000].splitlines():
        if not ln.startswith("#"):
            continue
        for part in ln.split("\t")[1:]:
            k, sep, v = part.partition(":")
            if sep and k and k not in out:
                out[k.strip()] = v.strip()
    return out
