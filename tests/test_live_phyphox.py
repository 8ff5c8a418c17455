"""pdrkit live polling a phyphox phone's remote-access REST interface (``--phyphox URL``).

No phone runs on this machine, so the phone is a stand-in: a small HTTP server started by the test
on loopback that implements the endpoints of phyphox's documented remote interface (phyphox wiki,
"Remote-interface communication"; the app's RemoteServer): ``/config`` (the experiment's inputs and
buffers, named as phyphox's raw-sensor experiments name them), ``/get`` with ``=full``,
``=T`` and ``=T|reference`` threshold reads, values printed with 8 significant digits and the
threshold nudged up by ~1e-7 of itself as the app does, the ``status`` object, ``/time`` (START and
PAUSE events) and ``/control?cmd=start``.  It serves a real corpus phyphox recording's samples
progressively, as the experiment time advances after the start command.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("uvicorn")

from pdrkit.cli import main as cli_main  # noqa: E402
from pdrkit.io import read  # noqa: E402
from pdrkit.live.messages import SENSOR_FIELDS, PushMessage  # noqa: E402
from pdrkit.live.phyphox import PhyphoxPoller, get_query, rows_from_get, streams_from_config  # noqa: E402
from pdrkit.pipeline import run  # noqa: E402

from conftest import corpus_path  # noqa: E402
from test_live import FINISH_TIMEOUT_S, comparable_outputs, live_server, stored_rows, wait_finished  # noqa: E402

RECORDING = "phyphox/tclack88-45steps"
#: (phyphox source, CSV file of the export, time buffer, output -> (buffer, CSV column index)).
EXPERIMENT = [
    ("accelerometer", "45_Accelerometer.csv", "acc_time", {"x": ("accX", 1), "y": ("accY", 2), "z": ("accZ", 3)}),
    ("gyroscope", "Gyroscope.csv", "gyr_time", {"x": ("gyrX", 1), "y": ("gyrY", 2), "z": ("gyrZ", 3)}),
    ("magnetic_field", "Magnetometer.csv", "mag_time", {"x": ("magX", 1), "y": ("magY", 2), "z": ("magZ", 3)}),
    ("location", "Location.csv", "loc_time", {"lat": ("locLat", 1), "lon": ("locLon", 2), "z": ("locZ", 3),
                                               "v": ("locV", 4), "dir": ("locDir", 5),
                                               "accuracy": ("locAccuracy", 6), "zAccuracy": ("locZAccuracy", 7)}),
]


def fmt(v: float) -> str:
    """A number as phyphox prints it in /get (8 significant digits; NaN as null)."""
    return "null" if not math.isfinite(v) else f"{v:.7E}"


class PhyphoxStandIn:
    """The recording's buffers, filled up to the experiment time (``speed`` times real time after
    ``/control?cmd=start``); the measurement pauses itself after the last sample."""

    def __init__(self, folder: Path, speed: float):
        self.speed, self.started, self.session = speed, None, "5e3a1c"
        self.buffers: dict[str, list] = {}
        self.inputs = []
        for source, fname, tbuf, outputs in EXPERIMENT:
            df = pd.read_csv(folder / fname)
            self.buffers[tbuf] = df.iloc[:, 0].astype(float).tolist()
            for buf, col in outputs.values():
                self.buffers[buf] = df.iloc[:, col].astype(float).tolist()
            self.inputs.append({"source": source, "outputs": [{k: b} for k, (b, _) in outputs.items()] + [{"t": tbuf}]})
        self.time_buffer_of = {b: tbuf for _, _, tbuf, outs in EXPERIMENT for b in [tbuf, *(x for x, _ in outs.values())]}
        meta = pd.read_csv(folder / "meta" / "time.csv")
        self.start_system_s = float(meta.iloc[0, 2])
        self.end_t = max(self.buffers[tbuf][-1] for _, _, tbuf, _ in EXPERIMENT)
        self.lock = threading.Lock()

    def now(self) -> float:
        return 0.0 if self.started is None else (time.monotonic() - self.started) * self.speed

    def filled(self, buf: str, t_exp: float) -> int:
        times = self.buffers[self.time_buffer_of[buf]]
        return sum(1 for t in times if t <= t_exp)

    def measuring(self) -> bool:
        return self.started is not None and self.now() <= self.end_t

    def get(self, query: str) -> str:
        t_exp = min(self.now(), self.end_t + 1.0)
        parts = {}
        for name, value in urllib.parse.parse_qsl(query, keep_blank_values=True):
            data = self.buffers[name][:self.filled(name, t_exp)]
            if value == "full":
                mode, out = "full", data
            elif value == "":
                mode, out = "single", data[-1:]
            else:
                thr, _, ref = value.partition("|")
                thr = float(thr)
                thr += 10 ** math.floor(math.log10(abs(thr) / 1e7)) if thr else 0.0
                refdata = self.buffers[ref or name][:len(data)]
                mode, out = "partial", [v for v, r in zip(data, refdata) if r > thr]
            parts[name] = '{"size":0,"updateMode":"%s", "buffer":[%s]}' % (mode, ",".join(fmt(v) for v in out))
        status = {"session": self.session, "measuring": self.measuring(), "timedRun": False, "countDown": 0}
        return '{"buffer":{\n' + ",\n".join(f'"{k}":{v}' for k, v in parts.items()) + "\n},\n\"status\":" + json.dumps(status) + "\n}\n"

    def time_events(self) -> list:
        if self.started is None:
            return []
        ev = [{"event": "START", "experimentTime": 0.0, "systemTime": self.start_system_s}]
        if not self.measuring():
            ev.append({"event": "PAUSE", "experimentTime": self.end_t, "systemTime": self.start_system_s + self.end_t})
        return ev

    def expected_rows(self) -> dict:
        """What the phone served, as pdrkit must store it: Sensor Logger CSV rows (strings), by sensor."""
        push = {"accelerometer": "totalacceleration", "gyroscope": "gyroscope", "magnetic_field": "magnetometer",
                "location": "location"}
        out = {}
        for source, _, tbuf, outputs in EXPERIMENT:
            name = push[source]
            fields = SENSOR_FIELDS[name][1]
            phy = {"z": "z", "y": "y", "x": "x", "latitude": "lat", "longitude": "lon", "altitude": "z",
                   "speed": "v", "bearing": "dir", "horizontalAccuracy": "accuracy", "verticalAccuracy": "zAccuracy"}
            rows = []
            for i, t in enumerate(self.buffers[tbuf]):
                t8 = float(fmt(t))
                ns = round(self.start_system_s * 1000) * 10**6 + round(t8 * 1e9)
                cells = [str(ns)]
                for f in fields:
                    key = phy.get(f)
                    cells.append("" if key not in outputs else repr(float(fmt(self.buffers[outputs[key][0]][i]))))
                rows.append(cells)
            out[name] = sorted(rows)
        return out


@contextlib.contextmanager
def phyphox_stand_in(folder: Path, speed: float):
    phone = PhyphoxStandIn(folder, speed)

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            u = urllib.parse.urlsplit(self.path)
            with phone.lock:
                if u.path == "/get":
                    body = phone.get(u.query)
                elif u.path == "/config":
                    body = json.dumps({"crc32": "0", "title": "stand-in", "category": "Raw Sensors",
                                       "buffers": [{"name": b, "size": 0} for b in phone.buffers],
                                       "inputs": phone.inputs, "export": []})
                elif u.path == "/time":
                    body = json.dumps(phone.time_events())
                elif u.path == "/meta":
                    body = json.dumps({"version": "1.1.11", "deviceModel": "stand-in"})
                elif u.path == "/control" and "cmd=start" in u.query:
                    if phone.started is None:
                        phone.started = time.monotonic()
                    body = '{"result": true}'
                else:
                    self.send_error(404)
                    return
            data = body.encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    try:
        yield phone, f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        th.join(10)


@pytest.mark.corpus
def test_phyphox_polling_stores_the_served_samples_and_runs_like_pdrkit_run(tmp_path):
    """The server starts the stand-in's measurement, polls it every 0.2 s while it serves a real
    phyphox walk at 8x real time, and ends the session 1.5 s after the samples stop: the stored
    recording holds exactly the samples served (every row, as text; times from the START event's
    system time), the session's outputs are those of `pdrkit run` on the stored recording, and
    the live count is within the issue's tolerance (2 % or 2 steps) of that run."""
    folder = corpus_path(RECORDING)
    with phyphox_stand_in(folder, speed=8.0) as (phone, url):
        with live_server(tmp_path / "out", idle_s=1.5, phyphox=(url,), phyphox_period_s=0.2) as (srv, _):
            deadline = time.monotonic() + FINISH_TIMEOUT_S
            while not srv.sessions or phone.measuring() or phone.started is None:
                assert time.monotonic() < deadline, "the stand-in was not started or did not finish"
                time.sleep(0.1)
            wait_finished(srv)
            st = srv.status_dict()
    poll = st["phyphox"][0]
    assert poll["error"] is None and poll["polls"] >= 10, poll  # incremental reads, not one full read
    assert len(st["sessions"]) == 1, st["sessions"]
    ses = st["sessions"][0]
    assert ses["state"] == "done", ses
    assert ses["messages"] >= 5 and ses["duplicates"] == 0, ses
    sdir = tmp_path / "out" / ses["device_id"] / ses["session_id"]
    assert sdir.parent.parent == tmp_path / "out" and ses["session_id"] == "phyphox-5e3a1c"
    assert stored_rows(sdir) == phone.expected_rows()
    assert cli_main(["run", str(sdir / "recording"), "--out", str(tmp_path / "run"), "--no-figures"]) == 0
    assert comparable_outputs(sdir) == comparable_outputs(tmp_path / "run")
    offline = ses["result"]["steps"]
    assert abs(ses["steps_live"] - offline) <= max(2, 0.02 * offline), (ses["steps_live"], offline)
    # The phone's own export gives the same count (the stored values are its 8-digit prints).
    assert offline == run(read(folder)).summary()["steps"]


@pytest.mark.corpus
def test_phyphox_session_resumes_after_a_restart_without_repeats(tmp_path):
    """The server is stopped while the phone measures and started again on the same folder: the
    new poller reads the phone's buffers from the start, and only the samples after those already
    stored are appended, so the session holds every served sample once."""
    folder = corpus_path(RECORDING)
    out = tmp_path / "out"
    with phyphox_stand_in(folder, speed=4.0) as (phone, url):
        with live_server(out, idle_s=1.5, phyphox=(url,), phyphox_period_s=0.2) as (srv, _):
            deadline = time.monotonic() + FINISH_TIMEOUT_S
            while not srv.sessions or next(iter(srv.sessions.values())).messages < 3:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        assert phone.measuring()  # stopped mid-walk
        with live_server(out, idle_s=1.5, phyphox=(url,), phyphox_period_s=0.2) as (srv, _):
            deadline = time.monotonic() + FINISH_TIMEOUT_S
            while phone.measuring():
                assert time.monotonic() < deadline
                time.sleep(0.1)
            wait_finished(srv)
            st = srv.status_dict()
    assert len(st["sessions"]) == 1 and st["sessions"][0]["state"] == "done", st["sessions"]
    ses = st["sessions"][0]
    sdir = out / ses["device_id"] / ses["session_id"]
    assert stored_rows(sdir) == phone.expected_rows()
    ids = [int(x) for x in (sdir / "messages.log").read_text().split()]
    assert ids == list(range(len(ids)))


class _Poller:
    """What :meth:`LiveServer.ingest_polled` asks of a phyphox poller: its session id, and
    :meth:`new_session` (a restarted server's poller starts again at ``clears = 0``)."""

    def __init__(self):
        self.clears = 0

    @property
    def session_id(self) -> str:
        return "phyphox-x" if not self.clears else f"phyphox-x-c{self.clears}"

    def new_session(self):
        self.clears += 1


def _polled(n: int) -> PushMessage:
    """A poll of the whole buffer: ``n`` accelerometer samples at 50 Hz, as the first read of a
    (restarted) poller returns them."""
    t0 = 1_700_000_000 * 10**9
    rows = [(t0 + i * 20_000_000, 9.81, 0.1 * math.sin(i / 5), 0.0) for i in range(n)]
    return PushMessage(0, "phyphox-x", "phyphox-phone", {"totalacceleration": rows}, {})


def test_phyphox_restart_after_an_idle_end_stores_every_sample_once(tmp_path):
    """The phone paused past ``idle_s`` (its session ended, a follow-on session took the rest), then
    the server restarted: its new poller starts at the ended session again.  The rows already
    stored by either session are not stored again and the rest are appended to the follow-on
    session (the whole poll was dropped as a repeat: 5 s of samples lost)."""
    out = tmp_path / "out"
    with live_server(out, idle_s=0.3) as (srv, _):
        poller = _Poller()
        srv.ingest_polled(_polled(100), poller)
        deadline = time.monotonic() + FINISH_TIMEOUT_S
        while srv.sessions[("phyphox-phone", "phyphox-x")].state == "live":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        srv.ingest_polled(_polled(200), poller)  # resumed: a new session for what follows
        assert poller.session_id == "phyphox-x-c1"
    with live_server(out, idle_s=60) as (srv, _):
        assert srv.sessions[("phyphox-phone", "phyphox-x-c1")].state == "live"
        srv.ingest_polled(_polled(300), _Poller())
        counts = {k[1]: s.store.message_ids for k, s in srv.sessions.items()}
    stored = {name: stored_rows(out / "phyphox-phone" / name)["totalacceleration"] for name in ("phyphox-x", "phyphox-x-c1")}
    assert len(stored["phyphox-x"]) == 100 and len(stored["phyphox-x-c1"]) == 200
    times = sorted(int(r[0]) for rows in stored.values() for r in rows)
    assert times == [int(r[0]) for r in _polled(300).rows["totalacceleration"]]  # every sample, once
    assert sorted(counts["phyphox-x-c1"]) == [0, 1]


def test_rows_from_get_drops_repeats_and_sees_a_clear():
    """phyphox's nudged threshold can return the last sample again (its time printed to 8 digits):
    it is dropped; a buffer that comes back whole after an incremental read means the data were
    cleared on the phone."""
    config = {"inputs": [{"source": "gyroscope", "outputs": [{"x": "gx"}, {"y": "gy"}, {"z": "gz"}, {"t": "gt"}]},
                         {"source": "light", "outputs": [{"x": "lux"}, {"t": "lt"}]}]}
    streams = streams_from_config(config)
    assert [s.name for s in streams] == ["gyroscope"]
    assert get_query(streams, {}) == "gt=full&gz=full&gy=full&gx=full"
    assert get_query(streams, {"gt": 1.5}) == "gt=1.5&gz=1.5|gt&gy=1.5|gt&gx=1.5|gt"
    events = [{"event": "START", "experimentTime": 0.0, "systemTime": 1700000000.123}]

    def doc(times, mode="partial"):
        b = {"gt": times, "gx": [1.0] * len(times), "gy": [2.0] * len(times), "gz": [3.0] * len(times)}
        return {"buffer": {k: {"size": 0, "updateMode": mode, "buffer": v} for k, v in b.items()}}

    rows, last, cleared = rows_from_get(doc([0.1, 0.2], "full"), streams, {}, events)
    assert rows["gyroscope"] == [(1700000000123000000 + 100000000, 3.0, 2.0, 1.0),
                                 (1700000000123000000 + 200000000, 3.0, 2.0, 1.0)]
    assert last == {"gt": 0.2} and not cleared
    rows, last, cleared = rows_from_get(doc([0.2, 0.3]), streams, last, events)
    assert [r[0] for r in rows["gyroscope"]] == [1700000000423000000] and last == {"gt": 0.3} and not cleared
    rows, last, cleared = rows_from_get(doc([0.05], "full"), streams, last, events)
    assert cleared


def test_phyphox_url_is_checked():
    with pytest.raises(ValueError, match="--phyphox"):
        PhyphoxPoller("ftp://phone:8080")
    assert PhyphoxPoller("192.168.1.20:8080").url == "http://192.168.1.20:8080"
