"""Oxford step-counter dataset (Oxford-step-counter/DataSet, CC BY 4.0).

* Validation files: headerless CSV ``t_ns, ax, ay, az[, app_steps, foot_switch_steps, hardware_steps]``
  (``t_ns`` = ns since the phone booted; acceleration m/s^2 with gravity; step columns cumulative).
* Optimisation folders: ``accelerometer.csv`` (``t_ns, accuracy, ax, ay, az``), ``stepcounter.csv``
  (``t_ns, foot1, foot2`` foot-switch states on the same clock) and ``metadata.txt`` (sensor name).

Step counts go to ``reference`` as DataFrames with ``t_s`` and cumulative ``steps`` at each change:
``"app_steps"`` (the recording app's own counter), ``"foot_switch_steps"`` (the ground truth; in the
optimisation folders one row per rising edge of either foot switch, with ``foot``) and
``"hardware_steps"`` (the phone's step-counter sensor, omitted when the column is all zero).
Leading all-zero accelerometer rows (sensor not yet delivering) are dropped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..recording import Recording, build_recording
from ._common import drop_leading_zero_rows, first_lines, read_csv, time_reference

NAME = "oxford-step"

_STEP_COLUMNS = {4: "app_steps", 5: "foot_switch_steps", 6: "hardware_steps"}


def _numeric_line(line: str, sep: str = ","):
    parts = [p.strip() for p in line.split(sep)]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        return None
    return parts, vals


def _looks_like_t_ns(token: str) -> bool:
    return token.isdigit() and len(token) >= 9


def sniff(path: Path) -> bool:
    """True when ``path`` looks like an Oxford step-counter CSV file or optimisation folder (cheap:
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
    if path.is_dir():
        acc = path / "accelerometer.csv"
        if not acc.is_file():
            return False
        lines = [ln for ln in first_lines(acc, 3) if ln.strip()]
        parsed = _numeric_line(lines[0]) if lines else None
        return parsed is not None and len(parsed[0]) == 5 and _looks_like_t_ns(parsed[0][0])
    if not path.is_file() or path.suffix.lower() != ".csv":
        return False
    lines = first_lines(path, 2)
    parsed = _numeric_line(lines[0]) if lines else None
    return parsed is not None and len(parsed[0]) in (4, 7) and _looks_like_t_ns(parsed[0][0])


def read(path: Path) -> Recording:
    """Read an Oxford step-counter CSV file or optimisation folder.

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

    reference = {}
    metadata = {"platform": "android", "time_zone": "phone uptime (ns since boot)", "notes": []}
    if path.is_dir():
        acc_path = path / "accelerometer.csv"
        a = _table(acc_path, 5)
        t_ns, v = a[:, 0], a[:, 2:5]
        steps_path = path / "stepcounter.csv"
        if steps_path.is_file() and steps_path.stat().st_size:
            reference["foot_switch_steps"] = _foot_switch_edges(_table(steps_path, 3))
        meta = path / "metadata.txt"
        if meta.is_file():
            metadata["sensor"] = meta.read_text(errors="replace").strip()
    else:
        a = _table(path, None)
        if a.shape[1] not in (4, 7):
            raise RecordingError(path, f"expected 4 or 7 columns (t_ns, ax, ay, az[, 3 step counts]), got {a.shape[1]}")
        t_ns, v = a[:, 0], a[:, 1:4]
        for col, key in _STEP_COLUMNS.items():
            if a.shape[1] > col:
                steps = a[:, col]
                if key == "hardware_steps" and not np.any(steps):
                    metadata["notes"].append("hardware step counter column is all zero (not recorded)")
                    continue
                change = np.r_[True, np.diff(steps) != 0]
                reference[key] = (t_ns[change], steps[change])
    t_ns, v = drop_leading_zero_rows(t_ns, v)
    if not len(t_ns):
        raise RecordingError(path, "no accelerometer samples (all rows are zero)")
    ref_ns = time_reference(t_ns, per_second=1e9)
    rec = build_recording({"accelerometer": ((t_ns - ref_ns) / 1e9, v)}, source=str(path), format=NAME, metadata=metadata)
    off = rec.metadata["clock_offset_s"]
    for key, val in reference.items():
        if isinstance(val, tuple):
            t, steps = val
            rec.reference[key] = pd.DataFrame({"t_s": (t - ref_ns) / 1e9 - off, "steps": steps})
        else:
            val["t_s"] = (val.pop("t_ns") - ref_ns) / 1e9 - off
            rec.reference[key] = pd.DataFrame(val)[["t_s", "steps", "foot"]]
    return rec


def _table(path: Path, ncols):
    df = read_csv(path, path.name, header=None, skip_blank_lines=True)
    try:
        a = df.to_numpy(float)
    except (TypeError, ValueError) as e:
        raise RecordingError(path, f"non-numeric values in a headerless numeric table ({e})") from e
    if ncols is not None and a.shape[1] != ncols:
        raise RecordingError(path, f"expected {ncols} columns, got {a.shape[1]}")
    if not len(a):
        raise RecordingError(path, "no rows")
    return a


def _foot_switch_edges(s: np.ndarray) -> dict:
    """Rising edges of either foot switch as cumulative steps (an initially pressed switch is no step)."""
    t, f1, f2 = s[:, 0], s[:, 1] > 0.5, s[:, 2] > 0.5
    e1 = np.flatnonzero(f1[1:] & ~f1[:-1]) + 1
    e2 = np.flatnonzero(f2[1:] & ~f2[:-1]) + 1
    idx = np.concatenate([e1, e2])
    foot = np.concatenate([np.ones(e1.size, int), np.full(e2.size, 2)])
    order = np.lexsort((foot, t[idx]))
    return {"t_ns": t[idx][order], "steps": np.arange(1, idx.size + 1), "foot": foot[order]}
