"""The report's tables (plain HTML): the run's summary, streams, notes, skipped items, data gaps and
reference-position errors."""

from __future__ import annotations

from html import escape

import numpy as np

__all__ = ["tables_html", "table"]


def _cell(v) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, float):
        return escape(f"{v:.3f}".rstrip("0").rstrip(".") if np.isfinite(v) else "nan")
    if isinstance(v, dict):
        return ", ".join(f"{escape(str(k))}: {_cell(x)}" for k, x in v.items())
    return escape(str(v))


def table(rows, header=None, *, table_id: str = "", raw_cells: bool = False) -> str:
    """An HTML table of ``rows`` (sequences of values), cells escaped unless ``raw_cells``.

    Parameters
    ----------
    rows : iterable of sequence
        One sequence of cell values per row: None is a dash, floats are written with up to 3
        decimals, a dict as ``key: value`` pairs.
    header : sequence of str, optional
        Column headings (``th`` cells).
    table_id : str
        The table's ``id`` attribute (none when empty).
    raw_cells : bool
        Insert the cells as they are (HTML), not formatted and escaped.

    Returns
    -------
    str
        The ``<table>`` element.
    """
    out = [f'<table id="{escape(table_id)}">' if table_id else "<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{escape(str(h))}</th>" for h in header) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{c if raw_cells else _cell(c)}</td>" for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_SUMMARY_KEYS = (("recording", "recording"), ("format", "format"), ("steps", "steps"),
                 ("distance_m", "distance (m)"), ("distance_method", "distance estimator"),
                 ("distance_source", "step lengths from (profile, gps-calibrated, default)"),
                 ("distance_by_method_m", "distance by estimator (m)"), ("duration_s", "duration (s)"),
                 ("step_frequency_hz", "step frequency (Hz)"), ("heading_reference", "heading reference"),
                 ("heading_method", "heading estimator"),
                 ("declination_deg", "declination (deg)"), ("gps_fixes", "GPS fixes"))
_GPS_KEYS = (("rmse_m", "track vs GPS RMSE (m)"), ("p75_m", "track vs GPS 75th percentile (m)"),
             ("aligned_rmse_m", "after rigid alignment RMSE (m)"), ("gps_distance_m", "GPS distance (m)"))


def _summary_rows(s: dict) -> list:
    rows = [(label, s.get(key)) for key, label in _SUMMARY_KEYS if key in s]
    gc = s.get("gps_comparison") or {}
    rows += [(label, gc.get(key)) for key, label in _GPS_KEYS if key in gc]
    if s.get("origin"):
        o = s["origin"]
        rows.append(("origin", f"{o.get('lat_deg')}, {o.get('lon_deg')} ({o.get('source', '')})"))
    return rows


def _reference_rows(refs: dict) -> list:
    cols = [refs["t_s"], refs["east_m"], refs["north_m"], refs["error_m"]]
    if refs.get("anchored_error_m") is not None:
        cols.append(refs["anchored_error_m"])
    return [(i + 1, *row) for i, row in enumerate(zip(*cols, refs["floor"]))]


def floats(values) -> np.ndarray:
    """JSON numbers (None for a non-finite one: :func:`pdrkit.arrays.json_values`) as floats, nan for
    None; an empty array for None or no values."""
    return np.array([np.nan if v is None else v for v in (values or [])], dtype=float)


def _median(values) -> float:
    return float(np.nanmedian(floats(values)))


def _reference_section(refs: dict) -> list:
    """The reference positions' heading and table.  As is (a geo-referenced track against latitude and
    longitude), the errors hold the track's start, the first GPS fix, whose own error indoors can be
    the larger part; the errors of the track started at the first reference are beside them."""
    title = f"Reference positions: {escape(refs['label'])} ({escape(refs['frame'])}), median track error " \
            f"{_median(refs['error_m']):.1f} m"
    header = ["#", "t_s (s)", "east (m)", "north (m)", "track error (m)"]
    anchored = refs.get("anchored_error_m")
    if anchored is not None:
        title += (f"; {_median(anchored):.1f} m with the track started at the first of them (as is, it starts at the "
                  "first GPS fix; pdrkit evaluate also starts it at the first of them)")
        header.append("started at #1 (m)")
    return [f"<h2>{title}</h2>", table(_reference_rows(refs), (*header, "floor"), table_id="references")]


def tables_html(files) -> str:
    """The tables section of the report for a :class:`~pdrkit.report.files.RunFiles`.

    Parameters
    ----------
    files : RunFiles
        A run folder's files (:func:`pdrkit.report.files.load_run`).

    Returns
    -------
    str
        HTML: headings and tables (summary, streams, skipped, notes, data gaps, reference
        positions when there are any, ...).
    """
    s = files.summary
    data = files.data or {}
    parts = ["<h2>Summary</h2>", table(_summary_rows(s), table_id="summary")]
    streams = s.get("streams") or []
    if streams:
        parts += ["<h2>Streams read</h2>", table([(x.get("name"), x.get("samples"), x.get("rate_hz")) for x in streams],
                                                 ("stream", "samples", "rate (Hz)"), table_id="streams")]
    parts += ["<h2>Skipped</h2>", table([(x,) for x in s.get("skipped") or []] or [("nothing",)], table_id="skipped")]
    parts += ["<h2>Notes</h2>", table([(x,) for x in s.get("notes") or []] or [("none",)], table_id="notes")]
    gaps = data.get("gaps") or []
    parts += ["<h2>Data gaps</h2>", table([(a, b, why) for a, b, why in gaps] or [("none found", "", "")],
                                          ("from (s)", "to (s)", "what"), table_id="gaps")]
    refs = data.get("references")
    if refs:
        parts += _reference_section(refs)
    return "\n".join(parts)
