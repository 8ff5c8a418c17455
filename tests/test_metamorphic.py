"""Transformations of a recording that must not change the answer (metamorphic tests).

Each test here comes from a case a metamorphic audit found (session 15): the same walk delivered,
stamped or written another way that real loggers use gave a different, silently wrong result.
"""

from __future__ import annotations

import numpy as np
import pytest

import pdrkit
from conftest import corpus_path
from pdrkit import sanity
from pdrkit.recording import build_recording

HCU = "hcu-hamburg/EightExperiment"
OXFORD = "oxford-step/validation/user1_hand_1506421989895.csv"


def _raw(rec):
    return {n: (s.t_s.copy(), s.values.copy()) for n, s in rec.streams.items() if len(s)}


def _rebuilt(rec, streams):
    """A Recording from modified raw streams, through the sanity layer as a reader builds one."""
    meta = {k: v for k, v in rec.metadata.items() if k not in ("sanity", "clock_offset_s", "notes")}
    return build_recording(streams, source=rec.source + "#modified", format=rec.format,
                           reference=rec.reference, metadata=meta)


def _bursts(t, k, eps):
    """Times of samples delivered ``k`` at a time, each stamped on arrival (the burst's last
    sample's time) ``eps`` seconds after the one before."""
    i = np.arange(t.size)
    last = t[np.minimum((i // k) * k + k - 1, t.size - 1)]
    return last + (i % k) * eps


# --- batched delivery (sanity rule 6) ---------------------------------------------------------------

def test_a_stream_delivered_in_bursts_is_spread_not_dropped():
    # 100 Hz for 120 s, delivered 5 at a time, stamped 10 us apart: before, rule 8 took the median
    # step (10 us) for the period, judged the stream mostly gaps and dropped all of it.
    t = 50.0 + 0.01 * np.arange(12_000)
    v = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    c = sanity.clean_stream("accelerometer", _bursts(t, 5, 1e-5), v)
    kinds = {a.kind: a for a in c.actions}
    assert "samples dropped" not in kinds
    assert kinds["batched samples"].count == 12_000
    assert c.t.size == t.size and np.all(np.diff(c.t) > 0)
    # spread from each burst's arrival to the next's: every sample 40 ms late at most (the arrival
    # stamp is the burst's last sample's time), the intervals the period within rounding; the last
    # burst, with no next arrival, over five of the estimated period (windows of 64 samples, 12.8
    # bursts: within 2 %)
    late = c.t - t
    assert np.all((late[:-5] >= -1e-9) & (late[:-5] <= 0.04 + 1e-9))
    assert np.allclose(np.diff(c.t)[:-5], 0.01, atol=1e-6)
    assert np.allclose(np.diff(c.t)[-4:], 0.01, rtol=0.02)


@pytest.mark.parametrize("jitter", [0.0, 0.2, 0.45])
def test_a_jittered_stream_is_not_taken_for_bursts(jitter):
    # Android's delivery jitter: intervals of 10 ms +- up to 45 %, never under a quarter of the period.
    rng = np.random.default_rng(3)
    t = np.cumsum(0.01 * (1 + jitter * rng.uniform(-1, 1, 6000)))
    v = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    c = sanity.clean_stream("accelerometer", t, v)
    assert c.actions == () and np.array_equal(c.t, t)


@pytest.mark.parametrize("k, eps", [(2, 1e-4), (5, 1e-5), (10, 1e-4)])
def test_a_corpus_walk_delivered_in_bursts_counts_the_same_steps(k, eps):
    # The HCU figure-eight (222 steps, 129 s): every sensor delivered in bursts of k stamped eps
    # apart.  The steps are the same walk's; the distance within 0.1 % (each burst's samples are
    # re-timed evenly from its arrival, up to 0.1 s late, not at their own instants).
    rec = pdrkit.read(corpus_path(HCU))
    base = pdrkit.run(rec)
    streams = {n: (_bursts(t, k, eps), v) for n, (t, v) in _raw(rec).items()}
    new = pdrkit.run(_rebuilt(rec, streams))
    assert new.step_count == base.step_count == 222
    assert np.sum(new.step_lengths_m) == pytest.approx(np.sum(base.step_lengths_m), rel=1e-3)


def test_a_stretch_sampled_faster_is_not_a_burst():
    # 12 s at 1 kHz, a 20 s pause, then 100 Hz (a review helper's case): the 1 kHz steps were taken
    # for bursts (under 2 ms and a quarter of the 100 Hz period) and re-timed over 32 s, the pause
    # almost gone.  A run of more than 32 short steps is a faster stretch, not a burst.
    t = np.r_[np.arange(0.0, 12.0, 0.001), 32.0 + np.arange(0.0, 200.0, 0.01)]
    v = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    c = sanity.clean_stream("accelerometer", t, v)
    assert "batched samples" not in {a.kind for a in c.actions}
    assert np.array_equal(c.t, t)


def test_pairs_stamped_alike_by_a_millisecond_clock_are_both_kept():
    # Pairs delivered together and stamped by a 1 ms clock share a time: before, rule 6 kept the
    # first of each pair (half the samples, with their values) as same-time samples.
    t = 0.01 * np.arange(12_000)
    stamped = np.floor(t[(np.arange(t.size) // 2) * 2 + 1] * 1000.0) / 1000.0
    v = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    c = sanity.clean_stream("accelerometer", stamped, v)
    assert c.t.size == t.size and "batched samples" in {a.kind for a in c.actions}
    assert np.allclose(np.diff(c.t)[:-2], 0.01, atol=1e-3)


# --- generic CSV without units: the values and times say what the header does not ------------------

_CSV_NAMES = {"accelerometer": "acc", "gyroscope": "gyro", "magnetometer": "mag"}


def _write_generic(rec, path, *, time_header="t_s", time_of=lambda t: t, time_fmt="%.6f", scale=None):
    """The recording's accelerometer, gyroscope and magnetometer as a generic CSV without units in
    the header, one sensor per row (rows leave the other sensors' cells empty); ``scale`` divides a
    stream's values (the unit the file is written in)."""
    scale = scale or {}
    names = [n for n in _CSV_NAMES if n in rec.streams]
    header = [time_header] + [f"{_CSV_NAMES[n]}_{a}" for n in names for a in "xyz"]
    rows = []
    for j, n in enumerate(names):
        s = rec.streams[n]
        cells = np.full((len(s), 3 * len(names)), "", dtype=object)
        cells[:, 3 * j:3 * j + 3] = [[f"{x:.9g}" for x in row] for row in s.values / scale.get(n, 1.0)]
        times = [time_fmt % x for x in time_of(s.t_s)]
        rows += [(s.t_s[i], times[i], cells[i]) for i in range(len(s))]
    rows.sort(key=lambda r: r[0])
    with open(path, "w") as f:
        f.write(",".join(header) + "\n")
        for _, tt, cells in rows:
            f.write(tt + "," + ",".join(cells) + "\n")
    return path


@pytest.fixture(scope="module")
def hcu_csv_base(tmp_path_factory):
    rec = pdrkit.read(corpus_path(HCU))
    path = _write_generic(rec, tmp_path_factory.mktemp("csv") / "base.csv")
    res = pdrkit.run(pdrkit.read(path))
    assert res.step_count == 222
    return rec, res


@pytest.mark.parametrize("stream, unit, factor", [("accelerometer", "g", 9.80665),
                                                  ("gyroscope", "deg/s", np.pi / 180)])
def test_a_unitless_generic_csv_in_g_or_deg_per_s_is_read_so(tmp_path, hcu_csv_base, stream, unit, factor):
    # Before: an accelerometer in g (an iPhone's CoreMotion) under acc_x..z was read as m/s^2, and
    # the walk came out 49 % short (HCU: 135 -> 69 m) or with no steps at all; a gyroscope in deg/s
    # turned every compass-less heading 57 times too far.  Exit 0, no note, either way.
    rec, base = hcu_csv_base
    rec2 = pdrkit.read(_write_generic(rec, tmp_path / f"{stream}.csv", scale={stream: factor}))
    notes = rec2.metadata.get("notes", [])
    assert any(n.startswith(f"{stream}: no unit in the header") and f"read as {unit}" in n for n in notes), notes
    res = pdrkit.run(rec2)
    assert res.step_count == base.step_count
    assert np.sum(res.step_lengths_m) == pytest.approx(np.sum(base.step_lengths_m), rel=1e-4)
    h0, h1 = base.heading.gyroscope_rad, res.heading.gyroscope_rad
    assert np.max(np.abs(h1 - h0)) < np.radians(0.1)


@pytest.mark.parametrize("uptime_s", [5 * 3600.0, 2 * 86400.0, 30 * 86400.0])
def test_a_bare_timestamp_of_android_sensor_clock_is_read_as_nanoseconds(tmp_path, hcu_csv_base, uptime_s):
    # Android's SensorEvent.timestamp (ns since boot) under a bare 'timestamp': its magnitude alone
    # says epoch ms (5 h of uptime) or us (2 or 30 days), which made it a 0.1 Hz recording of 36 h
    # (no steps, exit 0); the median step says ns.
    rec, base = hcu_csv_base
    path = _write_generic(rec, tmp_path / "bootns.csv", time_header="timestamp", time_fmt="%d",
                          time_of=lambda t: np.round((t + uptime_s) * 1e9).astype(np.int64))
    rec2 = pdrkit.read(path)
    assert any(n.startswith("time column 'timestamp' has no unit: read as nanoseconds")
               for n in rec2.metadata.get("notes", []))
    assert rec2.duration_s == pytest.approx(rec.duration_s, abs=1e-3)
    assert pdrkit.run(rec2).step_count == base.step_count


# --- a gap in the gyroscope ------------------------------------------------------------------------

def test_a_bare_timestamp_of_interleaved_fast_sensors_is_read_as_nanoseconds(tmp_path):
    # Rows of three 400 Hz sensors 0.8 ms apart on Android's boot clock (5 h): both ns (0.8 ms) and
    # us (0.8 s) give a plausible step, and the magnitude's ms was kept: one sample per stream, 0
    # steps.  The unit nearer 10 ms is taken.
    from pdrkit.io.generic_csv import _clock_scale

    t = np.sort(np.r_[np.arange(0, 60, 1 / 400), np.arange(0, 60, 1 / 400) + 0.0008, np.arange(0, 60, 1 / 400) + 0.0016])
    notes = []
    assert _clock_scale(np.round((t + 5 * 3600.0) * 1e9), "", "timestamp", notes) == 1e-9
    assert notes and "read as nanoseconds" in notes[0]


@pytest.fixture(scope="module")
def hcu_run():
    rec = pdrkit.read(corpus_path(HCU))
    return rec, pdrkit.run(rec)


@pytest.mark.parametrize("start_s, length_s", [(20.0, 1.0), (64.65, 3.0), (100.0, 3.0)])
def test_a_gyroscope_gap_on_a_straight_leg_invents_no_turn(hcu_run, start_s, length_s):
    # The HCU figure-eight has no usable compass (relative heading: nothing corrects the gyroscope).
    # On these straight stretches the walker turns by under 3 deg across the gap; the trapezoid
    # stepped over it by the mean of the swing rates at its two ends times the gap: 12, 32 and 14 deg
    # of heading error for good.  Now the mean rate over 2 s on each side: under 5 deg.
    rec, base = hcu_run
    streams = _raw(rec)
    t, v = streams["gyroscope"]
    keep = (t < start_s) | (t > start_s + length_s)
    streams["gyroscope"] = (t[keep], v[keep])
    new = pdrkit.run(_rebuilt(rec, streams))
    after = start_s + length_s + 5.0
    h0 = np.interp(after, base.heading.t_s, base.heading.gyroscope_rad)
    h1 = np.interp(after, new.heading.t_s, new.heading.gyroscope_rad)
    true_turn = np.interp(start_s + length_s, base.heading.t_s, base.heading.gyroscope_rad) - \
        np.interp(start_s, base.heading.t_s, base.heading.gyroscope_rad)
    assert abs(np.degrees(true_turn)) < 7.0  # a straight stretch (the premise)
    assert abs(np.degrees(np.angle(np.exp(1j * (h1 - h0))))) < 5.0


@pytest.mark.parametrize("phase", [0.0, 0.25, 0.5, 0.75])
def test_a_turn_continuing_through_a_gyroscope_gap_is_carried_across(phase):
    # A phone turning steadily at 10 deg/s for 20 s with a swing of 30 deg/s at 1.8 Hz on top (the
    # swing's phase varied), 2 s of the gyroscope missing in the middle.  Across the gap the heading
    # turns at the rate it turns on both sides: the steady 10 deg/s within the swing's mean over a
    # 2 s window, at most 2 x 30 / (2 pi 1.8 x 2) = 2.65 deg/s, times the gap (the swing's own
    # excursion inside the gap is not seen by any rule).  Missing the turn would be 20 deg; the
    # trapezoid over the two edge samples was off by up to 60 deg, with the phase.
    from pdrkit.heading.gyro import gyro_heading
    from pdrkit.recording import Stream

    t = np.arange(0.0, 20.0, 0.01)
    keep = (t < 9.0) | (t > 11.0)
    f, a = 1.8, np.radians(30.0)
    w_z = np.radians(10.0) + a * np.sin(2 * np.pi * (f * t + phase))
    w = np.column_stack([0 * t, 0 * t, -w_z])[keep]  # clockwise turn: negative rate about +z (up)
    up = np.tile([0.0, 0.0, 1.0], (keep.sum(), 1))
    tk = t[keep]
    h = gyro_heading(Stream("gyroscope", tk, w, "rad/s"), np.zeros(3), up, tk)
    i = np.flatnonzero(np.diff(tk) > 1.0)[0]
    gap = tk[i + 1] - tk[i]
    across = np.degrees(h[i + 1] - h[i])
    assert abs(across - 10.0 * gap) < 2 * 30.0 / (2 * np.pi * f * 2.0) * gap


@pytest.mark.parametrize("rate_hz", [1.0, 1.5])
def test_a_slow_gyroscope_is_not_all_gaps(rate_hz):
    # A gyroscope at 1-1.5 Hz has every interval over 0.5 s (the swing azimuth's absolute bound);
    # taken for gaps, a 90 deg turn came out as 15-27 deg (found by a review helper).  Gaps are
    # judged against the intervals around them alone.
    from pdrkit.heading.gyro import gyro_heading
    from pdrkit.recording import Stream

    t = np.arange(0.0, 30.0, 1.0 / rate_hz)
    w_z = np.where((t >= 10.0) & (t < 13.0), np.radians(30.0), 0.0)  # 90 deg clockwise over 3 s
    gyro = Stream("gyroscope", t, np.column_stack([0 * t, 0 * t, -w_z]), "rad/s")
    h = gyro_heading(gyro, np.zeros(3), np.tile([0.0, 0.0, 1.0], (t.size, 1)), t)
    sampled = np.sum(0.5 * (w_z[1:] + w_z[:-1]) * np.diff(t))  # the samples' own turn: 90 deg at 1 Hz, 100 at 1.5
    assert h[-1] == pytest.approx(sampled, rel=1e-9) and np.degrees(sampled) > 89.9


# --- a stream emptied by the sanity checks ---------------------------------------------------------

def test_a_pressure_stream_all_out_of_range_is_named_not_missing():
    # Pressure in Pa where hPa was expected (x 100: 10 MPa, beyond the physical range): the range
    # check's note was lost with the emptied stream, and the run said the phone had no barometer.
    t = np.arange(0.0, 60.0, 0.02)
    acc = np.column_stack([0 * t, 0 * t, 9.81 + 0.5 * np.sin(2 * np.pi * 1.8 * t)])
    rec = build_recording({"accelerometer": (t, acc), "pressure": (t[::5], np.full((t[::5].size, 1), 1.0e7))},
                          source="pa-as-hpa", format="test")
    assert "pressure" not in rec.streams
    notes = pdrkit.sanity.notes(rec) + rec.metadata["notes"]
    assert any(n.startswith("pressure: 600 out of range") for n in notes), notes
    assert "pressure: all 600 samples dropped by the sanity checks (noted); the stream is left out" in notes
    res = pdrkit.run(rec)
    assert any(s.startswith("floors (up_m, floor): no usable barometer samples") for s in res.skipped), res.skipped


# --- GPS fixes from before the recording (a cached location) ----------------------------------------

def test_a_cached_fix_before_the_recording_is_not_the_origin():
    # Android hands an app its last-known location when it starts: here five fixes a minute before
    # the first sensor sample and 5 km north.  Before, the first became the origin of track.csv's
    # lat/lon, the GeoJSON and the GPX, and the GPS RMSE read 4836 m; nothing was noted.
    rec = pdrkit.read(corpus_path("seed/fieldwalk3.mat"))
    g = rec.gps
    n = 5
    t_stale = -60.0 + np.arange(n)
    gps = dict(t=np.r_[t_stale, g.t_s], lat_deg=np.r_[np.full(n, g.lat_deg[0] + 0.045), g.lat_deg],
               lon_deg=np.r_[np.full(n, g.lon_deg[0]), g.lon_deg], alt_m=np.r_[np.full(n, np.nan), g.alt_m],
               accuracy_m=np.r_[np.full(n, 5.0), g.accuracy_m])
    meta = {k: v for k, v in rec.metadata.items() if k not in ("sanity", "clock_offset_s", "notes")}
    build = dict(source=rec.source, format=rec.format, clock_origin=rec.start_time, metadata=meta)
    fixes = dict(t=g.t_s, lat_deg=g.lat_deg, lon_deg=g.lon_deg, alt_m=g.alt_m, accuracy_m=g.accuracy_m)
    base = pdrkit.run(build_recording(_raw(rec), gps=fixes, **build))
    rec2 = build_recording(_raw(rec), gps=gps, **build)
    assert len(rec2.gps) == len(g)
    assert any(a.kind == "outside the sensors' span" and a.count == n for a in rec2.metadata["sanity"])
    res = pdrkit.run(rec2)
    assert res.origin == base.origin
    assert res.gps_comparison["rmse_m"] == pytest.approx(base.gps_comparison["rmse_m"], rel=1e-9)


# --- the same walk elsewhere on Earth ---------------------------------------------------------------

@pytest.mark.parametrize("lon0, as_0_360", [(-179.9999, False), (-179.9999, True), (-160.0, True)])
def test_a_walk_across_the_antimeridian_or_in_0_360_longitudes_is_the_same_walk(lon0, as_0_360):
    # fieldwalk3's fixes moved, their east/north metres kept, to straddle +-180 or written 0..360
    # (found by a geo audit helper): the GPS calibration's local frame sat at the median longitude,
    # near 0 for fixes on both sides of 180, and 0..360 longitudes were dropped as invalid there; the
    # walk's distance came out 4.2 % longer (the default model's) and its note blamed the GPS.
    import pymap3d

    rec = pdrkit.read(corpus_path("seed/fieldwalk3.mat"))
    g = rec.gps
    e, n, u = pymap3d.geodetic2enu(g.lat_deg, g.lon_deg, 0 * g.lat_deg, g.lat_deg[0], g.lon_deg[0], 0.0)
    lat, lon, _ = pymap3d.enu2geodetic(e, n, u, g.lat_deg[0], lon0, 0.0)
    lon = (np.asarray(lon) + 180.0) % 360.0 - 180.0
    if as_0_360:
        lon = np.where(lon < 0, lon + 360.0, lon)
    meta = {k: v for k, v in rec.metadata.items() if k not in ("sanity", "clock_offset_s", "notes")}
    build = dict(source=rec.source, format=rec.format, clock_origin=rec.start_time, metadata=meta)
    fixes = dict(t=g.t_s, lat_deg=g.lat_deg, lon_deg=g.lon_deg, alt_m=g.alt_m, accuracy_m=g.accuracy_m)
    moved = dict(fixes, lat_deg=np.asarray(lat), lon_deg=lon)
    # the magnetic model at the walk's own place for both (declination, field strength and dip for
    # the compass screening): only the geometry differs
    pinned = {"location": (float(g.lat_deg[0]), float(g.lon_deg[0]))}
    base = pdrkit.run(build_recording(_raw(rec), gps=fixes, **build), heading_options=pinned)
    new = pdrkit.run(build_recording(_raw(rec), gps=moved, **build), heading_options=pinned)
    assert base.distance_source == new.distance_source == "gps-calibrated"
    assert np.sum(new.step_lengths_m) == pytest.approx(np.sum(base.step_lengths_m), rel=1e-6)
    assert new.gps_comparison["rmse_m"] == pytest.approx(base.gps_comparison["rmse_m"], rel=1e-4)
    assert -180.0 <= new.origin["lon_deg"] < 180.0


# --- the library's own entry points, given what a user plausibly gives them -----------------------

def test_a_stream_in_another_unit_or_time_order_is_refused():
    # Found by an API audit helper: Stream's unit was a label nothing read (an accelerometer in g,
    # labelled "g", walked 38 m of 68), and times out of order silently lost the stream later on
    # ("its samples do not overlap the magnetometer's", "no gyroscope stream").
    from pdrkit import PdrkitError, Stream

    t = np.arange(10) * 0.01
    v = np.ones((10, 3))
    assert Stream("accelerometer", t, v, "").unit == "m/s^2"  # empty: the package's unit
    with pytest.raises(PdrkitError, match=r"stream 'accelerometer': 'unit' must be 'm/s\^2'.*got 'g'"):
        Stream("accelerometer", t, v, "g")
    with pytest.raises(PdrkitError, match=r"stream 'gyroscope': 't_s' must be finite and non-decreasing"):
        Stream("gyroscope", t[::-1], v, "rad/s")
    with pytest.raises(PdrkitError, match="'t_s' must be finite"):
        Stream("gyroscope", np.r_[t[:5], np.nan, t[6:]], v, "rad/s")
    with pytest.raises(ValueError):  # still a ValueError, as documented before
        Stream("gyroscope", t, v[:5], "rad/s")
    rec = pdrkit.build_recording({"gyroscope": (t[::-1], v)}, source="mine", format="test")
    assert np.all(np.diff(rec.gyroscope.t_s) > 0)  # the documented way to raw times: sorted, and said


@pytest.mark.parametrize("kwargs, message", [
    ({"rec": "walk.mat"}, r"'rec' must be a Recording \(pdrkit.read\(path\) reads one\); got str"),
    ({"profile": {"weinberg_k": 0.5}}, r"'profile' must be a StepLengthProfile"),
    ({"step_settings": {"max_rate_hz": 3}}, r"'step_settings' must be a StepSettings; got dict"),
    ({"gps_calibration": {}}, r"'gps_calibration' must be a GpsCalibrationSettings; got dict"),
    ({"heading_options": {"declination": 11.0}}, r"'heading_options' has unknown key\(s\) 'declination'"),
])
def test_run_names_the_argument_of_the_wrong_kind(kwargs, message):
    # Each gave an AttributeError or TypeError from deep inside (an internal error, exit 1, for a
    # program built on the library), or, for gps_calibration, nothing until a recording had GPS.
    from pdrkit import PdrkitError

    rec = kwargs.pop("rec", None) or pdrkit.read(corpus_path("seed/uni47steps_run2.mat"))
    with pytest.raises(PdrkitError, match=message):
        pdrkit.run(rec, **kwargs)


def test_lengths_of_a_lean_run_say_why_they_cannot_be_computed():
    # run(keep_step_signals=False) (what pdrkit run --no-figures uses) leaves the step signals out;
    # step_lengths on its steps raised IndexError for every method.
    from pdrkit import PdrkitError

    res = pdrkit.run(pdrkit.read(corpus_path("seed/uni47steps_run2.mat")), keep_step_signals=False)
    assert res.step_count > 0
    with pytest.raises(PdrkitError, match="'steps' holds no signals"):
        pdrkit.step_lengths(res.steps, method="fixed")


def test_settings_and_profiles_of_impossible_values_are_refused():
    # Each ran: StepSettings(min 3 Hz > max 1 Hz) gave 0 steps, weinberg_k=-1 steps of -1.72 m,
    # a profile's "abc" gain a numpy UFuncTypeError inside step_lengths (found by an API audit helper).
    from pdrkit import PdrkitError, StepLengthProfile, StepSettings

    with pytest.raises(PdrkitError, match="'min_step_hz' must be positive and under 'max_step_hz'"):
        StepSettings(min_step_hz=3.0, max_step_hz=1.0)
    with pytest.raises(PdrkitError, match="'min_sequence' must be a finite number"):
        StepSettings(min_sequence="5")
    with pytest.raises(PdrkitError, match="'weinberg_k' must be positive"):
        StepLengthProfile(weinberg_k=-1.0)
    with pytest.raises(PdrkitError, match="'weinberg_k' must be a finite number"):
        StepLengthProfile(weinberg_k="abc")
    assert StepLengthProfile(weinberg_k=0.5, accel_ref_mps2=None).weinberg_k == 0.5


def test_the_library_reads_no_empty_path_and_names_a_wrong_type():
    from pdrkit import PdrkitError

    with pytest.raises(PdrkitError, match="'path' is empty"):
        pdrkit.read("")  # read the current folder before
    with pytest.raises(PdrkitError, match="'path' must be a file or folder name"):
        pdrkit.read(None)


def test_a_summary_is_strict_json_and_the_modules_are_attributes():
    # summary() held NaN on an IPIN loop (its GPS legs' course statistics with no leg): strict JSON
    # parsers refuse it, though summary.json (written through the same dict) has null there.
    import json
    import subprocess
    import sys

    res = pdrkit.run(pdrkit.read(corpus_path("getsensordata/ipin2023/IPIN2023_T3_TrainingTrial01_repetition02.txt")))
    json.dumps(res.summary(), allow_nan=False)
    # pdrkit.metrics after a plain `import pdrkit` (the docs write pdrkit.gaps.stream_gaps, ...)
    code = "import pdrkit; print(pdrkit.metrics.turn_errors.__name__, pdrkit.gaps.stream_gaps.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["turn_errors", "stream_gaps"]


def test_messages_name_what_is_wrong():
    # Found by an API audit helper: location=(lon, lat) blamed 'lat_deg', pressure in hPa said only
    # "0 usable samples", and step_count_error(12.7, 12) truncated to a 0 % error.
    from pdrkit import PdrkitError
    from pdrkit.floors import estimate_floors
    from pdrkit.metrics import step_count_error

    rec = pdrkit.read(corpus_path("seed/uni47steps_run2.mat"))
    with pytest.raises(PdrkitError, match=r"^'location' must be \(lat_deg, lon_deg\) with the latitude in \[-90, 90\]"):
        pdrkit.estimate_heading(rec, location=(144.96, -37.8))  # (lon, lat)
    with pytest.raises(PdrkitError, match=r"0 usable samples, not enough for floors \(100 samples outside 50-110 kPa"):
        estimate_floors(np.arange(100.0), np.full(100, 1013.0))  # hPa where Pa is documented
    with pytest.raises(PdrkitError, match="'estimated' must be a whole number of steps"):
        step_count_error(12.7, 12)
    assert step_count_error(np.int64(12), 12.0)["error"] == 0
