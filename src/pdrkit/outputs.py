"""Every file of a run: ``summary.json``, ``steps.csv``, ``heading.csv``, the track CSVs, GeoJSON
(RFC 7946) and GPX 1.1 (standard library only), and the figures (through :mod:`pdrkit.plots`).

:func:`write_outputs` writes the files of the CLI contract for a :class:`pdrkit.pipeline.RunResult`;
:func:`write_track_csv`, :func:`write_geojson` and :func:`write_gpx` write one track file each.
GeoJSON and GPX need geodetic coordinates: tracks (local east/north metres) are converted about the
origin ``(lat0, lon0, alt0)`` they were computed in, normally the first GPS fix.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
from pathlib import Path
from typing import Mapping

import numpy as np

from ._fastcsv import format_rows, frame_to_csv, write_csv
from .angles import degrees_0_360
from .arrays import json_values
from .errors import PdrkitError
from .geo import local2geodetic
from .heading import HEADING_SOURCES
from .path import Track
from .plots import figures_for
from .step_length import METHODS

__all__ = ["write_outputs", "write_path_outputs", "write_steps_csv", "write_heading_csv", "write_track_csv",
           "write_geojson", "write_gpx", "OUTPUT_NAMES", "GPX_NS"]

GPX_NS = "http://www.topografix.com/GPX/1/1"
_LATLON_DECIMALS = 8  # 1e-8 degree is about 1 mm: finer than any track here


def _check_track(track, name: str = "track") -> Track:
    if not isinstance(track, Track):
        raise PdrkitError(f"'{name}' must be a Track, got {type(track).__name__}")
    return track


def _tracks(tracks) -> dict[str, Track]:
    if isinstance(tracks, Track):
        return {"track": tracks}
    if not isinstance(tracks, Mapping) or not tracks:
        raise PdrkitError("'tracks' must be a Track or a non-empty mapping of name to Track")
    return {str(k): _check_track(v, f"tracks[{k!r}]") for k, v in tracks.items()}


def _latlon(track: Track, lat0, lon0, alt0):
    lat, lon, _ = local2geodetic(track.east_m, track.north_m, None, lat0, lon0, alt0)
    return lat, (lon + 180.0) % 360.0 - 180.0


def write_track_csv(path, track: Track, lat=None, lon=None, *, columns=None) -> Path:
    """Write ``t_s, east_m, north_m`` (and ``lat, lon`` when given, then ``columns``) to a CSV file.

    Parameters
    ----------
    path : str or Path
    track : Track
    lat, lon : array_like, shape (n,), or None
        Geodetic position of each row, degrees (both or neither); see
        :func:`pdrkit.geo.local2geodetic`.
    columns : dict of str to array_like, optional
        More columns, one value per row, appended in order: integer arrays as integers, others
        with 3 decimals (``up_m``, ``floor`` of :mod:`pdrkit.floors`).

    Returns
    -------
    Path
    """
    track = _check_track(track)
    if (lat is None) != (lon is None):
        raise PdrkitError("write_track_csv: give both 'lat' and 'lon' or neither")
    geo = lat is not None
    if geo:
        lat = np.asarray(lat, dtype=float).reshape(-1)
        lon = np.asarray(lon, dtype=float).reshape(-1)
        if lat.size != len(track) or lon.size != len(track):
            raise PdrkitError(
                f"'lat' and 'lon' must have one value per track row ({len(track)}); got {lat.size} and {lon.size}"
            )
    cols = [track.t_s, track.east_m, track.north_m]
    fmt = ["%.3f", "%.3f", "%.3f"]
    header = "t_s,east_m,north_m"
    if geo:
        cols += [lat, lon]
        fmt += [f"%.{_LATLON_DECIMALS}f"] * 2
        header += ",lat,lon"
    for name, v in (columns or {}).items():
        v = np.asarray(v).reshape(-1)
        if v.size != len(track):
            raise PdrkitError(f"write_track_csv: column {name!r} must have one value per track row ({len(track)}); got {v.size}")
        cols.append(v.astype(float))
        fmt.append("%d" if np.issubdtype(v.dtype, np.integer) else "%.3f")
        header += f",{name}"
    path = Path(path)
    table = np.column_stack(cols)
    if columns or np.isnan(table).any():  # savetxt writes 'nan'; the fast formatter would leave the cell empty
        with path.open("w", encoding="utf-8", newline="") as f:
            np.savetxt(f, table, fmt=fmt, delimiter=",", header=header, comments="")
        return path
    with path.open("wb") as f:
        f.write((header + "\n").encode())
        f.write(_mixed_rows(table[:, :3], 3, table[:, 3:], _LATLON_DECIMALS))
    return path


def _mixed_rows(left: np.ndarray, d_left: int, right: np.ndarray, d_right: int) -> bytes:
    """Rows ``'%.<d_left>f,...,%.<d_right>f,...\n'``: ``np.savetxt``'s bytes for finite tables, two decimals.

    Both column groups are formatted by :func:`pdrkit._fastcsv.format_rows` and their rows interleaved
    byte-wise (the left group's rows end in ``','``, the right group's in ``'\n'``).
    """
    if right.shape[1] == 0:
        return format_rows(left, d_left, eol="\n")
    a = np.frombuffer(format_rows(left, d_left, eol=","), np.uint8)
    b = np.frombuffer(format_rows(right, d_right, eol="\n"), np.uint8)
    m = left.shape[0]
    if m == 0:
        return b""
    a_end = np.flatnonzero(a == ord(","))[left.shape[1] - 1 :: left.shape[1]] + 1  # exclusive row ends
    b_end = np.flatnonzero(b == ord("\n")) + 1
    la = np.diff(a_end, prepend=0)
    lb = np.diff(b_end, prepend=0)
    out_start = np.cumsum(la + lb) - (la + lb)
    out = np.empty(a.size + b.size, np.uint8)
    a_start = a_end - la
    b_start = b_end - lb
    out[np.repeat(out_start - a_start, la) + np.arange(a.size)] = a
    out[np.repeat(out_start + la - b_start, lb) + np.arange(b.size)] = b
    return out.tobytes()


def _cells(v: np.ndarray, decimals: int):
    """``'%.<d>f'`` of each finite value: the bytes back to back and the length of each."""
    b = np.frombuffer(format_rows(v.reshape(-1, 1), decimals, eol="\n"), np.uint8)
    ends = np.flatnonzero(b == 10)
    keep = np.ones(b.size, bool)
    keep[ends] = False
    return b[keep], np.diff(ends, prepend=-1) - 1


def _fill_rows(m: int, parts) -> bytes:
    """Concatenate, row by row, ``parts``: constant ``bytes`` or ``(blob, lengths)`` per-row cells."""
    lens, blobs = [], []
    for p in parts:
        if isinstance(p, bytes):
            lens.append(np.full(m, len(p)))
            blobs.append(np.frombuffer(p * m, np.uint8))
        else:
            lens.append(np.asarray(p[1]))
            blobs.append(p[0])
    row_len = np.sum(lens, axis=0)
    start = np.cumsum(row_len) - row_len
    out = np.empty(int(row_len.sum()), np.uint8)
    for L, blob in zip(lens, blobs):
        src_start = np.cumsum(L) - L
        out[np.repeat(start - src_start, L) + np.arange(blob.size)] = blob
        start = start + L
    return out.tobytes()


def _trkpts(lat: np.ndarray, lon: np.ndarray, times) -> str:
    """The ``<trkpt>`` lines of one segment (joined by newlines; f-string ``:.8f`` cells, finite input)."""
    m = lat.size
    parts = [b'   <trkpt lat="', _cells(lat, 8), b'" lon="', _cells(lon, 8)]
    if times is None:
        parts.append(b'" />\n')
    else:
        tb = "".join(times).encode("ascii")
        parts += [b'">\n    <time>', (np.frombuffer(tb, np.uint8), np.fromiter(map(len, times), np.int64, m)),
                  b"</time>\n   </trkpt>\n"]
    return _fill_rows(m, parts).decode("ascii")[:-1]


def _round_half_even(x, decimals: int) -> np.ndarray:
    """``[round(float(v), decimals) for v in x]`` (Python's correctly rounded ``round``), vectorised.

    ``rint(v * 10^d) / 10^d`` is the same double whenever the scaled value is not within its own
    rounding error of a half unit (then the integer is the correctly rounded one, and the division
    is correctly rounded); those few cells, and cells too large for the product to be exact enough,
    use Python's ``round``.
    """
    v = np.asarray(x, dtype=float)
    unit = float(10**decimals)
    y = v * unit
    with np.errstate(invalid="ignore"):
        out = np.rint(y) / unit
        a = np.abs(y)
        frac = a - np.floor(a)
        slow = ~((a < 2.0**51) & (np.abs(frac - 0.5) > 2.3e-16 * a))
    if slow.any():
        idx = np.flatnonzero(slow)
        out[idx] = [round(float(t), decimals) for t in v[idx].tolist()]
    return out


def write_geojson(path, tracks, lat0: float, lon0: float, alt0: float | None = 0.0) -> Path:
    """Write tracks as a GeoJSON FeatureCollection, one LineString Feature per track.

    Coordinates are ``[longitude, latitude]`` in WGS-84 degrees (RFC 7946 order; no ``crs`` member).
    Each Feature's properties hold ``name``, ``points``, ``path_length_m``, ``t_start_s``,
    ``t_end_s`` and the per-point times ``t_s``.  A one-row track becomes a Point.

    Parameters
    ----------
    path : str or Path
    tracks : Track or mapping of str to Track
        Local east/north tracks about the origin.
    lat0, lon0 : float
        Origin, degrees (normally the first GPS fix).
    alt0 : float or None
        Origin height, metres.

    Returns
    -------
    Path
    """
    tracks = _tracks(tracks)
    features = []
    for name, tr in tracks.items():
        lat, lon = _latlon(tr, lat0, lon0, alt0)
        coords = np.column_stack([_round_half_even(lon, _LATLON_DECIMALS), _round_half_even(lat, _LATLON_DECIMALS)]).tolist()
        geometry = {"type": "LineString", "coordinates": coords} if len(coords) > 1 else {
            "type": "Point", "coordinates": coords[0]}
        features.append(
            {
                "type": "Feature",
                "geometry": geometry,
                "properties": {
                    "name": name,
                    "points": len(tr),
                    "path_length_m": round(tr.path_length_m, 3),
                    "t_start_s": round(float(tr.t_s[0]), 3),
                    "t_end_s": round(float(tr.t_s[-1]), 3),
                    "t_s": _round_half_even(tr.t_s, 3).tolist(),
                },
            }
        )
    doc = {"type": "FeatureCollection", "features": features}
    path = Path(path)
    path.write_text(json.dumps(doc, allow_nan=False), encoding="utf-8")
    return path


def _iso(start_time: _dt.datetime, t_s: float) -> str:
    t = start_time + _dt.timedelta(seconds=float(t_s))
    if t.tzinfo is not None:
        t = t.astimezone(_dt.timezone.utc)
        return t.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
    return t.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3]


def _iso_many(start_time: _dt.datetime, t_s) -> list:
    """:func:`_iso` for many offsets at once (same rounding: to the microsecond, then truncated to ms)."""
    if start_time.tzinfo is not None:
        base_dt = start_time.astimezone(_dt.timezone.utc).replace(tzinfo=None)
        suffix = "Z"
    else:
        base_dt, suffix = start_time, ""
    base = np.datetime64(base_dt, "us")
    us = np.round(np.asarray(t_s, dtype=float) * 1e6).astype(np.int64).astype("timedelta64[us]")
    stamps = np.datetime_as_string(base + us, unit="ms")
    return [x + suffix for x in stamps.tolist()]


def write_gpx(
    path,
    tracks,
    lat0: float,
    lon0: float,
    alt0: float | None = 0.0,
    *,
    start_time: _dt.datetime | None = None,
    creator: str = "pdrkit",
) -> Path:
    """Write tracks as GPX 1.1: one ``<trk>`` (with ``<name>``) and ``<trkseg>`` per track.

    Parameters
    ----------
    path : str or Path
    tracks : Track or mapping of str to Track
    lat0, lon0 : float
        Origin, degrees.
    alt0 : float or None
        Origin height, metres.
    start_time : datetime or None
        Wall-clock time of ``t_s == 0``.  When given, every ``<trkpt>`` gets a ``<time>``: converted
        to UTC with a ``Z`` suffix when ``start_time`` is time-zone aware; written without a zone
        designator (allowed by xsd:dateTime) when it is naive, since the zone is then unknown (MATLAB
        Mobile logs local time).
    creator : str
        The ``creator`` attribute.

    Returns
    -------
    Path
    """
    tracks = _tracks(tracks)
    if start_time is not None and not isinstance(start_time, _dt.datetime):
        raise PdrkitError(f"'start_time' must be a datetime or None, got {type(start_time).__name__}")
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<gpx xmlns="{GPX_NS}" version="1.1" creator={_quoteattr(creator)}>',
        " <metadata>",
        "  <name>pdrkit dead-reckoning track</name>",
        f"  <desc>Local east/north track converted about origin lat {lat0:.8f}, lon {lon0:.8f} (WGS-84)</desc>",
    ]
    if start_time is not None:
        lines.append(f"  <time>{_iso(start_time, 0.0)}</time>")
    lines.append(" </metadata>")
    for name, tr in tracks.items():
        lat, lon = _latlon(tr, lat0, lon0, alt0)
        lines += [" <trk>", f"  <name>{html.escape(str(name), quote=False)}</name>", "  <trkseg>"]
        times = None if start_time is None else _iso_many(start_time, tr.t_s)
        if np.isfinite(lat).all() and np.isfinite(lon).all():
            lines.append(_trkpts(lat, lon, times))
        elif times is None:
            lines += [f'   <trkpt lat="{a:.8f}" lon="{b:.8f}" />' for a, b in zip(lat.tolist(), lon.tolist())]
        else:
            lines += [f'   <trkpt lat="{a:.8f}" lon="{b:.8f}">\n    <time>{t}</time>\n   </trkpt>'
                      for a, b, t in zip(lat.tolist(), lon.tolist(), times)]
        lines += ["  </trkseg>", " </trk>"]
    lines.append("</gpx>")
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _quoteattr(text: str) -> str:
    """``xml.sax.saxutils.quoteattr(text)``: escaped (``&<>``, newlines, returns and tabs) and quoted
    for an XML attribute, in single quotes when it holds a double quote and no single one.  (That
    module imports urllib.request and http.client: 55 ms of every run's start-up.)"""
    text = html.escape(text, quote=False).replace("\n", "&#10;").replace("\r", "&#13;").replace("\t", "&#9;")
    if '"' in text:
        if "'" in text:
            return '"%s"' % text.replace('"', "&quot;")
        return "'%s'" % text
    return '"%s"' % text


# --------------------------------------------------------------------------------------------------
# The files of a pipeline run


def write_path_outputs(res, out_dir) -> list:
    """Write ``track.csv`` (fused track; ``lat``/``lon`` when geo-referenced), ``track_<source>.csv``
    for the other heading sources, and ``track.geojson`` / ``track.gpx`` (all tracks) when the
    result has a geodetic origin.

    Parameters
    ----------
    res : pdrkit.pipeline.RunResult
        Its ``tracks``, ``origin`` and ``recording.start_time``.
    out_dir : path-like
        An existing folder.

    Returns
    -------
    list of Path
        The paths written (none without tracks).
    """
    out = Path(out_dir)
    written = []
    if not res.tracks:
        return written
    origin = res.origin
    main = "fused" if "fused" in res.tracks else next(iter(res.tracks))
    floors = getattr(res, "floors", None)
    for name, tr in res.tracks.items():
        columns = None if floors is None else dict(zip(("up_m", "floor"), floors.at(tr.t_s)))
        fname = "track.csv" if name == main else f"track_{name}.csv"
        if origin:
            lat, lon, _ = local2geodetic(tr.east_m, tr.north_m, None, origin["lat_deg"], origin["lon_deg"],
                                         origin["alt_m"])
            written.append(write_track_csv(out / fname, tr, lat, lon, columns=columns))
        else:
            written.append(write_track_csv(out / fname, tr, columns=columns))
    if origin:
        ordered = {main: res.tracks[main], **{k: v for k, v in res.tracks.items() if k != main}}
        o = (origin["lat_deg"], origin["lon_deg"], origin["alt_m"])
        written.append(write_geojson(out / "track.geojson", ordered, *o))
        written.append(write_gpx(out / "track.gpx", ordered, *o, start_time=res.recording.start_time))
    return written


def write_outputs(res, out_dir, *, figures: bool = True, report: bool = True) -> list[Path]:
    """Write ``summary.json``, ``steps.csv``, ``heading.csv``, ``track.csv`` (and figures, exports).

    With ``figures`` and ``report`` (the default), ``report_data.json`` and the interactive
    ``report.html`` too (:mod:`pdrkit.report`); ``figures=False`` skips the report as well.

    ``summary.json`` lists the files the run wrote (``outputs``, names in the folder).  Files that
    an earlier run into the same folder listed there and this run did not write are removed, so the
    folder never mixes two runs' results; nothing else in the folder is touched (a file of the
    user's named like an output is left alone unless this run writes that name).

    Parameters
    ----------
    res : pdrkit.pipeline.RunResult
    out_dir : path-like
        Created when missing; must be neither the recording's folder nor hold the recording under
        an output's name.
    figures : bool
        Also draw the PNG figures (:func:`pdrkit.plots.figures_for`).
    report : bool
        With ``figures``, also write the HTML report.

    Returns
    -------
    list of Path
        The paths written.
    """
    out = Path(out_dir)
    _check_not_the_recording(out, res.recording.source)
    if figures and res.steps is not None and not res.steps.signal_t_s.size:
        raise PdrkitError("figures need the step detector's signals: run the pipeline with keep_step_signals=True")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PdrkitError(f"{out}: cannot create output folder ({e.strerror})") from e
    earlier = _earlier_outputs(out)
    written = []
    written.append(write_steps_csv(res, out / "steps.csv"))
    if res.heading is not None:
        written.append(write_heading_csv(res.heading, out / "heading.csv"))
    if res.tracks:
        written.extend(write_path_outputs(res, out))
    if figures:
        written.extend(figures_for(res, out))
    p = out / "summary.json"
    names = [Path(w).name for w in written] + [p.name] + (list(REPORT_NAMES) if figures and report else [])
    values = json_values({**res.summary(), "outputs": names}, digits=6)
    if res.origin:  # as track.csv: 1e-6 deg (the rest's rounding) is up to 11 cm
        values["origin"] = json_values(res.origin, digits=_LATLON_DECIMALS)
    p.write_text(json.dumps(values, indent=2) + "\n")
    written.append(p)
    if figures and report:
        from .report import write_report  # the one lazy pdrkit import: Bokeh only when a report is written

        written.extend(write_report(res, out))
    _remove_stale_outputs(out, written, earlier)
    return written


#: The report's files, written after ``summary.json`` (which lists them).
REPORT_NAMES = ("report_data.json", "report.html")
#: Files ``write_outputs`` may write (exact names); those an earlier run into the same folder listed
#: in its ``summary.json`` and this run did not write are removed (:func:`write_outputs`).
OUTPUT_NAMES = ("summary.json", "steps.csv", "heading.csv", "track.csv", "track_magnetometer.csv",
                "track_gyroscope.csv", "track_orientation.csv", "track.geojson", "track.gpx",
                "pedometer.png", "distance.png", "heading.png", "paths.png", "report.html", "report_data.json")


def _check_not_the_recording(out: Path, source) -> None:
    """The outputs must not overwrite the recording itself (a file named like an output in ``out``)
    nor be written into a recording folder."""
    if not source:
        return
    src = Path(source).resolve()
    if src == out.resolve() and src.is_dir():
        raise PdrkitError(f"{out}: is the recording's own folder; choose another --out")
    if src.parent == out.resolve() and src.name in OUTPUT_NAMES:
        raise PdrkitError(f"{src}: the recording would be overwritten by the output {src.name}; choose another --out")


def _earlier_outputs(out: Path) -> set:
    """The output names an earlier run's ``summary.json`` in ``out`` lists (none when there is no
    such file, it is not a pdrkit summary, or it comes from a version that did not list them)."""
    try:
        listed = json.loads((out / "summary.json").read_text()).get("outputs")
    except (OSError, ValueError, AttributeError):
        return set()
    return {n for n in listed if n in OUTPUT_NAMES} if isinstance(listed, list) else set()


def _remove_stale_outputs(out: Path, written, earlier) -> None:
    keep = {Path(p).resolve() for p in written}
    for name in sorted(earlier):
        f = out / name
        if f.is_file() and not f.is_symlink() and f.resolve() not in keep:
            f.unlink()


def write_heading_csv(heading, path) -> Path:
    """Write ``heading.csv``: :meth:`pdrkit.heading.HeadingEstimate.to_frame` (degrees) with 4 decimals.

    Parameters
    ----------
    heading : HeadingEstimate
    path : path-like

    Returns
    -------
    Path
    """
    # The columns of HeadingEstimate.to_frame(), degrees computed a block at a time: the same bytes
    # as frame_to_csv(heading.to_frame(), path, float_format="%.4f") without the frame (ten hours at
    # 100 Hz: 140 MB of frame plus its 140 MB array copy).
    series = [(f"{w}_deg", getattr(heading, f"{w}_rad")) for w in HEADING_SOURCES]
    series = [("t_s", None)] + [(name, arr) for name, arr in series if arr is not None]
    t = np.asarray(heading.t_s, dtype=float)

    def block(r0, r1):
        out = np.empty((r1 - r0, len(series)))
        out[:, 0] = t[r0:r1]
        for i, (_, arr) in enumerate(series[1:], 1):
            out[:, i] = _printed_below_360(degrees_0_360(arr[r0:r1]), 4)
        return out

    write_csv(path, [name for name, _ in series], t.shape[0], block, decimals=4)
    return path


def _printed_below_360(deg: np.ndarray, decimals: int) -> np.ndarray:
    """Headings in degrees (in place): those within half a last printed digit of 360 (which
    ``'%.<decimals>f'`` would print as ``360.0...``) become 0, so every printed heading is in
    [0, 360)."""
    deg[deg >= 360.0 - 0.5 * 10.0 ** -decimals - 1e-9] = 0.0
    return deg


def write_steps_csv(res, path) -> Path:
    """Write ``steps.csv``: one row per step, ``t_s`` (s), ``length_m`` (the lengths the run uses: default estimator or GPS-calibrated, m), heel
    and toe strike times (s), duration (s), amplitude (m/s^2), the length of every estimator (m),
    the integrated distance per step (m, with an accelerometer) and the heading (degrees in [0, 360),
    with a heading).  Only the ``t_s, length_m`` header without steps.

    Parameters
    ----------
    res : pdrkit.pipeline.RunResult
    path : path-like

    Returns
    -------
    Path
    """
    import pandas as pd

    cols = {"t_s": [], "length_m": []}
    if res.steps is not None and res.steps.count:
        s = res.steps
        cols = {
            "t_s": s.t_s,
            "length_m": res.step_lengths_m,
            "heel_t_s": s.heel_t_s,
            "toe_t_s": s.toe_t_s,
            "duration_s": s.duration_s,
            "amplitude_mps2": s.amplitude_mps2,
        }
        for m in METHODS:
            cols[f"length_{m}_m"] = res.lengths_m[m]
        if res.integrated_m is not None:
            cum = np.interp(s.t_s, res.integrated_t_s, res.integrated_m)
            cols["length_integrated_m"] = np.diff(np.concatenate([[0.0], cum]))
        if res.heading is not None:
            h = res.heading.at(s.t_s)
            cols["heading_deg"] = _printed_below_360(degrees_0_360(h), 4)
        if getattr(res, "floors", None) is not None:
            cols["up_m"], cols["floor"] = res.floors.at(s.t_s)
    frame_to_csv(pd.DataFrame(cols), path, float_format="%.4f")  # byte-identical to DataFrame.to_csv
    return path
