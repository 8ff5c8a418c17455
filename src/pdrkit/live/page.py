"""The live page served at ``GET /``: the sessions and their growing tracks, from ``/events``."""

LIVE_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>pdrkit live</title><link rel="icon" href="data:,">
<style>
body { font-family: sans-serif; margin: 1em; }
table { border-collapse: collapse; } td, th { border: 1px solid #ccc; padding: 2px 6px; }
svg { border: 1px solid #ccc; background: #fafafa; margin: 4px; }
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
const url = "/events" + (token ? "?token=" + encodeURIComponent(token) : "");
const es = new EventSource(url);
function cell(tr, text) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); }
function trackSvg(s) {
  const e = s.track.east_m, n = s.track.north_m;
  const w = 300, pad = 10;
  let x0 = Math.min(...e), x1 = Math.max(...e), y0 = Math.min(...n), y1 = Math.max(...n);
  const span = Math.max(x1 - x0, y1 - y0, 1);
  const pts = e.map((x, i) => [(pad + (x - x0) / span * (w - 2 * pad)).toFixed(1),
                               (w - pad - (n[i] - y0) / span * (w - 2 * pad)).toFixed(1)].join(","));
  const id = "track-" + s.device_id + "-" + s.session_id;
  return '<svg id="' + id + '" data-points="' + e.length + '" width="' + w + '" height="' + w + '">' +
         '<title>' + s.session_id + '</title><polyline fill="none" stroke="#1f77b4" stroke-width="2" points="' +
         pts.join(" ") + '"/></svg>';
}
es.onmessage = (ev) => {
  const st = JSON.parse(ev.data);
  document.getElementById("conn").textContent = "samples stored: " + st.samples_stored +
      ", rejections: " + JSON.stringify(st.rejections);
  const body = document.querySelector("#sessions tbody");
  body.innerHTML = "";
  let svgs = "";
  for (const s of st.sessions) {
    const tr = document.createElement("tr");
    tr.className = "session"; tr.dataset.session = s.session_id; tr.dataset.steps = s.steps_live;
    for (const v of [s.device_id, s.session_id, s.state, s.messages, s.samples_stored, s.steps_live,
                     s.heading_reference_live, (s.result && s.result.steps !== undefined) ? s.result.steps : ""]) cell(tr, v);
    body.appendChild(tr);
    if (s.track) svgs += trackSvg(s);
  }
  document.getElementById("tracks").innerHTML = svgs;
};
es.onerror = () => { document.getElementById("conn").textContent = "disconnected; retrying"; };
</script></body></html>
"""
