"""IPIN 2019 XML logs: ``<data>`` with ``<a>`` (accelerometer, m/s^2 with gravity), ``<g>`` (gyroscope,
rad/s) and ``<m>`` (magnetometer, uT) elements ``t="unix ms" x= y= z= st="sensor ns"``; ``<wr>``
WiFi scans are skipped.

Clock: ``t`` is the time the app received a sample: ms resolution and bursts (in the corpus file
thousands of samples share one ``t``, delivered up to 85 s late).  ``st`` (the Android event
timestamp, ns) is the capture time, so sample times are ``st + c`` with one offset ``c`` (see
``_common.sensor_clock_offset``: the low end of ``t - st``), when every stream has ``st`` on most
of its elements (damaged ``st`` values are then repaired by :mod:`pdrkit.sanity`); otherwise ``t``.  The truth
sidecar counts from the first sample's ``t``; our base differs from it by
``metadata["truth_base_offset_s"]`` (a few ms).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import head_text, sensor_clock_offset, epoch_plus, time_reference

NAME = "ipin2019-xml"

_TAGS = {"a": "accelerometer", "g": "gyroscope", "m": "magnetometer"}


def sniff(path: Path) -> bool:
    """True when ``path`` looks like an IPIN 2019 XML log (cheap: reads at most a few kB).

    Parameters
    ----------
    path : pathlib.Path
        A file or folder (:func:`pdrkit.io.read` extracts a zip first).

    Returns
    -------
    bool
        Whether this reader claims ``path``.
    """
    if not path.is_file() or path.suffix.lower() not in (".xml", ""):
        return False
    head = head_text(path, 2048).lstrip()
    if head.startswith("<?xml"):
        head = head[head.find("?>") + 2:].lstrip()
    return head.startswith("<data") and any(f"<{t} t=" in head for t in _TAGS)


def read(path: Path) -> Recording:
    """Read an IPIN 2019 XML log.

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

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RecordingError(path, f"malformed or truncated XML log ({e})") from e
    except OSError as e:
        raise RecordingError(path, f"cannot read the file ({e})") from e
    data = {}
    for tag, name in _TAGS.items():
        rows = [(e.get("t"), e.get("st"), e.get("x"), e.get("y"), e.get("z")) for e in root.iter(tag)]
        if rows:
            data[name] = pd.DataFrame(rows).apply(pd.to_numeric, errors="coerce").to_numpy(float)
    if not data:
        raise RecordingError(path, "XML log without <a>, <g> or <m> sensor elements")
    first_t = time_reference(*(a[:, 0] for a in data.values()), per_second=1e3) / 1e3
    # st is the clock when the file has it; a damaged st (a jump, an outlier, a cell lost) is
    # repaired by the sanity layer like any stream's times, never replaced by the bursty t.
    use_st = all(np.isfinite(a[:, 1]).mean() > 0.5 for a in data.values())
    offset = 0.0
    if use_st:
        offset = sensor_clock_offset([a[:, 0] / 1e3 for a in data.values()], [a[:, 1] / 1e9 for a in data.values()])
    ref = first_t
    raw = {}
    for name, a in data.items():
        t = (a[:, 1] / 1e9 + offset - ref) if use_st else (a[:, 0] / 1e3 - ref)
        raw[name] = (t, a[:, 2:5])
    notes = [] if use_st else ["sensor timestamps (st) missing: the t attribute is the clock"]
    metadata = {"notes": notes, "device": root.get("phone", ""), "building": root.get("building", ""),
                "time_zone": "UTC (unix ms)", "platform": "android"}
    rec = build_recording(raw, source=str(path), format=NAME, metadata=metadata,
                          clock_origin=epoch_plus(ref))
    rec.metadata["truth_base_offset_s"] = -rec.metadata["clock_offset_s"]
    return rec

