"""Reference positions a recording carries (GetSensorData ``POSI`` landmarks, Microsoft indoor
waypoints, HCU Hamburg UTM waypoints, Tyrex motion capture, RoNIN Tango track) placed in a run's track frame, with the track's error at each.

Which frame, and so which error, depends on what the reference and the heading allow:

- ``"as is"``: latitude/longitude references and a geo-referenced track with a true or magnetic
  heading: both converted about the run's origin; the error is the plain distance.
- ``"anchored"``: north-aligned references (lat/lon or UTM) without a geo-referenced track: the
  references are shifted so the first one lies where the track is at its time.
- ``"aligned"``: a map frame that is not north-aligned (``x_m, y_m``), or a heading relative to the
  start: the references are moved by the best rigid 2-D transform onto the track at their times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geo, metrics
from .path import Track

__all__ = ["ReferencePositions", "reference_positions"]


@dataclass(frozen=True)
class ReferencePositions:
    """Reference positions in a track's local frame.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Times, seconds since the recording's first sample.
    en_m : ndarray, shape (n, 2)
        Positions (east, north) in the track's frame, metres.
    error_m : ndarray, shape (n,)
        Distance from the track's position at ``t_s``, metres.
    floor : ndarray, shape (n,)
        Floor numbers (nan when not given).
    label : str
        What they are (``"landmarks"``, ``"waypoints"``).
    frame : {"as is", "anchored", "aligned"}
        How they were placed (module docstring).
    anchored_error_m : ndarray, shape (n,) or None
        With ``frame == "as is"``: the errors once the references are shifted so the first lies where
        the track is at its time (the track started at the first reference, where ``pdrkit
        evaluate`` starts it too, which also restarts the dead reckoning there: close, not equal; the
        as-is errors also hold the geo-referenced start's own error, the first GPS fix's).  None for the other frames, whose errors already are of that kind or aligned.
    """

    t_s: np.ndarray
    en_m: np.ndarray
    error_m: np.ndarray
    floor: np.ndarray
    label: str
    frame: str
    anchored_error_m: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_s.size)


def _raw(rec):
    """(label, t_s, kind, a, b, floor) of the first reference table the recording has."""
    for key in ("landmarks", "waypoints", "mocap", "tango"):
        df = rec.reference.get(key)
        if df is None or not hasattr(df, "columns") or not len(df) or "t_s" not in df.columns:
            continue
        floor = df["floor"].to_numpy(float) if "floor" in df.columns else np.full(len(df), np.nan)
        t = df["t_s"].to_numpy(float)
        for kind, (ca, cb) in (("geodetic", ("lat_deg", "lon_deg")), ("utm", ("utm_east_m", "utm_north_m")),
                               ("map", ("x_m", "y_m"))):
            if ca in df.columns and cb in df.columns:
                return key, t, kind, df[ca].to_numpy(float), df[cb].to_numpy(float), floor
    return None


def reference_positions(rec, track: Track, *, origin: dict | None = None,
                        heading_reference: str | None = None) -> ReferencePositions | None:
    """The recording's reference positions in the frame of ``track`` (None when it has none).

    Parameters
    ----------
    rec : Recording
    track : Track
        The track to compare with (normally the fused one), local east/north metres.
    origin : dict or None
        The run's origin (``lat_deg``, ``lon_deg``, ``alt_m``) when the track is geo-referenced.
    heading_reference : {"true", "magnetic", "relative"} or None

    Returns
    -------
    ReferencePositions or None
    """
    raw = _raw(rec)
    if raw is None:
        return None
    label, t, kind, a, b, floor = raw
    ok = np.isfinite(t) & np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return None
    t, a, b, floor = t[ok], a[ok], b[ok], floor[ok]
    at = track.position_at(t)
    north = heading_reference in ("true", "magnetic")
    if kind == "geodetic":
        lat0, lon0 = (origin["lat_deg"], origin["lon_deg"]) if origin and north else (a[0], b[0])
        e, n, _ = geo.geodetic2local(a, b, None, lat0, lon0, 0.0)
        en = np.column_stack([e, n])
        frame = "as is" if origin and north else "anchored"
    else:
        en = np.column_stack([a - a[0], b - b[0]])
        frame = "anchored"
    if kind == "map" or not north:
        _, _, en = metrics.rigid_align_2d(en, at)
        frame = "aligned"
    elif frame == "anchored":
        en = en - en[0] + at[0]
    err = np.hypot(*(at - en).T)
    anchored = np.hypot(*(at - (en - en[0] + at[0])).T) if frame == "as is" else None
    return ReferencePositions(t_s=t, en_m=en, error_m=err, floor=floor, label=label, frame=frame,
                              anchored_error_m=anchored)
