"""The live page served at ``GET /``: the sessions and their growing tracks, from ``/events``.

Each session's track is the HTML report's own track figure (:func:`pdrkit.report.html.track_figure`,
Bokeh), built by the server from the session's live track (``GET /figure``,
:func:`session_figure_item`) and embedded with ``Bokeh.embed.embed_item``; each server-sent event
then streams the new step positions into the figure's data sources (``source.stream``: the track
line ``track_fused`` and the step markers ``steps``), or replaces them when earlier positions moved
(a rerun of the heading filter or the step detector on the session's history).  BokehJS is inlined
from the bokeh package (``bokeh.resources.Resources(mode="inline")``): the page needs no network.
"""

from __future__ import annotations

import functools
from pathlib import Path

import pandas as pd
from bokeh.embed import json_item
from bokeh.resources import Resources

from ..report.files import RunFiles
from ..report.html import track_figure

__all__ = ["live_page", "session_figure_item"]


def session_figure_item(session_dir, live: dict) -> dict:
    """The report's track figure of a session's live track, as ``bokeh.embed.json_item``.

    Parameters
    ----------
    session_dir : path-like
        The session's folder (the figure's run folder).
    live : dict
        The session's latest live snapshot (:mod:`pdrkit.live.worker`): ``east_m``, ``north_m``
        (start first), ``step_t_s``, ``length_m``, ``heading_deg``, ``heading_reference``.

    Returns
    -------
    dict
    """
    east, north = live.get("east_m", [0.0]), live.get("north_m", [0.0])
    n = len(east) - 1  # the positions of the last n steps, after the start (or the last position before them)
    ts = list(live.get("step_t_s", []))[-n:] if n else []
    track = pd.DataFrame({"t_s": [ts[0] if ts else 0.0] + ts, "east_m": east, "north_m": north})
    steps = pd.DataFrame({"t_s": ts, "length_m": list(live.get("length_m", []))[-n:] if n else [],
                          "heading_deg": list(live.get("heading_deg", []))[-n:] if n else []})
    files = RunFiles(out_dir=Path(session_dir), summary={"heading_reference": live.get("heading_reference")},
                     steps=steps, tracks={"fused": track}, data=None)
    return json_item(track_figure(files))


@functools.cache
def live_page() -> str:
    """The page's HTML (BokehJS inlined: its core, all the track figure needs; 1.3 MB)."""
    return LIVE_PAGE.replace("<!--BOKEH-->", Resources(mode="inline", components=["bokeh"]).render_js())


LIVE_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>pdrkit live</title><link rel="icon" href="data:,">
<!--BOKEH-->
<style>
body { font-family: sans-serif; margin: 1em; }
table { border-collapse: collapse; } td, th { border: 1px solid #ccc; padding: 2px 6px; }
.live-plot { margin: 8px 0; }
</style></head>
<body>
<h1>pdrkit live</h1>
<p id="conn">connecting...</p>
<table id="sessions"><thead><tr><th>device</th><th>session</th><th>state</th><th>messages</th>
<th>samples stored</th><th>steps (live)</th><th>heading</th><th>final steps</th></tr></thead><tbody></tbody></table>
<div id="tracks"></div>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token");
const q = (u) => token ? u + (u.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token) : u;
const es = new EventSource(q("/events"));
const plots = {};  // session key -> {div, line, steps, pending}
function cell(tr, text) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); }
function key(s) { return s.device_id + "/" + s.session_id; }
function columns(s) {
  const tr = s.track, m = tr.east_m.length - 1;
  return {line: {x: tr.east_m, y: tr.north_m},
          steps: {x: tr.east_m.slice(1), y: tr.north_m.slice(1), n: Array.from({length: m}, (_, i) => s.steps_live - m + i + 1),
                  t: tr.t_s.slice(-m), length: tr.length_m.slice(-m), heading: tr.heading_deg.slice(-m)}};
}
function extends_(src, c) {  // the new columns start with what the source holds
  const x = src.data.x, n = x.length;
  if (n > c.x.length) return false;
  for (let i = 0; i < n; i++) if (Math.abs(x[i] - c.x[i]) > 1e-6 || Math.abs(src.data.y[i] - c.y[i]) > 1e-6) return false;
  return true;
}
function update(src, c) {
  if (extends_(src, c)) {
    const n = src.data.x.length, add = {};
    if (c.x.length === n) return;
    for (const k of Object.keys(c)) add[k] = c[k].slice(n);
    src.stream(add);
  } else {
    src.data = c;
  }
}
function plot(s) {
  const k = key(s);
  let p = plots[k];
  if (!p) {
    if (!s.track || s.steps_live < 1) return;
    const div = document.createElement("div");
    div.className = "live-plot"; div.id = "plot-" + s.device_id + "-" + s.session_id;
    document.getElementById("tracks").appendChild(div);
    p = plots[k] = {div: div, line: null, steps: null, pending: true, last: s};
    fetch(q("/figure?device=" + encodeURIComponent(s.device_id) + "&session=" + encodeURIComponent(s.session_id)))
      .then(r => r.json())
      .then(item => Bokeh.embed.embed_item(item, div.id).then(() => {
        const doc = Bokeh.documents.find(d => d.roots().some(r => r.id === item.root_id));
        const line = doc.get_model_by_name("track_fused"), steps = doc.get_model_by_name("steps");
        p.line = line.data_source; p.steps = steps ? steps.data_source : null;
        p.pending = false;
        plot(p.last);
      }))
      .catch(e => { console.warn("pdrkit live: figure of " + k + ": " + e); delete plots[k]; div.remove(); });
    return;
  }
  p.last = s;
  if (p.pending || !p.line || !s.track) return;
  const c = columns(s);
  update(p.line, c.line);
  if (p.steps) update(p.steps, c.steps);
  p.div.dataset.points = p.line.get_length();
}
es.onmessage = (ev) => {
  const st = JSON.parse(ev.data);
  document.getElementById("conn").textContent = "samples stored: " + st.samples_stored +
      ", rejections: " + JSON.stringify(st.rejections);
  const body = document.querySelector("#sessions tbody");
  body.innerHTML = "";
  for (const s of st.sessions) {
    const tr = document.createElement("tr");
    tr.className = "session"; tr.dataset.session = s.session_id; tr.dataset.steps = s.steps_live;
    for (const v of [s.device_id, s.session_id, s.state, s.messages, s.samples_stored, s.steps_live,
                     s.heading_reference_live, (s.result && s.result.steps !== undefined) ? s.result.steps : ""]) cell(tr, v);
    body.appendChild(tr);
    plot(s);
  }
};
es.onerror = () => { document.getElementById("conn").textContent = "disconnected; retrying"; };
</script></body></html>
"""
