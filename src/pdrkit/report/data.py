"""``report_data.json``: what the report shows beyond a run's other output files (the pedometer
signal, the GPS fixes, the reference positions, the spans without data or without compass, the
integrated distance and the headings), decimated for display only.

:func:`report_data` computes it from a :class:`~pdrkit.pipeline.RunResult`; ``pdrkit report OUT_DIR``
reads it back beside ``summary.json``, ``steps.csv`` and the ``track*.csv`` files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import geo
from ..errors import PdrkitError
from ..gaps import stream_gaps
from ..plots import envelope, mask_runs
from ..plots.limits import coarse_fixes
from ..references import reference_positions

__all__ = ["REPORT_DATA", "SCHEMA", "MAX_DISPLAY_POINTS", "report_data", "write_report_data", "read_report_data"]

REPORT_DATA = "report_data.json"
SCHEMA = "pdrkit-report-data/1"
#: Points per time-series line in the report: about two per pixel column of a wide screen.  The
#: metrics (summary.json, the CSVs) are computed at the full rate; this is for display only.
MAX_DISPLAY_POINTS = 3000
#: Heel and toe strike markers drawn at most (every k-th beyond): an hour is 6,600 steps, 13,000
#: markers that no screen resolves at once and that slow the page.
MAX_DISPLAY_MARKERS = 2000
#: GPS fixes drawn at most (every k-th, and every coarse one): an hour at 1 Hz is 3600 circles.
MAX_DISPLAY_FIXES = 1000
#: Rejection spans closer than this fraction of the recording merge (one band per screen pixel).
_MERGE_FRACTION = 1.0 / 2000.0


def _r(a, decimals: int = 3) -> list:
    """Rounded floats, NaN as None (JSON has no NaN)."""
    a = np.round(np.asarray(a, dtype=float), decimals)
    return [None if not np.isfinite(v) else v for v in a.tolist()]


def _pedometer(res) -> dict | None:
    st = res.steps
    if st is None:
        return None
    t, x = np.asarray(st.signal_t_s, float), np.asarray(st.signal_mps2, float)
    td, xd = envelope(t, x, MAX_DISPLAY_POINTS)
    at = (lambda q: np.interp(q, t, x)) if t.size else (lambda q: np.full(np.size(q), np.nan))
    k = max(1, -(-np.size(st.toe_t_s) // MAX_DISPLAY_MARKERS))
    toe, heel = np.asarray(st.toe_t_s, float), np.asarray(st.heel_t_s, float)
    return {"t_s": _r(td), "signal_mps2": _r(xd, 4), "toe_t_s": _r(toe[::k]), "toe_mps2": _r(at(toe[::k]), 4),
            "heel_t_s": _r(heel[::k]), "heel_mps2": _r(at(heel[::k]), 4), "markers_every": k,
            "toe_count": int(toe.size), "heel_count": int(heel.size)}


def _display_heading(t: np.ndarray, deg: np.ndarray) -> tuple[list, list]:
    """Every k-th sample (headings are smooth), in [0, 360), with a break (None) at each wrap."""
    k = max(1, -(-t.size // MAX_DISPLAY_POINTS))
    t, deg = t[::k], np.mod(deg[::k], 360.0)
    jump = np.flatnonzero(np.abs(np.diff(deg)) > 180.0) + 1
    t = np.insert(t, jump, np.nan)
    deg = np.insert(deg, jump, np.nan)
    return _r(t), _r(deg, 2)


def _headings(h) -> dict | None:
    if h is None:
        return None
    t = np.asarray(h.t_s, float)
    out = {"reference": h.reference, "series": {}}
    for which in ("fused", "magnetometer", "gyroscope", "orientation"):
        arr = getattr(h, f"{which}_rad", None)
        if arr is not None:
            out["series"][which] = dict(zip(("t_s", "deg"), _display_heading(t, np.degrees(arr))))
    return out


def _compass_rejected(h) -> list:
    """[start_s, end_s, reason] of the spans where the fusion did not use the compass."""
    valid = None if h is None else getattr(h, "compass_valid", None)
    if valid is None or not len(valid) or valid.all():
        return []
    t = np.asarray(h.t_s, float)
    gap = (t[-1] - t[0]) * _MERGE_FRACTION
    left = ~np.asarray(valid, bool)
    spans = []
    for reason, mask in (getattr(h, "compass_rejections", None) or {}).items():
        m = left & np.asarray(mask, bool)
        spans += [[a, b, f"compass not used: {reason}"] for a, b in mask_runs(t, m, min_gap=gap).tolist()]
        left &= ~m
    spans += [[a, b, "compass not used: unusable (no north from it)"] for a, b in mask_runs(t, left, min_gap=gap).tolist()]
    return sorted(spans)


def _gps(res, walk_en: np.ndarray) -> dict | None:
    gps = res.recording.gps
    if gps is None or not len(gps):
        return None
    o = res.origin  # without a track (no heading, no steps) the fixes are drawn about the first
    t, e, n, acc = geo.gps_local(gps, (o["lat_deg"], o["lon_deg"], o["alt_m"]) if o else geo.gps_origin(gps))
    coarse = coarse_fixes(acc, walk_en)
    k = max(1, -(-t.size // MAX_DISPLAY_FIXES))
    keep = coarse.copy()
    keep[::k] = True
    return {"t_s": _r(t[keep]), "east_m": _r(e[keep]), "north_m": _r(n[keep]), "lat": _r(gps.lat_deg[keep], 8),
            "lon": _r(gps.lon_deg[keep], 8), "accuracy_m": _r(acc[keep], 2), "coarse": coarse[keep].tolist(),
            "fixes": int(t.size), "shown_every": k}


def _references(res) -> dict | None:
    if not res.tracks:
        return None
    track = res.tracks.get("fused", next(iter(res.tracks.values())))
    ref = reference_positions(res.recording, track, origin=res.origin,
                              heading_reference=getattr(res.heading, "reference", None))
    if ref is None:
        return None
    out = {"label": ref.label, "frame": ref.frame, "t_s": _r(ref.t_s), "east_m": _r(ref.en_m[:, 0]),
           "north_m": _r(ref.en_m[:, 1]), "error_m": _r(ref.error_m, 2), "floor": _r(ref.floor, 0)}
    if ref.anchored_error_m is not None:
        out["anchored_error_m"] = _r(ref.anchored_error_m, 2)
    return out


def report_data(res) -> dict:
    """The JSON-ready content of ``report_data.json`` for one run (schema :data:`SCHEMA`).

    Parameters
    ----------
    res : RunResult

    Returns
    -------
    dict
        ``gaps`` and ``compass_rejected`` (lists of ``[start_s, end_s, reason]``), ``pedometer``,
        ``headings``, ``gps``, ``references``, ``integrated`` (each None when the run has none),
        ``duration_s``.  Times in s since the recording's first sample, angles in degrees.
    """
    walk = np.vstack([tr.en_m for tr in res.tracks.values()]) if res.tracks else np.empty((0, 2))
    integrated = None
    if res.integrated_m is not None and np.size(res.integrated_m):
        ti, di = envelope(res.integrated_t_s, res.integrated_m, MAX_DISPLAY_POINTS)
        integrated = {"t_s": _r(ti), "m": _r(di)}
    return {
        "schema": SCHEMA,
        "duration_s": round(float(res.recording.duration_s), 3),
        "gaps": [[round(g.start_s, 3), round(g.end_s, 3), g.reason] for g in stream_gaps(res.recording)],
        "compass_rejected": [[round(a, 3), round(b, 3), why] for a, b, why in _compass_rejected(res.heading)],
        "pedometer": _pedometer(res),
        "headings": _headings(res.heading),
        "gps": _gps(res, walk),
        "references": _references(res),
        "integrated": integrated,
    }


def write_report_data(res, out_dir) -> Path:
    """Write ``report_data.json`` into ``out_dir``; returns its path.

    Parameters
    ----------
    res : RunResult
        The run (:func:`report_data` makes the content).
    out_dir : str or path-like
        An existing folder; an existing file is overwritten.

    Returns
    -------
    pathlib.Path
    """
    p = Path(out_dir) / REPORT_DATA
    p.write_text(json.dumps(report_data(res), allow_nan=False, separators=(",", ":")), encoding="utf-8")
    return p


def read_report_data(out_dir) -> dict | None:
    """``report_data.json`` of a run folder, or None when the run did not write one.

    Parameters
    ----------
    out_dir : str or path-like
        The run's output folder.

    Returns
    -------
    dict or None

    Raises
    ------
    PdrkitError
        The file is not valid JSON, or not a JSON object of this module's schema.
    """
    p = Path(out_dir) / REPORT_DATA
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise PdrkitError(f"{p}: not a report data file ({e})") from e
    if not isinstance(d, dict) or d.get("schema") != SCHEMA:
        raise PdrkitError(f"{p}: not a report data file of schema {SCHEMA}")
    return d
