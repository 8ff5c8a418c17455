"""report.html opened in a real browser: Debian's headless Chromium driven by Selenium through
/usr/bin/chromedriver, with the network blocked (``.ci/run`` installs both when missing).

For three real recordings (the seed's GPS walk, an IPIN 2023 museum loop, a Sensor Logger walk) the
page must load with no console error and no failed request other than the blocked map tiles, show
the offline fallback, draw the fused track with one point per ``track.csv`` row, and show a step's
number, time, length and heading when the pointer rests on it.  Screenshots go to
``$PDRKIT_SCREENSHOTS`` when set (else the test's temporary folder).
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import pandas as pd
import pytest

import pdrkit
from pdrkit.outputs import write_outputs
from pdrkit.report import write_report
from pdrkit.report.html import TILES

from conftest import chromium_driver, corpus_path

RECORDINGS = {
    "fieldwalk3": "seed/fieldwalk3.mat",
    "ipin_loop": "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial01_repetition02.txt",
    "sensorlogger": "sensorlogger/inhand-20-steps-Zyf",
}
#: Page load budget on a loaded 2-core machine (a generous bound, not the 3 s benchmark: that is
#: measured by benchmarks/report_size.py).
LOAD_TIMEOUT_S = 90.0
TILE_HOST = TILES.build_url(x=0, y=0, z=0).split("/")[2]
_ONE_PIXEL_PNG = ("data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNkYPhfDwAChwGA60e6kgAAAABJRU5ErkJggg==")

_TOOLTIP_JS = """
const out = [];
(function walk(n) {
  if (n.shadowRoot) walk(n.shadowRoot);
  for (const c of (n.children || [])) walk(c);
  if (n.classList && [...n.classList].some(c => /tooltip/i.test(c))) {
    const t = (n.shadowRoot ? n.shadowRoot.textContent : "") + " " + n.textContent;
    if (t.trim()) out.push(t);
  }
})(document.body);
return out.join("\\n");
"""

_STEP_XY_JS = """
const doc = Bokeh.documents[0];
const r = doc.get_model_by_name("steps");
const view = Bokeh.index.find_one(doc.get_model_by_name("en"));
const d = r.data_source.data, i = arguments[0];
const box = view.canvas_view.el.getBoundingClientRect();
return [box.left + view.frame.x_scale.compute(d.x[i]), box.top + view.frame.y_scale.compute(d.y[i])];
"""


@pytest.fixture(scope="module")
def browser():
    driver = chromium_driver(offline=True, page_load_timeout_s=LOAD_TIMEOUT_S)
    yield driver
    driver.quit()


@pytest.fixture(scope="module", params=list(RECORDINGS))
def run_dir(request, tmp_path_factory):
    rec = pdrkit.read(corpus_path(RECORDINGS[request.param]))
    res = pdrkit.run(rec)
    out = tmp_path_factory.mktemp(request.param)
    write_outputs(res, out, figures=False)
    write_report(res, out)
    return request.param, out


def _network_events(driver):
    events = [json.loads(e["message"])["message"] for e in driver.get_log("performance")]
    failed = {}
    urls = {}
    for m in events:
        p = m.get("params", {})
        if m["method"] == "Network.requestWillBeSent":
            urls[p["requestId"]] = p["request"]["url"]
        elif m["method"] == "Network.loadingFailed":
            failed[p["requestId"]] = p.get("errorText", "")
    received = [p["params"]["response"]["url"] for p in events if p["method"] == "Network.responseReceived"]
    return {urls.get(k, k): v for k, v in failed.items()}, received


def _wait_idle(driver):
    end = time.monotonic() + LOAD_TIMEOUT_S
    js = ("return !!(window.Bokeh && Bokeh.documents.length && Bokeh.documents[0].is_idle && "
          "document.getElementById('map-status').dataset.state !== 'checking')")
    while time.monotonic() < end:
        if driver.execute_script(js):
            return
        time.sleep(0.05)
    pytest.fail(f"report did not finish rendering within {LOAD_TIMEOUT_S:.0f} s")


def _hover_text(driver, index: int) -> str:
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    x, y = driver.execute_script(_STEP_XY_JS, index)
    for dx in (0, 1):  # a second, one-pixel move makes sure a mousemove event is dispatched
        ab = ActionBuilder(driver)
        ab.pointer_action.move_to_location(int(round(x)) + dx, int(round(y)))
        ab.perform()
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        text = driver.execute_script(_TOOLTIP_JS)
        if f"step:{index + 1}" in text.replace(" ", ""):
            return text
        time.sleep(0.1)
    return driver.execute_script(_TOOLTIP_JS)


def test_report_in_headless_chromium_offline(browser, run_dir):
    name, out = run_dir
    track = pd.read_csv(out / "track.csv")
    steps = pd.read_csv(out / "steps.csv")
    browser.get("about:blank")
    browser.get_log("browser")
    browser.get_log("performance")
    browser.get((out / "report.html").resolve().as_uri())
    _wait_idle(browser)

    state = browser.execute_script("return document.getElementById('map-status').dataset.state")
    assert state == ("offline" if "lat" in track.columns else "none")
    shown = browser.execute_script("return document.getElementById('map-status').textContent")
    assert ("metric east/north" in shown), shown
    n_points = browser.execute_script(
        "return Bokeh.documents[0].get_model_by_name('track_fused').data_source.data.x.length")
    assert n_points == len(track)

    k = len(steps) // 2
    text = _hover_text(browser, k).replace(" ", "")
    row = steps.iloc[k]
    assert f"step:{k + 1}" in text, text
    assert f"time:{row.t_s:.2f}s" in text, text
    assert f"length:{row.length_m:.2f}m" in text, text
    assert f"heading:{row.heading_deg:.1f}deg" in text, text

    shots = Path(os.environ.get("PDRKIT_SCREENSHOTS") or out)
    shots.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(shots / f"report_{name}_hover.png"))
    height = browser.execute_script("return document.body.scrollHeight")
    browser.set_window_size(1400, min(int(height) + 40, 8000))
    browser.save_screenshot(str(shots / f"report_{name}.png"))
    browser.set_window_size(1400, 1000)

    errors = [e["message"] for e in browser.get_log("browser") if e["level"] == "SEVERE" and TILE_HOST not in e["message"]]
    assert errors == []
    failed, received = _network_events(browser)
    assert all(TILE_HOST in url for url in failed), failed
    assert not [u for u in received if u.startswith(("http:", "https:"))]  # nothing came from the network


@pytest.mark.parametrize("run_dir", ["fieldwalk3"], indirect=True)  # once, on the seed's GPS walk
def test_map_view_when_tiles_load(browser, run_dir, tmp_path):
    """The online branch without a network: the probe tile is swapped for an inline PNG (which
    loads), so the page embeds the OpenStreetMap view with its metric scale bar and hides the metric
    plot; the tiles themselves stay blocked."""
    name, out = run_dir
    html = (out / "report.html").read_text()
    probe = re.search(r'var url = ("https?://[^"]+");', html)
    assert probe and TILE_HOST in probe.group(1)
    page = tmp_path / "report_online.html"
    page.write_text(html.replace(probe.group(0), f'var url = "{_ONE_PIXEL_PNG}";'))
    browser.get("about:blank")
    browser.get_log("browser")
    browser.get(page.as_uri())
    _wait_idle(browser)
    end = time.monotonic() + LOAD_TIMEOUT_S
    js = ("return Bokeh.documents.length > 1 && Bokeh.documents[1].is_idle && "
          "!!Bokeh.documents[1].get_model_by_name('map')")
    while time.monotonic() < end and not browser.execute_script(js):
        time.sleep(0.05)
    assert browser.execute_script("return document.getElementById('map-status').dataset.state") == "online"
    assert browser.execute_script("return Bokeh.documents[0].get_model_by_name('en').visible") is False
    assert browser.execute_script("return Bokeh.documents[1].get_model_by_name('scale') !== null")
    n = browser.execute_script("return Bokeh.documents[1].get_model_by_name('map_track_fused').data_source.data.x.length")
    assert n == len(pd.read_csv(out / "track.csv"))
    shots = Path(os.environ.get("PDRKIT_SCREENSHOTS") or out)
    browser.save_screenshot(str(shots / f"report_{name}_map.png"))
    errors = [e["message"] for e in browser.get_log("browser") if e["level"] == "SEVERE" and TILE_HOST not in e["message"]]
    assert errors == []
