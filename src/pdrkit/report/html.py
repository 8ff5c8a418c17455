"""``report.html``: one self-contained page (Bokeh, its JavaScript inlined) built from a run's files.

The track in metric east/north coordinates (every heading source toggleable from the legend, GPS
fixes with their accuracy, reference positions with their error, step markers whose hover gives
step number, time, length and heading); when the track is geo-referenced and the map tiles load,
the same on OpenStreetMap tiles with a metric scale bar (otherwise the metric plot stays, and the
page says so); time-linked panels (pedometer signal with heel and toe strikes, headings with the
spans where the compass was not used and why, cumulative distance by estimator, floors when there
are any), spans without data shaded on each; the summary, notes and skipped items as tables.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np
import xyzservices.providers as tile_providers
from bokeh.embed import file_html, json_item
from bokeh.layouts import column
from bokeh.models import ColumnDataSource, CustomJS, DataRange1d, Div, HoverTool, MetricLength, Range1d, ScaleBar
from bokeh.plotting import figure
from bokeh.resources import INLINE

from .._version import __version__
from .data import MAX_DISPLAY_POINTS
from .files import RunFiles
from .tables import floats, tables_html

__all__ = ["render_report", "track_figure", "TILES", "EARTH_RADIUS_M"]

TILES = tile_providers.OpenStreetMap.Mapnik
#: Web Mercator sphere radius, m (EPSG:3857).
EARTH_RADIUS_M = 6378137.0
_PALETTE = {"fused": "#1f77b4", "magnetometer": "#d62728", "gyroscope": "#2ca02c", "orientation": "#9467bd",
            "fixed": "#1f77b4", "adaptive": "#ff7f0e", "integrated": "#8c564b", "weinberg": "#17becf",
            "kim": "#bcbd22", "cadence": "#e377c2", "pendulum": "#7f7f7f"}
_REASON_COLORS = ["#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2"]
_TOOLS = "pan,wheel_zoom,box_zoom,reset,save"


def _color(name: str, i: int) -> str:
    return _PALETTE.get(name, _REASON_COLORS[i % len(_REASON_COLORS)])


def _mercator(lat, lon) -> tuple[np.ndarray, np.ndarray]:
    lat = np.clip(np.asarray(lat, float), -85.0, 85.0)
    x = EARTH_RADIUS_M * np.radians(np.asarray(lon, float))
    y = EARTH_RADIUS_M * np.log(np.tan(math.pi / 4 + np.radians(lat) / 2))
    return x, y


def _step_source(files: RunFiles, track) -> ColumnDataSource | None:
    """The fused track's step rows (row 0 is the start) joined with ``steps.csv``."""
    st = files.steps
    n = min(len(st), len(track) - 1)
    if n <= 0:
        return None
    col = lambda name: st[name].to_numpy(float)[:n] if name in st.columns else np.full(n, np.nan)  # noqa: E731
    return ColumnDataSource({
        "x": track["east_m"].to_numpy(float)[1:n + 1], "y": track["north_m"].to_numpy(float)[1:n + 1],
        "n": np.arange(1, n + 1), "t": col("t_s"), "length": col("length_m"), "heading": col("heading_deg")})


def _legend_outside(p) -> None:
    if p.legend:
        p.legend.click_policy = "hide"
        p.legend.label_text_font_size = "9pt"
        p.add_layout(p.legend[0], "right")


def _draw_tracks(p, files: RunFiles, xy, prefix: str = "") -> list:
    """Lines of every track (named ``track_<source>``), the fused one's step markers (``steps``)."""
    keep = []
    ref = (files.summary.get("heading_reference") or "?")
    for i, (name, df) in enumerate(files.tracks.items()):
        x, y = xy(df)
        if name != "fused":  # the fused track keeps every row (and its steps); the others are context
            k = max(1, -(-x.size // MAX_DISPLAY_POINTS))
            x, y = x[np.r_[np.arange(0, x.size, k), x.size - 1]], y[np.r_[np.arange(0, y.size, k), y.size - 1]]
        r = p.line(x, y, color=_color(name, i), line_width=3 if name == "fused" else 1.5,
                   alpha=1.0 if name == "fused" else 0.8, legend_label=f"{name} track", name=f"{prefix}track_{name}")
        keep.append(r)
    fused = files.tracks.get("fused")
    if fused is not None:
        src = _step_source(files, fused)
        if src is not None:
            x, y = xy(fused.iloc[1:len(src.data["x"]) + 1])
            src.data["x"], src.data["y"] = x, y
            r = p.scatter("x", "y", source=src, size=6, color="#1f77b4", line_color="white", legend_label="steps",
                          name=f"{prefix}steps")
            p.add_tools(HoverTool(renderers=[r], tooltips=[
                ("step", "@n"), ("time", "@t{0.00} s"), ("length", "@length{0.00} m"),
                ("heading", f"@heading{{0.0}} deg ({ref})")]))
        x, y = xy(fused.iloc[:1])
        p.scatter(x, y, marker="circle", size=12, fill_color="white", line_color="black", line_width=2,
                  legend_label="start")
    return keep


def _draw_gps(p, gps: dict | None, xy_gps, scale: float, prefix: str = "") -> list:
    """GPS fixes (hover: time, accuracy) with accuracy circles; returns the renderers of the fixes
    whose accuracy is plausible (they set the view; coarse ones are drawn but clipped)."""
    if not gps:
        return []
    x, y = xy_gps(gps)
    acc = floats(gps["accuracy_m"])
    coarse = np.asarray(gps.get("coarse") or np.zeros(acc.size, bool), bool)
    src = ColumnDataSource({"x": x, "y": y, "t": floats(gps["t_s"]), "acc": acc, "r": np.nan_to_num(acc) * scale,
                            "coarse": np.where(coarse, "coarse: not used for the view", "")})
    label = "GPS fixes" + (f" ({int(coarse.sum())} coarse)" if coarse.any() else "")
    if gps.get("shown_every", 1) > 1:
        label += f" (every {gps['shown_every']}th of {gps['fixes']} shown)"
    p.circle("x", "y", radius="r", source=src, fill_color="gray", fill_alpha=0.03, line_alpha=0.1, line_color="gray",
             legend_label="GPS accuracy")
    r = p.scatter("x", "y", source=src, size=5, color="#333333", legend_label=label, name=f"{prefix}gps")
    p.add_tools(HoverTool(renderers=[r], tooltips=[("GPS fix at", "@t{0.0} s"), ("accuracy", "@acc{0.0} m"),
                                                   ("", "@coarse")]))
    ok = ~coarse
    plausible = ColumnDataSource({"x": x[ok], "y": y[ok]})
    return [p.scatter("x", "y", source=plausible, size=0, alpha=0.0)]


def _draw_references(p, refs: dict | None, xy_ref, prefix: str = "") -> list:
    if not refs:
        return []
    x, y = xy_ref(refs)
    src = ColumnDataSource({"x": x, "y": y, "i": np.arange(1, x.size + 1), "t": floats(refs["t_s"]),
                            "err": floats(refs["error_m"]), "floor": floats(refs["floor"])})
    r = p.scatter("x", "y", source=src, marker="x", size=12, line_width=3, color="#e377c2",
                  legend_label=f"{refs['label']} ({refs['frame']})", name=f"{prefix}references")
    p.add_tools(HoverTool(renderers=[r], tooltips=[(refs["label"], "#@i"), ("time", "@t{0.0} s"),
                                                   ("track error", "@err{0.0} m"), ("floor", "@floor")]))
    return [r]


def _relative(files: RunFiles) -> bool:
    return files.summary.get("heading_reference") == "relative"


def _track_figures(files: RunFiles) -> tuple:
    """The metric east/north figure (name ``en``) and, when geo-referenced, the map (name ``map``).
    A heading relative to the start has no north: its frame's y axis is the start direction."""
    data = files.data or {}
    title, x_label, y_label = "Walked track, local east/north (m)", "east (m)", "north (m)"
    if not files.tracks:
        title = "GPS fixes, local east/north (m): no track"
    elif _relative(files):
        title = "Walked track (m), heading relative to the start: the start direction is up, not north"
        x_label, y_label = "across the start direction (m)", "along the start direction (m)"
    p = figure(title=title, x_axis_label=x_label, y_axis_label=y_label,
               match_aspect=True, width=950, height=620, tools=_TOOLS, name="en")
    keep = _draw_tracks(p, files, lambda df: (df["east_m"].to_numpy(float), df["north_m"].to_numpy(float)))
    keep += _draw_gps(p, data.get("gps"), lambda g: (floats(g["east_m"]), floats(g["north_m"])), 1.0)
    keep += _draw_references(p, data.get("references"), lambda r: (floats(r["east_m"]), floats(r["north_m"])))
    p.x_range = DataRange1d(renderers=keep, range_padding=0.08)
    p.y_range = DataRange1d(renderers=keep, range_padding=0.08)
    _legend_outside(p)
    fused = files.tracks.get("fused")
    if fused is None or not {"lat", "lon"} <= set(fused.columns):
        return p, None
    lat0 = float(np.nanmean(fused["lat"]))
    m = figure(title="Walked track on OpenStreetMap", x_axis_type="mercator", y_axis_type="mercator",
               match_aspect=True, width=950, height=620, tools=_TOOLS, name="map")
    m.add_tile(TILES)
    mk = _draw_tracks(m, files, lambda df: _mercator(df["lat"], df["lon"]), "map_")
    gps = data.get("gps")
    mk += _draw_gps(m, gps, lambda g: _mercator(floats(g["lat"]), floats(g["lon"])), 1.0 / math.cos(math.radians(lat0)), "map_")
    _draw_map_references(m, data.get("references"), fused)
    m.x_range = DataRange1d(renderers=mk, range_padding=0.08)
    m.y_range = DataRange1d(renderers=mk, range_padding=0.08)
    _add_scale_bar(m, lat0)
    _legend_outside(m)
    return p, m


def track_figure(files: RunFiles):
    """The report's track figure in local east/north metres (a Bokeh ``figure`` named ``en``):
    every track of ``files`` (lines ``track_<source>``), the fused track's step markers (``steps``,
    hover: step, time, length, heading), GPS fixes and reference positions.  The live page draws
    each session's live track with it (:mod:`pdrkit.live.page`).

    Parameters
    ----------
    files : RunFiles
        A run folder's files (:func:`pdrkit.report.files.load_run`).

    Returns
    -------
    bokeh.plotting.figure
    """
    return _track_figures(files)[0]


def _add_scale_bar(m, lat_deg: float) -> None:
    """A metric scale bar on a Web Mercator map: it measures a proxy range that follows the map's
    x range times cos(latitude), the ground metres per Mercator unit there."""
    cos = math.cos(math.radians(lat_deg))
    ground = Range1d(0.0, 1.0)
    m.x_range.js_on_change("start", CustomJS(args=dict(src=m.x_range, dst=ground, k=cos), code=
                                             "dst.setv({start: src.start * k, end: src.end * k})"))
    m.x_range.js_on_change("end", CustomJS(args=dict(src=m.x_range, dst=ground, k=cos), code=
                                           "dst.setv({start: src.start * k, end: src.end * k})"))
    m.add_layout(ScaleBar(range=ground, unit="m", dimensional=MetricLength(), location="bottom_left",
                          bar_length=0.2, name="scale"))


def _draw_map_references(m, refs, fused) -> None:
    """Reference positions on the map: their local metres converted about the track's first row."""
    if not refs:
        return
    lat0, lon0 = float(fused["lat"].iloc[0]), float(fused["lon"].iloc[0])
    e0, n0 = float(fused["east_m"].iloc[0]), float(fused["north_m"].iloc[0])
    k = 1.0 / math.cos(math.radians(lat0))
    x0, y0 = _mercator([lat0], [lon0])
    _draw_references(m, refs, lambda r: (x0[0] + k * (floats(r["east_m"]) - e0), y0[0] + k * (floats(r["north_m"]) - n0)),
                     "map_")


def _shade(p, spans, color: str, label: str, name: str) -> None:
    """Vertical bands over ``[start_s, end_s, reason]`` spans, hover naming the reason."""
    if not spans:
        return
    src = ColumnDataSource({"x0": [s[0] for s in spans], "x1": [s[1] for s in spans], "why": [s[2] for s in spans]})
    r = p.vstrip(x0="x0", x1="x1", source=src, fill_color=color, fill_alpha=0.18, line_alpha=0.0,
                 legend_label=label, name=name)
    p.add_tools(HoverTool(renderers=[r], tooltips=[("", "@why"), ("from", "@x0{0.00} s"), ("to", "@x1{0.00} s")]))


def _time_figure(title: str, ylabel: str, x_range, gaps, height: int = 260):
    p = figure(title=title, x_axis_label="time t_s (s since the recording's first sample)", y_axis_label=ylabel,
               width=1150, height=height, x_range=x_range, tools="xpan,xwheel_zoom,box_zoom,reset,save")
    _shade(p, gaps, "gray", "no data", "gaps")
    return p


def _pedometer_figure(files: RunFiles, x_range, gaps):
    ped = (files.data or {}).get("pedometer")
    if not ped:
        return None
    n = int(files.summary.get("steps") or 0)
    p = _time_figure(f"Pedometer: {n} steps (band-pass filtered acceleration)", "m/s^2", x_range, gaps)
    p.line(floats(ped["t_s"]), floats(ped["signal_mps2"]), color="#1f77b4", legend_label="filtered acceleration",
           name="pedometer_signal")
    for key, marker, color, label in (("toe", "triangle", "#d62728", "toe strikes (maxima)"),
                                      ("heel", "inverted_triangle", "#2ca02c", "heel strikes (minima)")):
        t = floats(ped[f"{key}_t_s"])
        every = int(ped.get("markers_every", 1))
        n_all = int(ped.get(f"{key}_count", t.size))
        src = ColumnDataSource({"t": t, "v": floats(ped[f"{key}_mps2"]), "n": 1 + every * np.arange(t.size)})
        shown = f", every {every}th shown" if every > 1 else ""
        r = p.scatter("t", "v", source=src, marker=marker, size=7, color=color, legend_label=f"{label}, {n_all}{shown}")
        p.add_tools(HoverTool(renderers=[r], tooltips=[(label.split()[0] + " strike", "#@n"), ("time", "@t{0.00} s")]))
    _legend_outside(p)
    return p


def _heading_figure(files: RunFiles, x_range, gaps):
    hd = (files.data or {}).get("headings")
    if not hd or not hd.get("series"):
        return None
    ref = {"true": "true north", "magnetic": "magnetic north", "relative": "relative to the start"}.get(
        hd.get("reference"), str(hd.get("reference")))
    p = _time_figure("Heading by source", f"deg clockwise from {ref}" if "north" in ref else f"deg clockwise, {ref}",
                     x_range, gaps, height=300)
    p.y_range = Range1d(0, 360)
    reasons = sorted({s[2] for s in (files.data.get("compass_rejected") or [])})
    for i, why in enumerate(reasons):
        spans = [s for s in files.data["compass_rejected"] if s[2] == why]
        _shade(p, spans, _REASON_COLORS[i % len(_REASON_COLORS)], why, f"compass_rejected_{i}")
    for i, (name, s) in enumerate(hd["series"].items()):
        p.line(floats(s["t_s"]), floats(s["deg"]), color=_color(name, i), line_width=2 if name == "fused" else 1,
               legend_label=name, name=f"heading_{name}")
    _legend_outside(p)
    return p


def _distance_figure(files: RunFiles, x_range, gaps):
    st = files.steps
    methods = [c[len("length_"):-2] for c in st.columns if c.startswith("length_") and c.endswith("_m")
               and c not in ("length_m", "length_integrated_m")]
    if not len(st) or not methods:
        return None
    p = _time_figure("Cumulative distance by estimator", "distance walked (m)", x_range, gaps)
    t = np.concatenate([[0.0], st["t_s"].to_numpy(float)])
    every = np.unique(np.r_[np.arange(0, t.size, max(1, -(-t.size // MAX_DISPLAY_POINTS))), t.size - 1])
    keep = []
    for i, m in enumerate(methods):
        d = np.concatenate([[0.0], np.cumsum(st[f"length_{m}_m"].to_numpy(float))])
        keep.append(p.line(t[every], d[every], color=_color(m, i), legend_label=f"{m}: {d[-1]:.1f} m",
                           name=f"distance_{m}"))
    if "length_m" in st.columns and not any(st["length_m"].equals(st[f"length_{m}_m"]) for m in methods):
        d = np.concatenate([[0.0], np.cumsum(st["length_m"].to_numpy(float))])  # calibrated: the reported distance
        src = files.summary.get("distance_source") or "reported"
        keep.append(p.line(t[every], d[every], color="black", line_width=2.5,
                           legend_label=f"reported ({src}): {d[-1]:.1f} m", name="distance_reported"))
    integ = (files.data or {}).get("integrated")
    if integ:
        d = floats(integ["m"])
        p.line(floats(integ["t_s"]), d, color=_PALETTE["integrated"], line_dash="dashed",
               legend_label=f"integrated: {np.nanmax(d):.0f} m (off scale when it drifts)", name="distance_integrated")
    p.y_range = DataRange1d(renderers=keep, start=0.0)
    _legend_outside(p)
    return p


def _floor_figure(files: RunFiles, x_range, gaps):
    fused = files.tracks.get("fused")
    if fused is None or "floor" not in fused.columns or not fused["floor"].notna().any():
        return None
    p = _time_figure("Floor", "floor", x_range, gaps, height=200)
    p.step(fused["t_s"].to_numpy(float), fused["floor"].to_numpy(float), mode="after", line_width=2,
           legend_label="floor", name="floor")
    _legend_outside(p)
    return p


def _no_map(files: RunFiles) -> str:
    """Why the page shows no map, in words (the status line when no tile is tried)."""
    s, gps = files.summary, (files.data or {}).get("gps")
    if not files.tracks:
        why = ("no steps were counted" if not s.get("steps") else
               "no heading (the recording has neither a gyroscope nor a magnetometer)" if not s.get("heading_reference")
               else "no track was computed")
        return f"No track: {why}." + (" The GPS fixes are shown in metric east/north coordinates." if gps else "")
    if _relative(files):
        return ("The heading is relative to the start (no north from a compass): the track is shown in metric "
                "coordinates with the start direction up, and is not placed on a map.")
    return "The track is not geo-referenced (no GPS): it is shown in metric east/north coordinates."


def _probe_url(files: RunFiles) -> str | None:
    """One tile under the track's start, loaded to learn whether the map tiles are reachable."""
    fused = files.tracks.get("fused")
    if fused is None or not {"lat", "lon"} <= set(fused.columns):
        return None
    lat, lon, z = float(fused["lat"].iloc[0]), float(fused["lon"].iloc[0]), 16
    x = int((lon + 180.0) / 360.0 * 2**z)
    y = int((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * 2**z)
    return TILES.build_url(x=x, y=y, z=z)


_TEMPLATE = """
{% block postamble %}
<style>
 body { font-family: system-ui, sans-serif; margin: 1em 2em; display: block; height: auto; }
 table { border-collapse: collapse; margin: 0.5em 0 1.5em 0; font-size: 0.9em; }
 td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: left; vertical-align: top; }
 #map-status { color: #444; font-style: italic; }
</style>
{% endblock %}
{% block contents %}
<h1>{{ heading | e }}</h1>
<p id="map-status" data-state="{{ map_state }}">{{ map_status | e }}</p>
<div id="map-div"></div>
{{ super() }}
{{ tables }}
<p>Written by pdrkit {{ version }}. Display series are decimated; the numbers are computed at the full rate.</p>
<script>
(function () {
  var url = {{ probe_url }};
  var item = {{ map_item }};
  if (!url || !item) return;
  var status = document.getElementById("map-status");
  function show() {
    var doc = window.Bokeh && Bokeh.documents && Bokeh.documents[0];
    if (!doc) { setTimeout(show, 100); return; }
    Bokeh.embed.embed_item(item, "map-div");
    doc.get_model_by_name("en").visible = false;
    status.textContent = "Online: the track on OpenStreetMap tiles (the metric plot is hidden).";
    status.dataset.state = "online";
  }
  var img = new Image();
  img.onload = show;
  img.onerror = function () {
    status.textContent = "Offline: map tiles could not be loaded, so the track is shown in metric east/north coordinates.";
    status.dataset.state = "offline";
  };
  img.src = url;
})();
</script>
{% endblock %}
"""


def render_report(files: RunFiles) -> str:
    """The ``report.html`` text of a run.

    Parameters
    ----------
    files : RunFiles
        From :func:`pdrkit.report.files.load_run`.

    Returns
    -------
    str
        A complete HTML document with Bokeh's JavaScript inlined (opens with no network).
    """
    data = files.data or {}
    gaps = data.get("gaps") or []
    duration = float(files.summary.get("duration_s") or data.get("duration_s") or 1.0)
    x_range = Range1d(0.0, max(duration, 1e-3), bounds=(0.0, max(duration, 1e-3)))
    parts = []
    map_item = "null"
    if files.tracks or data.get("gps"):
        p, m = _track_figures(files)
        parts.append(p)
        if m is not None:  # embedded by the page only once a tile has loaded: no cost offline
            map_item = json.dumps(json_item(m)).replace("</", "<\\/")
    for make in (_pedometer_figure, _heading_figure, _distance_figure, _floor_figure):
        f = make(files, x_range, gaps)
        if f is not None:
            parts.append(f)
    probe = _probe_url(files)
    state, status = ("checking", "Checking whether map tiles can be loaded ...") if probe else ("none", _no_map(files))
    name = Path(str(files.summary.get("recording") or files.out_dir)).name
    root = column(*parts) if parts else column(Div(text="<p>Nothing to plot: no steps, no heading, no track.</p>"))
    return file_html(root, resources=INLINE, title=f"pdrkit report: {name}", template=_TEMPLATE, template_variables={
        "heading": f"pdrkit report: {name}", "map_state": state, "map_status": status, "tables": tables_html(files),
        "version": html.escape(__version__), "probe_url": json.dumps(probe), "map_item": map_item})
