"""pdrkit live and replay: a real server on loopback (uvicorn in a thread, or `pdrkit live` in a
subprocess), real corpus walks replayed through it, the stored recording compared sample by sample
with what was sent, and the bad-input cases."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

uvicorn = pytest.importorskip("uvicorn")

from pdrkit.cli import main as cli_main  # noqa: E402
from pdrkit.io import read  # noqa: E402
from pdrkit.live.messages import SENSOR_FIELDS, PushError, parse_message  # noqa: E402
from pdrkit.live.replay import post, push_messages, send  # noqa: E402
from pdrkit.live.server import LiveServer, ServerSettings  # noqa: E402
from pdrkit.live.stream import CAUSAL_HEADING, StreamingPipeline, StreamSettings, latency_summary  # noqa: E402
from pdrkit.pipeline import run  # noqa: E402
from pdrkit.simulate import simulate_walk  # noqa: E402

from conftest import chromium_driver, corpus_path  # noqa: E402

#: Bounded waits, s.
START_TIMEOUT_S = 20.0
FINISH_TIMEOUT_S = 120.0


@contextlib.contextmanager
def live_server(out, **settings):
    """A LiveServer on a free loopback port, served by uvicorn in a thread; yields (server, base URL)."""
    srv = LiveServer(out, ServerSettings(figures=False, **settings))
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(srv.app, log_level="warning", timeout_graceful_shutdown=2))
    th = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    deadline = time.monotonic() + START_TIMEOUT_S
    while not server.started:
        assert time.monotonic() < deadline, "server did not start"
        time.sleep(0.01)
    try:
        yield srv, f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        th.join(FINISH_TIMEOUT_S)
        assert not th.is_alive()


def wait_finished(srv: LiveServer):
    deadline = time.monotonic() + FINISH_TIMEOUT_S
    while any(s.state in ("live", "finishing") for s in srv.sessions.values()):
        assert time.monotonic() < deadline, "session did not finish"
        time.sleep(0.05)


def sent_rows(messages) -> dict:
    """Sensor name -> sorted list of the CSV rows (as strings) the messages hold, one per sample."""
    out = {}
    for m in messages:
        for e in m["payload"]:
            fields = SENSOR_FIELDS[e["name"]][1]
            row = [str(e["time"])] + ["" if f not in e["values"] else repr(float(e["values"][f])) for f in fields]
            out.setdefault(e["name"], []).append(row)
    return {k: sorted(v) for k, v in out.items()}


def stored_rows(session_dir: Path) -> dict:
    out = {}
    for name, (fname, fields, _) in SENSOR_FIELDS.items():
        f = session_dir / "recording" / fname
        if f.is_file():
            with open(f, newline="") as fh:
                rows = list(csv.reader(fh))
            assert rows[0] == ["time", *fields]
            out[name] = sorted(rows[1:])
    return out


def comparable_outputs(d: Path) -> dict:
    """run's output files of a folder; summary.json without its timings."""
    files = {}
    for p in sorted(d.iterdir()):
        if p.is_file() and p.name not in ("messages.log", "ended"):
            if p.name == "summary.json":
                s = json.loads(p.read_text())
                s.pop("timings_s", None)
                files[p.name] = s
            else:
                files[p.name] = p.read_bytes()
    return files


# -- messages: every rejection reason, without a server ---------------------------------------

@pytest.mark.parametrize("body, reason", [
    (b'{"messageId": 1, "sessionId": "s", "payload": [', "bad_json"),
    (b'\xff\xfe', "bad_json"),
    (b'[1, 2]', "wrong_type"),
    (b'[' * 200_000, "bad_json"),  # nested past the interpreter's recursion limit
    (b'{"messageId": "1", "sessionId": "s", "payload": []}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": {}}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": "5", "values": {"x": 1, "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": "1", "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": 1, "y": 2}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": NaN, "y": 2, "z": 3}}]}', "non_finite"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": 1e999, "y": 2, "z": 3}}]}', "non_finite"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": 1%s, "y": 2, "z": 3}}]}' % (b"0" * 400), "non_finite"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": true, "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": {"x": null, "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": -5, "values": {"x": 1, "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5.0, "values": {"x": 1, "y": 2, "z": 3}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": "gyroscope", "time": 5, "values": [1, 2, 3]}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [{"name": ["gyroscope"], "time": 5, "values": {"x": 1}}]}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "../../etc", "payload": []}', "bad_id"),
    (b'{"messageId": 1, "sessionId": "..", "payload": []}', "bad_id"),
    (b'{"messageId": 1, "sessionId": "s", "deviceId": "a/b", "payload": []}', "bad_id"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [], "end": "false"}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [], "end": 1}', "wrong_type"),
    (b'{"messageId": 1, "sessionId": "s", "payload": [], "end": [0]}', "wrong_type"),
])
def test_parse_message_rejects_with_reason(body, reason):
    with pytest.raises(PushError) as e:
        parse_message(body)
    assert e.value.reason == reason
    assert "\n" not in str(e.value)


def test_parse_message_counts_unknown_sensors_and_keeps_rows():
    m = parse_message(json.dumps({"messageId": 3, "sessionId": "a-1", "deviceId": "d", "payload": [
        {"name": "battery", "time": 1, "values": {"level": 0.5}},
        {"name": "gyroscope", "time": 7, "values": {"x": 0.1, "y": 0.2, "z": 0.3}},
        {"name": "location", "time": 8, "values": {"latitude": 1.5, "longitude": 2.5}},
    ]}).encode())
    assert m.unknown == {"battery": 1}
    assert m.rows["gyroscope"] == [(7, 0.3, 0.2, 0.1)]
    assert m.rows["location"][0][-2:] == (2.5, 1.5) and m.rows["location"][0][1] is None
    assert m.n_samples == 2


def test_parse_message_fast_path_gives_the_checked_rows():
    """The inline path for the common entry returns what the checked path (_row) returns, on every
    sensor and on entries each path must hand on (ints, huge ints, optional fields missing)."""
    from pdrkit.live.messages import _row
    rng = np.random.default_rng(5)
    payload = []
    for name, (_, fields, _opt) in SENSOR_FIELDS.items():
        for k in range(20):
            vals = {f: float(rng.normal(0, 10.0 ** rng.integers(-3, 6))) for f in fields}
            if k % 4 == 1:
                vals[fields[0]] = int(rng.integers(-10**6, 10**6))  # a JSON integer
            if k % 4 == 2:
                vals[fields[-1]] = 2**1000  # an integer a float holds, past the fast path's bound
            if k % 4 == 3 and _opt:
                vals.pop(_opt[0])
            payload.append({"name": name, "time": int(rng.integers(0, 2**62)), "values": vals})
    m = parse_message(json.dumps({"messageId": 0, "sessionId": "s", "payload": payload}).encode())
    expect: dict = {}
    for i, item in enumerate(json.loads(json.dumps(payload))):
        name, row = _row(item, i)
        expect.setdefault(name, []).append(row)
    assert m.rows == expect
    assert all(type(v) is float for rows in m.rows.values() for r in rows for v in r[1:] if v is not None)


# -- the streaming pipeline on a synthetic walk with exact truth ------------------------------

def test_streaming_steps_match_truth_with_bounded_latency():
    """A 60 s synthetic walk at 100 Hz (standing for its first 4 s) fed in 1 s batches in shuffled
    order within each second of arrival: the live count equals the true count within 2 steps (the
    offline detector's own tolerance on this walk is checked beside it), and every step, the first
    ones of the bout too (which the offline rule of 5 steps in a row alone would hold back for 4
    more steps), is counted within the stated bound (2 s of recording time), never before the data
    reach ``latency_s`` past it, the median within ``latency_s`` plus one batch."""
    walk = simulate_walk(duration_s=60.0, rate_hz=100.0, seed=4)
    t0 = 1_700_000_000_000_000_000
    ns = t0 + (walk.t_s * 1e9).round().astype("int64")
    p = StreamingPipeline()
    rng = random.Random(0)
    for k in range(int(walk.t_s[-1]) + 1):
        sel = (walk.t_s >= k) & (walk.t_s < k + 1)
        acc = [(int(t), *v[::-1]) for t, v in zip(ns[sel], walk.acc_mps2[sel].tolist())]
        gyro = [(int(t), *v[::-1]) for t, v in zip(ns[sel], walk.gyro_radps[sel].tolist())]
        rng.shuffle(acc)
        p.add("totalacceleration", acc)
        p.add("gyroscope", gyro)
    n_true = len(walk.step_t_s)
    assert abs(p.steps - n_true) <= 2, (p.steps, n_true)
    s = StreamSettings()
    lat = p.step_latencies()
    assert lat.t_s.size == p.steps and lat.t_s[0] == pytest.approx(walk.step_t_s[0], abs=0.1)
    assert lat.data_s.min() >= s.latency_s - 1e-9
    assert lat.data_s.max() <= s.bound_s, (lat.t_s[lat.data_s.argmax()], lat.data_s.max())
    assert latency_summary(lat, s.bound_s)["over_bound"] == 0
    # The wall latency holds only for a sender in real time on the server's clock: a replay of a 2023
    # recording said 114 million s (a docs audit helper); now None, and why.
    real = latency_summary(lat, s.bound_s, t0_unix_s=float(np.median(lat.wall_unix_s - lat.t_s)) - 0.5)
    assert real["wall_median_s"] == pytest.approx(0.5, abs=1e-3) and "wall_note" not in real
    old = latency_summary(lat, s.bound_s, t0_unix_s=1.68e9)
    assert old["wall_median_s"] is None and "a replay" in old["wall_note"]
    assert np.median(lat.data_s) <= s.latency_s + 1.0, np.median(lat.data_s)
    assert len(p.positions()[0]) == p.steps + 1
    p.flush()
    assert p.steps == len(p.track.step_t_s)


@pytest.mark.corpus
def test_streaming_count_is_reconciled_with_the_whole_session():
    """An IPIN 2023 loop starts with a minute of magnetometer calibration and standing: a 60 s
    window holding only that motion cannot tell that it is weak and irregular next to the walk
    (the offline detector drops it), and the windowed count alone ended 9 steps over `pdrkit run`.
    Fed in 1 s batches, the live count just before the end is within the issue's tolerance (2 %
    or 2 steps) of the offline count, it equals it after the end (the last run covers the whole
    session), and the whole-session reruns follow a geometric schedule (few, not one per batch)."""
    rec = read(corpus_path("getsensordata/ipin2023/IPIN2023_T3_TrainingTrial04_repetition01.txt"))
    offline = run(rec).summary()["steps"]
    p = StreamingPipeline()
    msgs = push_messages(rec, batch_s=1.0, end=False)
    for m in msgs:
        p.add_payload(m["payload"])
    assert abs(p.steps - offline) <= max(2, 0.02 * offline), (p.steps, offline)
    s = StreamSettings()
    span = msgs[-1]["t_end_s"]
    bound = 1 + math.log(span / s.reconcile_min_s) / math.log(1 + s.reconcile_growth) + span / s.reconcile_min_s / 4
    assert 2 <= p.track.reconciled <= bound, (p.track.reconciled, bound)
    p.flush()
    assert p.steps == offline
    assert len(p.positions()[0]) == offline + 1


def _app_batches(folder: Path, files: dict, batch_s: float = 1.0) -> list:
    """A Sensor Logger export's rows as the app pushes them (entry name per file, values keyed by
    the export's columns), in batches of ``batch_s`` seconds."""
    entries = []
    for fname, name in files.items():
        with open(folder / fname, newline="") as fh:
            for row in csv.DictReader(fh):
                t = int(row.pop("time"))
                row.pop("seconds_elapsed", None)
                entries.append((t, {"name": name, "time": t, "values": {k: float(v) for k, v in row.items() if v}}))
    entries.sort(key=lambda e: e[0])
    first, out = entries[0][0], {}
    for t, e in entries:
        out.setdefault(int((t - first) // int(batch_s * 1e9)), []).append(e)
    return [out[k] for k in sorted(out)]


@pytest.mark.corpus
@pytest.mark.parametrize("rel, sign", [("sensorlogger/inhand-20-steps-Zyf", 1.0), ("sensorlogger/inhand-28-steps-Ido", -1.0)])
def test_live_sums_the_apps_accelerometer_and_gravity(rel, sign):
    """What the app sends: `accelerometer` (gravity excluded) and `gravity`, never
    `totalacceleration` on an iPhone (nor on Android unless that sensor is on).  The live steps,
    heading and track are those of the same samples sent as their gravity-inclusive sum, in
    Android's sign: the iPhone's (CoreMotion's, "Standardise Units & Frames" off) is negated, as its
    gravity against the orientation quaternion shows; after the end the count is `pdrkit run`'s.
    Before this, the live count stayed 0 and the heading relative."""
    folder = corpus_path(rel)
    motion = {"Gyroscope.csv": "gyroscope", "Orientation.csv": "orientation"}
    if (folder / "Magnetometer.csv").is_file():
        motion["Magnetometer.csv"] = "magnetometer"
    app = _app_batches(folder, {"Accelerometer.csv": "accelerometer", "Gravity.csv": "gravity", **motion})
    total = []
    for batch in app:  # the two tables share their times in both exports
        g = {e["time"]: e["values"] for e in batch if e["name"] == "gravity"}
        total.append([e for e in batch if e["name"] not in ("accelerometer", "gravity")]
                     + [{"name": "totalacceleration", "time": e["time"],
                         "values": {k: sign * (e["values"][k] + g[e["time"]][k]) for k in "xyz"}}
                        for e in batch if e["name"] == "accelerometer"])
    a, b = StreamingPipeline(), StreamingPipeline()
    for ma, mb in zip(app, total):
        a.add_payload(ma)
        b.add_payload(mb)
    assert a.steps == b.steps > 0
    assert a.track.heading_reference == b.track.heading_reference
    a.flush()
    b.flush()
    assert a.step_times() == b.step_times() and a.steps == run(read(folder)).summary()["steps"]
    np.testing.assert_array_equal(a.heading_at(np.array(a.step_times())), b.heading_at(np.array(b.step_times())))
    np.testing.assert_array_equal(a.positions()[0], b.positions()[0])


@pytest.mark.corpus
def test_live_track_uses_the_causal_heading_filter_and_the_default_step_lengths():
    """Sensor Logger `inhand-20-steps-Zyf` (magnetometer, no GPS) in 1 s batches: after the end,
    the live steps have `pdrkit run`'s step lengths (the default model, to rounding) and the live
    track follows `pdrkit run`'s track with the causal heading filter (``smoother=None``: compass
    updates) within 0.5 m at every step (5 % of the 9.3 m walked: the live track takes the heading
    at each step's time, the run's track its mean over the step), in the magnetic frame; just
    before the end, it already ends within 1 m of it."""
    rec = read(corpus_path("sensorlogger/inhand-20-steps-Zyf"))
    res = run(rec, heading_options={"settings": CAUSAL_HEADING})
    ref = res.tracks["fused"]
    p = StreamingPipeline()
    for m in push_messages(rec, batch_s=1.0, end=False):
        p.add_payload(m["payload"])
    east, north = p.positions()
    assert math.hypot(east[-1] - ref.east_m[-1], north[-1] - ref.north_m[-1]) <= 1.0
    p.flush()
    ts = np.array(p.step_times())
    assert res.distance_source == "default"
    np.testing.assert_allclose(p.step_lengths_m(ts), res.step_lengths_m, atol=1e-9)
    east, north = (np.array(x) for x in p.positions())
    assert east.size == ref.east_m.size
    assert np.max(np.hypot(east - ref.east_m, north - ref.north_m)) <= 0.5
    assert p.track.heading_reference == res.heading.reference == "magnetic"


def test_live_heading_is_true_once_the_phone_pushes_a_fix(tmp_path):
    """A simulated 60 s walk (magnetometer, 1 Hz GPS at -37.8 deg, where the declination is about
    11 deg) replayed in 1 s batches: with its ``location`` entries the live heading is referred to
    true north, as `pdrkit run`'s, and after the end the live track follows the run's (causal
    filter) within 5 % of the distance walked at every step (the tolerance of the Sensor Logger
    test above); without them it is magnetic and rotated by the declination, off by more."""
    from pdrkit.simulate import simulate_walk, write_simulation

    rec = read(write_simulation(simulate_walk(duration_s=60, rate_hz=50, seed=2), tmp_path))
    res = run(rec, heading_options={"settings": CAUSAL_HEADING})
    ref, walked = res.tracks["fused"], res.summary()["distance_m"]
    off = {}
    for with_fix in (True, False):
        p = StreamingPipeline()
        for m in push_messages(rec, batch_s=1.0, end=False):
            p.add_payload([e for e in m["payload"] if with_fix or e["name"] != "location"])
        p.flush()
        east, north = (np.array(x) for x in p.positions())
        assert east.size == ref.east_m.size
        off[with_fix] = (p.track.heading_reference, float(np.max(np.hypot(east - ref.east_m, north - ref.north_m))))
    assert res.heading.reference == "true"
    assert off[True][0] == "true" and off[True][1] <= 0.05 * walked
    assert off[False][0] == "magnetic" and off[False][1] > 0.05 * walked


def test_earliest_fix_skips_what_the_readers_drop(tmp_path):
    from pdrkit.live.messages import PushMessage
    from pdrkit.live.server import _stored_rows
    from pdrkit.live.store import SessionStore
    from pdrkit.live.worker import earliest_fix

    def row(t, lat, lon, alt=None):  # a stored location row: time, 6 optional fields, altitude, lon, lat
        return (t, None, None, None, 5.0, None, None, alt, lon, lat)

    assert earliest_fix(None) is None and earliest_fix([]) is None
    # an earlier fix the pipeline would refuse (out of range) does not hide a later valid one
    assert earliest_fix([row(1, 95.0, 10.0), row(2, 48.0, 11.0)])[:3] == (2, 48.0, 11.0)
    assert earliest_fix([row(5, 0.0, 0.0), row(3, math.nan, 1.0), row(9, 48.1, 11.5, 520.0), row(7, 48.2, 11.6)]) \
        == (7, 48.2, 11.6, pytest.approx(math.nan, nan_ok=True))
    p = StreamingPipeline()
    for bad in ((1, 0.0, 0.0), (1, math.inf, 3.0), (1, 91.0, 3.0), (1, 3.0, -181.0)):
        p.add_fix(*bad)
    assert p._fix is None
    p.add_fix(20, 48.0, 11.0, 500.0)
    p._mag_cal = ("a calibration fitted without the model's field", 10.0)
    p.add_fix(10, 47.0, 10.0)  # earlier: replaces, and the calibration is fitted again
    assert p._mag_cal is None
    p._mag_cal = ("a calibration fitted with it", 10.0)
    p.add_fix(30, 46.0, 9.0)  # later: changes nothing
    assert p._fix[:3] == (10, 47.0, 10.0) and p._mag_cal is not None
    # a restarted server reads the fixes back from the stored Location.csv (empty optional cells)
    store = SessionStore(tmp_path, "d", "s")
    rows = [row(9, 48.1, 11.5, 520.0), row(7, 48.2, 11.6)]
    assert store.append(PushMessage(0, "s", "d", {"location": rows}, {}))
    assert _stored_rows(store)["location"] == rows
    # a line cut short by a kill mid-append is skipped on the restart, not fatal
    with open(store.recording / SENSOR_FIELDS["location"][0], "a") as fh:
        fh.write("11,,,,5.0,,,")
    assert _stored_rows(store)["location"] == rows
    assert earliest_fix(_stored_rows(store)["location"])[:3] == (7, 48.2, 11.6)


def test_live_snapshot_equals_the_step_by_step_computation(monkeypatch):
    """The snapshot computes each step's heading and length once (``step_table``) and hands the
    heading history to ``np.interp`` as arrays; it must equal the former computation: the track
    from ``heading_at``/``step_lengths_m`` on every step, the headings and lengths shown from them
    on the last ``MAX_TRACK_POINTS`` steps only, and ``heading_at`` from the history's lists,
    after each 1 s batch (the heading refit's branch included)."""
    import pdrkit.live.worker as W

    k = 15
    monkeypatch.setattr(W, "MAX_TRACK_POINTS", k)
    walk = simulate_walk(duration_s=40.0, rate_hz=50.0, seed=3)
    t_ns = (walk.t_s * 1e9).astype(np.int64) + 1_700_000_000 * 10**9
    p = StreamingPipeline()

    def heading_from_lists(ts):
        h = np.interp(ts, p._heading_t, p._heading)
        if p._fit is None:
            return h
        ft, fh = p._fit
        return np.where(ts <= ft[-1], np.interp(ts, ft, fh), fh[-1] + (h - np.interp(ft[-1], p._heading_t, p._heading)))

    compared = 0
    for lo in range(0, walk.t_s.size, 50):
        sl = slice(lo, lo + 50)
        for name, v in (("totalacceleration", walk.acc_mps2), ("magnetometer", walk.mag_uT), ("gyroscope", walk.gyro_radps)):
            p.add_arrays(name, t_ns[sl], v[sl][:, ::-1])
        if not p._heading_t:
            continue
        snap = W._snapshot(p, False)
        every = np.array(p.step_times(), dtype=float)
        h_all, len_all = p.heading_at(every), p.step_lengths_m(every)
        assert np.array_equal(h_all, heading_from_lists(every))
        east = np.concatenate([[0.0], np.cumsum(len_all * np.sin(h_all))]).tolist()
        north = np.concatenate([[0.0], np.cumsum(len_all * np.cos(h_all))]).tolist()
        tail = np.array(p.step_times()[-k:], dtype=float)
        assert snap["east_m"] == east[-k - 1:] and snap["north_m"] == north[-k - 1:]
        assert snap["step_t_s"] == np.round(tail, 3).tolist()
        assert snap["length_m"] == np.round(p.step_lengths_m(tail), 3).tolist()
        assert snap["heading_deg"] == np.round(np.degrees(p.heading_at(tail)) % 360.0, 1).tolist()
        compared += 1
    assert p._fit is not None and p.steps > 2 * k and compared > 30


def test_stream_workers_spread_sessions_and_keep_each_in_one_process():
    from pdrkit.live.worker import StreamWorkers

    with pytest.raises(ValueError, match="integer >= 1"):
        StreamWorkers(StreamSettings(), 0)
    with pytest.raises(ValueError, match="stream_workers"):
        ServerSettings(stream_workers=0)
    walk = simulate_walk(duration_s=20.0, rate_hz=50.0, seed=5)
    t_ns = (walk.t_s * 1e9).astype(np.int64) + 1_700_000_000 * 10**9
    rows = {"totalacceleration": [(int(t), *a[::-1]) for t, a in zip(t_ns, walk.acc_mps2.tolist())],
            "gyroscope": [(int(t), *g[::-1]) for t, g in zip(t_ns, walk.gyro_radps.tolist())]}
    half = {k: v[: len(v) // 2] for k, v in rows.items()}
    rest = {k: v[len(v) // 2:] for k, v in rows.items()}
    pool = StreamWorkers(StreamSettings(), 2, snapshot_period_s=0.05)
    try:
        keys = [("d", "a"), ("d", "b"), ("d", "c")]
        for key in keys:
            pool.feed(key, half)
        assert [pool._of[k] for k in keys] == [0, 1, 0]  # the fewest live sessions, ties to the first
        for key in keys:
            pool.feed(key, rest)
            pool.flush(key)
        assert pool._live == [0, 0]
        deadline = time.monotonic() + FINISH_TIMEOUT_S
        latest = {}
        while not all(latest.get(k, {}).get("flushed") for k in keys):
            assert time.monotonic() < deadline, "the workers did not flush every session"
            latest = pool.poll()
            time.sleep(0.05)
        assert pool.received >= len(keys) and pool.latest == latest
        # a session fed again after its flush goes back to its own process (whose queue keeps its
        # snapshots in order), so its old flushed snapshot cannot come after the new ones
        pool.feed(("d", "e"), half)  # the fewest open sessions: worker 0
        pool.feed(("d", "b"), half)  # was on worker 1; worker 0 would be the one with fewer
        assert pool._of[("d", "b")] == 1 and pool._live == [1, 1]
        deadline = time.monotonic() + FINISH_TIMEOUT_S
        while pool.poll().get(("d", "b"), {}).get("flushed", True):
            assert time.monotonic() < deadline, "no snapshot of the session fed again"
            time.sleep(0.05)
    finally:
        pool.close()
    with pytest.raises(ValueError, match="integer >= 1"):
        StreamWorkers(StreamSettings(), True)
    ref = StreamingPipeline()
    ref.add_arrays("totalacceleration", t_ns, walk.acc_mps2[:, ::-1])
    ref.add_arrays("gyroscope", t_ns, walk.gyro_radps[:, ::-1])
    ref.flush()
    assert {latest[k]["steps"] for k in keys} == {ref.steps} and ref.steps > 10


def test_replay_and_live_refuse_a_bad_url_or_port_as_bad_input(tmp_path, capsys):
    """A typo in --url or --port is exit 2 with one line naming it (was an internal error, exit 1),
    and the URL is checked before the recording is read."""
    missing = str(tmp_path / "not-read.csv")
    for url, says in (("notaurl", "http://HOST:PORT/push"), ("http://[::1", "not a URL"),
                      ("http://127.0.0.1:99999/push", "not a URL"), ("ftp://h/push", "http://HOST:PORT/push")):
        assert cli_main(["replay", missing, "--url", url]) == 2, url
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--url" in err and says in err, err
    for port in ("-5", "65536"):
        assert cli_main(["live", "--out", str(tmp_path / "out"), "--port", port]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--port" in err, err
    assert cli_main(["live", "--out", str(tmp_path / "out"), "--stream-workers", "0"]) == 2
    assert capsys.readouterr().err.strip() == "pdrkit live: error: --stream-workers must be >= 1; got 0"
    assert cli_main(["replay", missing, "--url", "http://127.0.0.1:1/pu sh"]) == 2
    assert "spaces or control characters" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_replay_to_a_server_that_is_not_pdrkit_is_a_one_line_refusal(tmp_path, capsys):
    """A push URL pointing at another HTTP server (HTML replies) is exit 2 with the reply's first
    line, not a JSON decoding traceback."""
    import http.server

    class Other(http.server.BaseHTTPRequestHandler):
        def do_POST(self):  # noqa: N802 (the http.server name)
            self.rfile.read(int(self.headers["Content-Length"]))
            body = b"<!doctype html>\n<title>Not here</title>\n"
            self.send_response(404)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *a):
            pass

    srv = http.server.HTTPServer(("127.0.0.1", 0), Other)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        assert post(f"http://127.0.0.1:{srv.server_port}/push", b"{}") == (404, {"message": "<!doctype html>"})
        walk = tmp_path / "walk"
        assert cli_main(["simulate", "--duration", "12", "--rate", "20", "--out", str(walk)]) == 0
        capsys.readouterr()
        rec = next(walk.glob("*.csv"))
        assert cli_main(["replay", str(rec), "--url", f"http://127.0.0.1:{srv.server_port}/push", "--speed", "inf"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "rejected with 404" in err, err
    finally:
        srv.shutdown()
        srv.server_close()
    from pdrkit.live.replay import _reply

    assert _reply(b"\x1c") == {"message": ""} and _reply(b"\xc2\xa0") == {"message": ""} and _reply(b"[1]") == {"message": [1]}
    # something that is not an HTTP server at all (a bad status line)
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(1)

    def not_http():
        conn, _ = lsock.accept()
        with conn:
            conn.recv(65536)
            conn.sendall(b"SSH-2.0-OpenSSH_9.2\r\n")

    th = threading.Thread(target=not_http, daemon=True)
    th.start()
    try:
        assert cli_main(["replay", str(rec), "--url", f"http://127.0.0.1:{lsock.getsockname()[1]}/push",
                         "--speed", "inf"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "cannot push message 0" in err, err
    finally:
        th.join(10)
        lsock.close()


# -- a real server: replays of corpus walks --------------------------------------------------

WALKS = ["sensorlogger/inhand-20-steps-Zyf", "seed/capstonewalk2_22steps.mat"]


@pytest.mark.corpus
@pytest.mark.parametrize("rel", WALKS)
def test_replay_reordered_duplicated_is_stored_sample_exact_and_runs_like_pdrkit_run(rel, tmp_path):
    rec = read(corpus_path(rel))
    msgs = push_messages(rec, batch_s=1.0, session_id="walk")
    body, end = msgs[:-1], msgs[-1]
    rng = random.Random(1)
    mixed = body + rng.sample(body, k=max(1, len(body) // 3))  # a third sent twice
    rng.shuffle(mixed)
    for i, m in enumerate(mixed):
        m = dict(m)
        m["t_end_s"] = i * 0.01  # as fast as the server answers, in the shuffled order
        mixed[i] = m
    with live_server(tmp_path / "out", idle_s=60) as (srv, base):
        send(mixed + [dict(end, t_end_s=0.0)], base + "/push", speed=1e6)
        wait_finished(srv)
        st = srv.status_dict()
    sdir = tmp_path / "out" / "replay" / "walk"
    assert stored_rows(sdir) == sent_rows(body)
    ses = st["sessions"][0]
    assert ses["state"] == "done", ses
    assert ses["duplicates"] == len(mixed) - len(body)
    assert st["samples_stored"] == sum(len(m["payload"]) for m in body)
    # The session's outputs are those of `pdrkit run` on the stored recording.
    assert cli_main(["run", str(sdir / "recording"), "--out", str(tmp_path / "run"), "--no-figures"]) == 0
    assert comparable_outputs(sdir) == comparable_outputs(tmp_path / "run")
    # The stored recording gives the original's step count offline.
    assert ses["result"]["steps"] == run(rec).summary()["steps"]


@pytest.mark.corpus
def test_a_session_ended_without_outputs_is_run_on_restart(tmp_path):
    """A server killed between a session's end mark and its outputs (`kill -9` during the offline
    run) left it 'failed' for ever, with no reason and every sample on disk.  Restarted, the server
    runs it again; a finished session comes back 'done' with its result."""
    rec = read(corpus_path("sensorlogger/inhand-20-steps-Zyf"))
    msgs = push_messages(rec, batch_s=1.0, session_id="cut")
    out = tmp_path / "out"
    with live_server(out, idle_s=60) as (srv, base):
        send(msgs, base + "/push", speed=float("inf"))
        wait_finished(srv)
        first = srv.status_dict()["sessions"][0]
    assert first["state"] == "done"
    d = out / "replay" / "cut"
    (d / "summary.json").unlink()  # what the kill leaves: the end mark, part of the outputs
    (d / "steps.csv").unlink()
    with live_server(out, idle_s=60) as (srv, base):
        wait_finished(srv)
        again = srv.status_dict()["sessions"][0]
    assert again["state"] == "done" and again["result"] == first["result"]
    assert json.loads((d / "summary.json").read_text())["steps"] == first["result"]["steps"] == run(rec).summary()["steps"]
    with live_server(out, idle_s=60) as (srv, base):
        done = srv.status_dict()["sessions"][0]
    assert done["state"] == "done" and done["result"]["steps"] == first["result"]["steps"]
    assert done["result"]["files"] == first["result"]["files"]
    # Killed after summary.json but before a file it lists (the report comes after it): run again too.
    (d / "track.csv").unlink()
    with live_server(out, idle_s=60) as (srv, base):
        wait_finished(srv)
        again = srv.status_dict()["sessions"][0]
    assert again["state"] == "done" and (d / "track.csv").is_file()


def test_replay_in_order_live_steps_within_two_percent_of_run(tmp_path):
    """In-order batches at 20x: the streaming count against `pdrkit run` on the original file
    (the issue's tolerance: 2 % or 2 steps)."""
    rel = "sensorlogger/inpocket-27-steps-Matan"
    rec = read(corpus_path(rel))
    offline = run(rec).summary()["steps"]
    msgs = push_messages(rec, batch_s=1.0, session_id="pocket")
    with live_server(tmp_path / "out", idle_s=60) as (srv, base):
        send(msgs, base + "/push", speed=20.0)
        wait_finished(srv)
        ses = srv.status_dict()["sessions"][0]
    assert abs(ses["steps_live"] - offline) <= max(2, 0.02 * offline), (ses["steps_live"], offline)
    assert ses["result"]["steps"] == offline


# -- bad input against a real server with a token ---------------------------------------------

def _raw_post(url, body: bytes, headers=None):
    req = urllib.request.Request(url, data=body, headers=headers or {}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        with e:
            return e.code, e.read()


def test_bad_input_is_4xx_counted_and_nothing_leaves_out(tmp_path):
    out = tmp_path / "out"
    good = json.dumps({"messageId": 0, "sessionId": "s1", "deviceId": "d1", "payload": [
        {"name": "gyroscope", "time": 1_700_000_000_000_000_000, "values": {"x": 0.0, "y": 0.0, "z": 0.1}}]}).encode()
    cases = [
        ("no token", "/push", good, {}, 401, "unauthorized"),
        ("wrong token", "/push?token=nope", good, {}, 401, "unauthorized"),
        ("wrong bearer", "/push", good, {"Authorization": "Bearer nope"}, 401, "unauthorized"),
        ("oversized", "/push?token=T", b"{" + b" " * 5000 + b"}", {}, 413, "too_large"),
        ("truncated", "/push?token=T", good[:-7], {}, 400, "bad_json"),
        ("wrong types", "/push?token=T", good.replace(b'"messageId": 0', b'"messageId": [0]'), {}, 400, "wrong_type"),
        ("nan", "/push?token=T", good.replace(b"0.1", b"NaN"), {}, 400, "non_finite"),
        ("traversal", "/push?token=T", good.replace(b'"s1"', b'"../../etc"'), {}, 400, "bad_id"),
    ]
    with live_server(out, token="T", max_body_bytes=4096, idle_s=60) as (srv, base):
        for label, path, body, headers, status, reason in cases:
            code, reply = _raw_post(base + path, body, headers)
            assert code == status, label
            assert json.loads(reply)["error"] == reason, label
        assert _raw_post(base + "/push", good, {"Authorization": "Bearer T"})[0] == 200
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(base + "/status", timeout=10)
        assert e.value.code == 401
        e.value.close()
        with urllib.request.urlopen(base + "/status?token=T", timeout=10) as r:
            st = json.loads(r.read())
    assert st["rejections"] == {"unauthorized": 4, "too_large": 1, "bad_json": 1, "wrong_type": 1,
                                "non_finite": 1, "bad_id": 1}
    assert st["samples_stored"] == 1
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert all(w == "out" or w.startswith("out/") for w in written), written
    assert not (tmp_path / "etc").exists()


# -- `pdrkit live` in a subprocess: killed mid-session and restarted ------------------------------

def _start_cli(out: Path, *extra, stderr=subprocess.DEVNULL, **popen):
    """`pdrkit live` in a subprocess (``popen``: more ``subprocess.Popen`` arguments), once it answers."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "pdrkit", "live", "--out", str(out), "--port", "0",
                             "--no-figures", *extra], stdout=subprocess.PIPE, stderr=stderr,
                            text=True, env=env, **popen)
    line = proc.stdout.readline()
    m = re.search(r"(http://[^/]+)/push", line)
    assert m, line
    base = m.group(1)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            urllib.request.urlopen(base + "/status", timeout=2).close()
            return proc, base
        except OSError:
            assert time.monotonic() < deadline and proc.poll() is None, "pdrkit live did not start"
            time.sleep(0.05)


def test_live_on_an_ipv6_address_prints_urls_that_replay_takes(tmp_path):
    """`--host ::1`: the printed push URL has the address in brackets, and `pdrkit replay` sends to it."""
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s6:
            s6.bind(("::1", 0))
    except OSError as e:
        pytest.skip(f"no IPv6 loopback on this machine ({e})")
    proc, base = _start_cli(tmp_path / "out", "--host", "::1")
    try:
        assert base.startswith("http://[::1]:")
        rel = corpus_path("sensorlogger/inhand-20-steps-Zyf")
        assert cli_main(["replay", str(rel), "--url", base + "/push", "--speed", "inf"]) == 0
    finally:
        _stop_cli(proc)


def _stop_cli(proc):
    """Ctrl-C, then kill if it has not stopped within 20 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)
    proc.stdout.close()


def _status(base):
    with urllib.request.urlopen(base + "/status", timeout=10) as r:
        return json.loads(r.read())



def test_sigterm_stops_the_server_cleanly(tmp_path):
    """A service manager's stop (SIGTERM to the process group: the server and its stream worker)
    ends `pdrkit live` as a stop, exit 0 and one line, after uvicorn's graceful shutdown (before:
    killed by the signal raised again, exit -15, and a "leaked semaphore" warning from the
    worker's queues); the worker ignores the signal and is stopped by the server."""
    proc, _ = _start_cli(tmp_path / "out", stderr=subprocess.PIPE, start_new_session=True)
    try:
        os.killpg(proc.pid, signal.SIGTERM)  # the server and its stream worker (a service manager's stop)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert err.strip() == "pdrkit live: stopped", err


def test_a_killed_server_leaves_no_worker_behind(tmp_path):
    """SIGKILL to the server (nothing of it runs to stop its stream worker): the worker sees it is
    orphaned and exits within a few seconds, instead of waiting for batches forever."""
    proc, base = _start_cli(tmp_path / "out")
    children = [int(c) for c in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
    workers = [c for c in children if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()]
    assert workers, children
    proc.kill()
    proc.wait(10)
    proc.stdout.close()
    deadline = time.monotonic() + 15
    while any(Path(f"/proc/{w}").exists() and "spawn_main" in Path(f"/proc/{w}/cmdline").read_text() for w in workers):
        assert time.monotonic() < deadline, "the stream worker outlived its killed server"
        time.sleep(0.1)


@pytest.mark.corpus
def test_kill_and_restart_loses_nothing_and_resumes(tmp_path):
    rec = read(corpus_path("sensorlogger/inhand-28-steps-Ido"))
    msgs = push_messages(rec, batch_s=1.0, session_id="resume")
    body, end = msgs[:-1], msgs[-1]
    half = len(body) // 2
    out = tmp_path / "out"
    proc, base = _start_cli(out)
    try:
        send(body[:half], base + "/push", speed=1e6)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
    proc, base = _start_cli(out)
    try:
        st = _status(base)
        assert st["sessions"][0]["state"] == "live"
        assert st["sessions"][0]["samples_stored"] == sum(len(m["payload"]) for m in body[:half])
        send(body, base + "/push", speed=1e6)  # the phone's first half again: all duplicates
        send([end], base + "/push", speed=1e6)
        deadline = time.monotonic() + FINISH_TIMEOUT_S
        while _status(base)["sessions"][0]["state"] in ("live", "finishing"):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        st = _status(base)
    finally:
        _stop_cli(proc)
    ses = st["sessions"][0]
    assert ses["state"] == "done"
    assert ses["duplicates"] == half
    assert stored_rows(out / "replay" / "resume") == sent_rows(body)
    assert json.loads((out / "replay" / "resume" / "summary.json").read_text())["steps"] == run(rec).summary()["steps"]


def test_beyond_loopback_a_token_is_generated_and_required(tmp_path):
    """Binding beyond loopback without --token: a token is generated, printed in the push URL, and
    required (the server is reached through loopback here)."""
    from pdrkit.cli.live import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")
    proc = subprocess.Popen([sys.executable, "-m", "pdrkit", "live", "--out", str(tmp_path / "out"), "--host",
                             "0.0.0.0", "--port", "0", "--no-figures"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r":(\d+)/push\?token=([A-Za-z0-9_\-]{16,})", line)
        assert m, line
        base = f"http://127.0.0.1:{m.group(1)}"
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                urllib.request.urlopen(f"{base}/status?token={m.group(2)}", timeout=2).close()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None
                time.sleep(0.05)
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(base + "/status", timeout=5)
        assert e.value.code == 401
        e.value.close()
    finally:
        _stop_cli(proc)


# -- the live page's event stream ------------------------------------------------------------

def test_events_stream_lists_the_session_and_its_track(tmp_path):
    walk = simulate_walk(duration_s=20.0, rate_hz=50.0, seed=2)
    t0 = 1_700_000_000_000_000_000
    payload = [{"name": "totalacceleration", "time": int(t0 + round(t * 1e9)), "values": {"x": a[0], "y": a[1], "z": a[2]}}
               for t, a in zip(walk.t_s.tolist(), walk.acc_mps2.tolist())]
    with live_server(tmp_path / "out", idle_s=60, event_period_s=0.2) as (srv, base):
        status, _ = post(base + "/push", json.dumps({"messageId": 0, "sessionId": "sse", "deviceId": "d",
                                                     "payload": payload}).encode())
        assert status == 200
        deadline = time.monotonic() + START_TIMEOUT_S
        while srv.status_dict()["sessions"][0]["steps_live"] <= 10:  # the stream worker is asynchronous
            assert time.monotonic() < deadline
            time.sleep(0.05)
        with urllib.request.urlopen(base + "/", timeout=10) as r:
            assert b"EventSource" in r.read()
        with urllib.request.urlopen(base + "/events", timeout=10) as r:
            line = r.readline()
            srv.stopping = True  # ends the stream so the server can stop
        ev = json.loads(line.decode().removeprefix("data: "))
    s = ev["sessions"][0]
    assert s["session_id"] == "sse" and s["steps_live"] > 10
    assert len(s["track"]["east_m"]) == s["steps_live"] + 1
    assert all(math.isfinite(x) for x in s["track"]["north_m"])


# -- the live page in headless Chromium while a replay runs -----------------------------------

_PAGE_STATE_JS = """
const rows = [...document.querySelectorAll('#sessions tr.session')].map(tr =>
    [...tr.children].map(td => td.textContent));
// Points in the Bokeh track figure's line and step-marker data sources (the report's figure).
const points = (typeof Bokeh === 'undefined') ? [] : Bokeh.documents.map(d => d.get_model_by_name('track_fused'))
    .filter(r => r).map(r => r.data_source.get_length());
const markers = (typeof Bokeh === 'undefined') ? [] : Bokeh.documents.map(d => d.get_model_by_name('steps'))
    .filter(r => r).map(r => r.data_source.get_length());
const canvases = document.querySelectorAll('#tracks .live-plot .bk-Figure, #tracks .live-plot div').length;
return {conn: document.getElementById('conn').textContent, rows: rows, points: points, markers: markers,
        bokeh: typeof Bokeh !== 'undefined', embedded: canvases};
"""


@pytest.mark.corpus
def test_live_page_in_headless_chromium_shows_the_session_and_its_track_growing(tmp_path):
    """`pdrkit live` in a subprocess (real uvicorn), its page opened in Debian's headless Chromium
    (the report test's driver, conftest.chromium_driver; host names blocked, the server reached by
    its loopback address) while a Sensor Logger walk is replayed at 2x real time: the page lists no
    session before the replay, then the session, with its step count and track points growing
    between reads while the replay runs, and finally the offline step count of `pdrkit run`.  The
    track is the HTML report's Bokeh track figure (BokehJS from the page itself: no network): the
    points of its line's and step markers' data sources grow between reads (the events stream
    into them), the markers one per live step."""
    rel = "sensorlogger/inhand-28-steps-Ido"
    rec = read(corpus_path(rel))
    offline = run(rec).summary()["steps"]
    msgs = push_messages(rec, batch_s=1.0, device_id="phone", session_id="page")
    driver = chromium_driver(offline=False, page_load_timeout_s=30.0)
    proc, base = _start_cli(tmp_path / "out", "--idle-s", "60")
    reads, errors = [], []
    try:
        driver.get(base + "/")
        deadline = time.monotonic() + START_TIMEOUT_S
        while not driver.execute_script(_PAGE_STATE_JS)["conn"].startswith("samples stored"):
            assert time.monotonic() < deadline, "the page's event stream did not connect"
            time.sleep(0.1)
        before = driver.execute_script(_PAGE_STATE_JS)
        sender = threading.Thread(target=lambda: errors.append(send(msgs, base + "/push", speed=2.0)), daemon=True)
        sender.start()
        deadline = time.monotonic() + FINISH_TIMEOUT_S
        while True:
            state = driver.execute_script(_PAGE_STATE_JS)
            reads.append((sender.is_alive(), state))
            if state["rows"] and state["rows"][0][2] in ("done", "failed"):
                break
            assert time.monotonic() < deadline, f"the page never showed the session done: {state}"
            time.sleep(0.25)
        sender.join(10)
        console = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    finally:
        driver.quit()
        _stop_cli(proc)
    assert before["rows"] == [] and before["points"] == [] and before["bokeh"]
    during = [s for alive, s in reads if alive and s["rows"]]
    assert during, "the session did not appear while the replay ran"
    assert during[0]["rows"][0][:2] == ["phone", "page"]
    steps = [int(s["rows"][0][5]) for s in during]
    points = [s["points"][0] for s in during if s["points"]]
    assert steps[-1] > steps[0] and points[-1] > points[0], (steps, points)  # it grew while the replay ran
    assert len(set(points)) >= 3, points  # over several updates, not in one jump
    assert any(s["embedded"] for s in during)
    last = [s for s in during if s["markers"]][-1]
    assert last["markers"][0] == last["points"][0] - 1 == int(last["rows"][0][5]), last
    final = reads[-1][1]["rows"][0]
    assert final[2] == "done" and int(final[7]) == offline, final
    assert console == []
