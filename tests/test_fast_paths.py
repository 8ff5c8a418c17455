"""The fast paths of the simulator and its CSV writer give what the plain formulations give.

Each fast path is checked against a slow reference written out here: the numpy CSV formatter against
Python's ``'%.6f' %`` (and the file against pandas' ``to_csv``), the linear-time turn profile against
the turn-by-turn sum, the element-wise attitude signals against the matrix products.
"""

from __future__ import annotations

import filecmp

import numpy as np
import pandas as pd
import pytest

from pdrkit import simulate as sim
from pdrkit._fastcsv import format_rows
from pdrkit.io import read


def _python_rows(x, d, eol):
    f = f"%.{d}f"
    return "".join(",".join("" if v != v else f % v for v in row) + eol for row in x.tolist()).encode()


def _awkward_table(rng, m=300, c=6, top=11):
    """Floats from 1e-8 to 10^top with NaN, +-0, +-inf and exact decimal ties."""
    x = rng.normal(size=(m, c)) * 10.0 ** rng.integers(-8, top, size=(m, c))
    for val, p in ((np.nan, 0.1), (0.0, 0.02), (-0.0, 0.02), (np.inf, 0.01), (-np.inf, 0.01)):
        x[rng.random((m, c)) < p] = val
    k = rng.random((m, c)) < 0.03
    x[k] = rng.integers(-10**6, 10**6, size=k.sum()) / 128.0  # dyadic: ties at 6 decimals
    k = rng.random((m, c)) < 0.02
    x[k] = -(rng.integers(0, 10**6, size=k.sum()) + 0.5) * 1e-7  # near-ties, negative, rounding to -0
    return x


@pytest.mark.parametrize("decimals", range(10))
@pytest.mark.parametrize("eol", ["\n", "\r\n"])
@pytest.mark.parametrize("top", [3, 11])  # integer parts under 10^7 (16-byte slots) or up to 10^11
def test_format_rows_equals_python_formatting(decimals, eol, top):
    rng = np.random.default_rng(decimals)
    for _ in range(5):
        x = _awkward_table(rng, top=top)
        k = rng.random(x.shape) < 0.02
        x[k] = (rng.integers(0, 10**6, size=k.sum()) + 0.5) / 10**decimals  # halves at this precision
        assert format_rows(x, decimals, eol=eol) == _python_rows(x, decimals, eol)


def test_format_rows_edges():
    assert format_rows(np.empty((0, 3))) == b""
    assert format_rows(np.full((2, 2), np.nan), eol="\n") == b",\n,\n"
    assert format_rows(np.array([[-0.0, 999999999.9999996, 1e9]]), eol="\n") == b"-0.000000,1000000000.000000,1000000000.000000\n"
    with pytest.raises(ValueError, match="decimals"):
        format_rows(np.zeros((1, 1)), 10)
    with pytest.raises(ValueError, match="2-D"):
        format_rows(np.zeros(3))


def _pandas_write(walk, path):
    """write_simulation's table as pandas wrote it before the fast writer (the reference)."""
    imu = pd.DataFrame({
        "t_s": walk.t_s,
        "acc_x_mps2": walk.acc_mps2[:, 0], "acc_y_mps2": walk.acc_mps2[:, 1], "acc_z_mps2": walk.acc_mps2[:, 2],
        "gyro_x_radps": walk.gyro_radps[:, 0], "gyro_y_radps": walk.gyro_radps[:, 1], "gyro_z_radps": walk.gyro_radps[:, 2],
        "mag_x_uT": walk.mag_uT[:, 0], "mag_y_uT": walk.mag_uT[:, 1], "mag_z_uT": walk.mag_uT[:, 2],
        "azimuth_rad": walk.orientation_rad[:, 0], "pitch_rad": walk.orientation_rad[:, 1], "roll_rad": walk.orientation_rad[:, 2],
    })
    g = walk.gps
    fixes = pd.DataFrame({"t_s": g["t_s"], "lat_deg": g["lat_deg"], "lon_deg": g["lon_deg"], "alt_m": g["alt_m"],
                          "speed_mps": g["speed_mps"], "course_deg": g["course_deg"], "accuracy_m": g["accuracy_m"]})
    table = pd.concat([imu, fixes], ignore_index=True).sort_values("t_s", kind="stable")
    table.to_csv(path, index=False, float_format="%.6f")


@pytest.mark.parametrize("rate", [50.0, 33.3])
def test_simulation_csv_is_byte_identical_to_pandas(tmp_path, rate):
    walk = sim.simulate_walk(duration_s=150, rate_hz=rate, seed=1)
    path = sim.write_simulation(walk, tmp_path)
    _pandas_write(walk, tmp_path / "ref.csv")
    assert filecmp.cmp(path, tmp_path / "ref.csv", shallow=False)


def test_simulation_csv_reads_back(tmp_path):
    walk = sim.simulate_walk(duration_s=60, rate_hz=100, seed=2)
    rec = read(sim.write_simulation(walk, tmp_path))
    # 6 decimals in the file: values come back within half a unit of the last digit (+ float rounding).
    tol = 0.5e-6 + 1e-12
    assert np.max(np.abs(rec.accelerometer.values - walk.acc_mps2)) <= tol
    assert np.max(np.abs(rec.gyroscope.t_s - walk.t_s)) <= tol
    assert len(rec.gps) == walk.gps["t_s"].size


@pytest.mark.parametrize("kw,fast", [
    ({}, True),
    ({"leg_s": 5.0, "turn_duration_s": 4.9}, True),
    ({"pause_s": 0.0, "turn_deg": -135.0, "rate_hz": 13.0}, True),
    ({"leg_s": 3.0, "turn_duration_s": 3.0, "rate_hz": 64.0}, False),  # windows touch: the loop
])
def test_turn_profile_fast_path_is_exact(kw, fast, monkeypatch):
    s = sim.WalkSettings(duration_s=400, **{k: v for k, v in kw.items() if k != "rate_hz"})
    rate = kw.get("rate_hz", 100.0)
    t = np.arange(int(s.duration_s * rate)) / rate
    moving = (t >= s.still_s) & ~((t > 200) & (t < 210))  # a stand at the start and a pause
    walking = np.concatenate([[0.0], np.cumsum(moving[1:] * np.diff(t))])
    loop_calls = []
    loop = sim._turn_sum_loop
    monkeypatch.setattr(sim, "_turn_sum_loop", lambda *a: loop_calls.append(1) or loop(*a))
    h, turns = sim._heading_profile(t, s, walking)
    assert bool(loop_calls) is not fast
    n = len(turns)
    w0 = np.arange(1, n + 1) * s.leg_s
    angles = np.deg2rad(np.asarray(turns))
    ref = loop(walking, np.deg2rad(s.initial_heading_deg), w0, angles, s.turn_duration_s)
    assert n > 10
    np.testing.assert_array_equal(h, ref)


def test_turn_profile_overlapping_turns_use_the_loop():
    walking = np.linspace(0, 100, 5001)
    w0 = np.array([10.0, 12.0, 40.0])
    a = np.array([1.0, -0.5, 2.0])
    np.testing.assert_array_equal(sim._turn_sum(walking, 0.3, w0, a, 5.0), sim._turn_sum_loop(walking, 0.3, w0, a, 5.0))


def _matrix_signals(t, heading, pitch, roll, a_fwd, a_vert, b_world):
    """The attitude signals as matrix products (the simulator's original formulation)."""
    n = heading.shape[0]
    ch, sh = np.cos(heading), np.sin(heading)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = ch, sh, -sh, ch, 1
    cp, sp = np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    cr, sr = np.cos(roll), np.sin(roll)
    Ry = np.zeros((n, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = cr, sr, 1, -sr, cr
    R = Rz @ Rx @ Ry
    a_world = np.column_stack([a_fwd * np.sin(heading), a_fwd * np.cos(heading), a_vert + sim.G])
    W = np.gradient(R, t, axis=0) @ np.transpose(R, (0, 2, 1))
    omega = np.column_stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])
    return (np.einsum("nji,nj->ni", R, a_world), np.einsum("nji,nj->ni", R, omega), np.einsum("nji,j->ni", R, b_world))


@pytest.mark.parametrize("uniform", [True, False])
def test_attitude_signals_match_matrix_form(uniform):
    rng = np.random.default_rng(3)
    n = 2500
    t = np.arange(n) / 64.0 if uniform else np.cumsum(rng.uniform(0.005, 0.015, n))
    heading = np.cumsum(rng.normal(0, 0.02, n))
    roll = 0.05 * np.sin(t * 7)
    a_fwd, a_vert = rng.normal(0, 1, n), rng.normal(0, 2, n)
    b = np.array([5.0, 22.0, -50.0])
    fast = sim._body_signals(t, heading, np.deg2rad(25.0), roll, a_fwd, a_vert, b, chunk=333)
    ref = _matrix_signals(t, heading, np.deg2rad(25.0), roll, a_fwd, a_vert, b)
    # Same products; sums may round differently in the last bit (the matrix product may use FMA).
    # Differences then pass through d/dt (x 1/dt ~ 100) for the gyroscope: allow 1e-12 absolute.
    for f, r in zip(fast, ref):
        np.testing.assert_allclose(f, r, rtol=0, atol=1e-12)


def test_generic_csv_rows_units_and_gaps(tmp_path):
    # Each sensor keeps the rows where its time and all its axes are finite numbers; units are
    # scaled (g, deg/s, nT, degrees); an unparsable cell, an empty cell and an inf drop their row only.
    p = tmp_path / "mixed.csv"
    p.write_text(
        "t_s,acc_x_g,acc_y_g,acc_z_g,gyro_x_dps,gyro_y_dps,gyro_z_dps,mag_x_nT,mag_y_nT,mag_z_nT,"
        "azimuth_deg,pitch_deg,roll_deg,lat,lon,speed\n"
        "10.0,0,0,1,90,0,0,1000,2000,3000,90,0,0,,,\n"
        "10.5,0.5,,1,180,0,0,1000,2000,3000,180,0,0,-37.8,144.9,1.5\n"
        "11.0,0,0,1,x,0,0,1000,2000,inf,270,0,0,,,\n"
        "11.5,0,1,0,0,0,-90,,,,,,,-37.9,145.0,\n"
    )
    rec = read(p)
    acc, gyr, mag, ori = rec.accelerometer, rec.gyroscope, rec.magnetometer, rec.orientation
    g0 = 9.80665
    np.testing.assert_array_equal(acc.t_s, [0.0, 1.0, 1.5])
    np.testing.assert_array_equal(acc.values, np.array([[0, 0, 1], [0, 0, 1], [0, 1, 0]]) * g0)
    np.testing.assert_array_equal(gyr.t_s, [0.0, 0.5, 1.5])
    np.testing.assert_array_equal(gyr.values, np.array([[90, 0, 0], [180, 0, 0], [0, 0, -90]]) * (np.pi / 180))
    np.testing.assert_array_equal(mag.t_s, [0.0, 0.5])
    np.testing.assert_array_equal(mag.values, np.array([[1000, 2000, 3000]] * 2) * 1e-3)
    np.testing.assert_array_equal(ori.t_s, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(ori.values[:, 0], np.deg2rad([90.0, 180.0, 270.0]))
    np.testing.assert_array_equal(rec.gps.t_s, [0.5, 1.5])
    np.testing.assert_array_equal(rec.gps.speed_mps, [1.5, np.nan])
    assert rec.metadata["clock_offset_s"] == 10.0


def test_frame_to_csv_is_byte_identical_to_pandas(tmp_path):
    from pdrkit._fastcsv import frame_to_csv

    rng = np.random.default_rng(7)
    x = _awkward_table(rng, m=2000, c=4)
    frames = {
        "floats": pd.DataFrame({"t_s": np.arange(2000) * 0.01, "a_deg": x[:, 0], "b_deg": x[:, 1], "c": x[:, 2]}),
        "with ints": pd.DataFrame({"t_s": np.arange(5) * 0.5, "n": np.arange(5)}),  # pandas path
        "empty": pd.DataFrame({"t_s": np.array([], float), "x_deg": np.array([], float)}),
    }
    for name, df in frames.items():
        for fmt in ("%.4f", "%.6f", "%.0f"):
            frame_to_csv(df, tmp_path / "fast.csv", float_format=fmt)
            df.to_csv(tmp_path / "ref.csv", index=False, float_format=fmt)
            assert filecmp.cmp(tmp_path / "fast.csv", tmp_path / "ref.csv", shallow=False), (name, fmt)


def test_leg_heading_errors_equal_per_leg_interpolation():
    from pdrkit import geo
    from pdrkit.metrics import leg_heading_errors
    from pdrkit.angles import interp_heading, wrap_pi_lower

    walk = sim.simulate_walk(duration_s=240, rate_hz=50, seed=4, initial_heading_deg=170.0)  # legs across +-180
    rec_gps = read_walk_gps(walk)
    rng = np.random.default_rng(1)
    heading = walk.heading_rad + 0.05 * rng.standard_normal(walk.t_s.size) + 0.1
    got = leg_heading_errors(walk.t_s, heading, rec_gps)
    # Reference: the heading interpolated leg by leg (the original formulation).
    errs = []
    for leg in geo.gps_course_legs(rec_gps):
        sel = (rec_gps.t_s >= leg.t0_s) & (rec_gps.t_s <= leg.t1_s)
        h = interp_heading(rec_gps.t_s[sel], walk.t_s, heading)
        errs.append(float(wrap_pi_lower(float(np.arctan2(np.mean(np.sin(h)), np.mean(np.cos(h)))) - leg.course_rad)))
    assert got["n_legs"] == len(errs) >= 8
    assert got["errors_deg"] == [float(np.degrees(e)) for e in errs]


def read_walk_gps(walk):
    from pdrkit.recording import GpsFixes

    g = walk.gps
    return GpsFixes.from_columns(g["t_s"], g["lat_deg"], g["lon_deg"], alt_m=g["alt_m"], speed_mps=g["speed_mps"],
                                 course_deg=g["course_deg"], accuracy_m=g["accuracy_m"])


# ----------------------------------------------------------------------------------------------
# fuse_heading's chunked solver (pdrkit.heading.kalman._solve_state) against the streaming filter
# ----------------------------------------------------------------------------------------------

FUSION_SAME_RAD = 1e-9  # batch vs streaming: the same arithmetic, reordered; rounding only


def _fusion_stream(t, rate, compass, settings, valid, initial=0.0):
    from pdrkit.heading import HeadingKalman

    kf = HeadingKalman(settings, initial_heading_rad=initial)
    tl, rl, cl, vl = t.tolist(), rate.tolist(), compass.tolist(), np.asarray(valid, float).tolist()
    return np.array([kf.update(rl[k], tl[k] - tl[k - 1] if k else 0.0, cl[k], vl[k]) for k in range(len(tl))])


def _fusion_walk(n, seed, *, wild=False):
    """100 Hz walk with rejection runs like the pipeline's (runs of ~1000 accepted, ~100 rejected);
    ``wild``: stretches of uniformly random compass (innovations beyond +-pi, the unwrapping must be fixed)."""
    from pdrkit.angles import wrap_pi

    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    rate = np.repeat(rng.normal(0, 0.5, n // 200 + 1), 200)[:n]
    truth = 2.0 + np.cumsum(rate) / 100.0
    gyro = rate + 0.02 + rng.normal(0, 0.02, n)
    compass = wrap_pi(truth + rng.normal(0, 0.1, n))
    valid = np.ones(n, bool)
    for k in range(500, n, 1100):
        valid[k : k + int(rng.integers(50, 200))] = False
    if wild:
        for k in rng.integers(0, n, 12):
            compass[k : k + 300] = rng.uniform(-np.pi, np.pi, len(compass[k : k + 300]))
    compass[rng.integers(0, n, 30)] = np.nan
    return t, gyro, compass, valid


@pytest.mark.parametrize("chunk", [97, 8192])
@pytest.mark.parametrize("wild", [False, True])
@pytest.mark.parametrize(
    "kal",
    [
        dict(process_noise_rad2ps=3.0e-4, compass_variance_rad2=3.0, initial_variance_rad2=1.2e-3),  # the pipeline's
        dict(),  # defaults: infinite P0, steady state within a run
        dict(process_noise_rad2ps=50.0, compass_variance_rad2=1e-6),  # gains near 1: cumulative products underflow
    ],
    ids=["pipeline", "default", "compass-trusted"],
)
def test_fuse_heading_chunks_equal_streaming(monkeypatch, chunk, wild, kal):
    from pdrkit.heading import kalman as fusion

    monkeypatch.setattr(fusion, "_CHUNK", chunk)
    s = fusion.HeadingKalmanSettings(**kal)
    t, gyro, compass, valid = _fusion_walk(6000, 1, wild=wild)
    out = fusion.fuse_heading(t, gyro, compass, settings=s, valid=valid, initial_heading_rad=0.5)
    np.testing.assert_allclose(out, _fusion_stream(t, gyro, compass, s, valid, 0.5), rtol=0, atol=FUSION_SAME_RAD)


def test_fuse_heading_exact_loop_after_too_many_fixes(monkeypatch):
    """The fallback (exact per-sample loop after _MAX_FIXES unwrapping corrections) gives the same answer."""
    from pdrkit.heading import kalman as fusion

    calls = []
    loop = fusion._solve_loop
    monkeypatch.setattr(fusion, "_MAX_FIXES", 2)
    monkeypatch.setattr(fusion, "_solve_loop", lambda *a: calls.append(a[5]) or loop(*a))
    s = fusion.HeadingKalmanSettings(process_noise_rad2ps=1.0, compass_variance_rad2=0.01)
    t, gyro, compass, valid = _fusion_walk(5000, 2, wild=True)
    out = fusion.fuse_heading(t, gyro, compass, settings=s, valid=valid)
    assert calls, "the fallback was not reached"
    np.testing.assert_allclose(out, _fusion_stream(t, gyro, compass, s, valid), rtol=0, atol=FUSION_SAME_RAD)


def test_fuse_heading_unwrapping_fixes_are_exercised(monkeypatch):
    """The wild walk really needs the re-wrapping step (else the tests above would not test it)."""
    from pdrkit.heading import kalman as fusion

    n_fix = []
    wa = fusion.wrap_pi
    monkeypatch.setattr(fusion, "wrap_pi", lambda v: n_fix.append(1) or wa(v))
    s = fusion.HeadingKalmanSettings(process_noise_rad2ps=1.0, compass_variance_rad2=0.01)
    t, gyro, compass, valid = _fusion_walk(6000, 1, wild=True)
    fusion.fuse_heading(t, gyro, compass, settings=s, valid=valid)
    assert len(n_fix) >= 3


def test_fuse_heading_leaves_the_callers_weights_alone():
    """The weights are masked in a copy: a caller's float weights come back as they went in."""
    from pdrkit.heading import kalman as fusion

    t, gyro, compass, valid = _fusion_walk(3000, 4, wild=False)
    w = np.where(valid, 0.7, 0.0)
    before = w.copy()
    fusion.fuse_heading(t, gyro, compass, valid=w)
    np.testing.assert_array_equal(w, before)


# ----------------------------------------------------------------------------------------------
# compass_gyro_offset: banded normal equations for long recordings against the dense ones
# ----------------------------------------------------------------------------------------------

#: Banded and dense solutions of the same normal equations differ by rounding only, amplified by the
#: fit's conditioning: about 1e-10 rad on the well-conditioned simulated hours below.  (On long walks
#: that keep turning one way the normal matrix's condition number reaches 1e13-1e17 and the two
#: differ by up to 4e-4 rad, as much as a one-bit change of the dense priors moves the dense fit: a
#: review's measurement, not a property this test can hold.)
OFFSET_BANDED_SAME_RAD = 1e-8


def _offset_walk(hours, seed):
    rng = np.random.default_rng(seed)
    n = int(hours * 3600 * 5)  # 5 Hz
    t = np.arange(n) * 0.2
    g = np.cumsum(rng.normal(0, 0.01, n)) + 0.3 * np.sin(t / 200)
    z = g + 0.4 + 0.002 * t / 60 + 0.05 * np.sin(t / 900) + rng.normal(0, 0.1, n)
    z[(t % 600) < 60] += 0.6  # a minute of disturbance every ten
    return t, z, g, rng.random(n) > 0.3


@pytest.mark.parametrize("scale_prior", [0.01, 0.0])
def test_offset_banded_equals_dense(monkeypatch, scale_prior):
    from pdrkit.heading import offset

    t, z, g, valid = _offset_walk(3.0, 5)  # 361 knots
    monkeypatch.setattr(offset, "_DENSE_MAX_KNOTS", 10**9)
    dense = offset.compass_gyro_offset(t, z, g, valid, scale_prior=scale_prior)
    monkeypatch.setattr(offset, "_DENSE_MAX_KNOTS", 0)
    banded = offset.compass_gyro_offset(t, z, g, valid, scale_prior=scale_prior)
    np.testing.assert_allclose(banded.offset_rad, dense.offset_rad, rtol=0, atol=OFFSET_BANDED_SAME_RAD)
    np.testing.assert_allclose(banded.bias_radps, dense.bias_radps, rtol=0, atol=OFFSET_BANDED_SAME_RAD / 30.0)
    assert banded.scale_error == pytest.approx(dense.scale_error, abs=1e-9)
    assert banded.spread_rad == pytest.approx(dense.spread_rad, rel=1e-9)


def test_offset_banded_penalties_are_the_dense_ones():
    from pdrkit.heading import offset

    knots = offset._Knots(0.0, 30.0, 40)
    for k in (40, 41):
        dense = offset._penalties(knots, k, 0.01, 0.001, 0.01)
        bands = offset._banded_penalties(knots, k, 0.01, 0.001, 0.01)
        for d, b in zip(dense, bands):
            np.testing.assert_allclose(b.dense(k), d, rtol=1e-12, atol=0)
    c = np.random.default_rng(0).normal(size=41)
    line, bend = offset._banded_penalties(knots, 41, 0.01, 0.001, 0.01)
    assert (line + bend).quadratic(c, 40) == pytest.approx(float(c @ ((line + bend).dense(41) @ c)), rel=1e-12)


# ----------------------------------------------------------------------------------------------
# estimate_heading: magnetometer self-calibration on a thinned subsample; one gravity low-pass
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_walk_recording(tmp_path_factory):
    """15 simulated minutes at 100 Hz: 90,000 magnetometer samples, so the calibration is thinned (every 2nd)."""
    walk = sim.simulate_walk(duration_s=900, rate_hz=100, seed=3)
    return read(sim.write_simulation(walk, tmp_path_factory.mktemp("walk15")))


def test_calibration_subsample_matches_full_fit(long_walk_recording, monkeypatch):
    from pdrkit import heading
    from pdrkit.angles import wrap_pi
    from pdrkit.heading import compass

    thin = heading.estimate_heading(long_walk_recording)
    assert any("calibration fitted on 45000 evenly spaced samples (1 in 2)" in n for n in thin.notes)
    monkeypatch.setattr(compass, "_CAL_MAX_SAMPLES", 10**9)
    full = heading.estimate_heading(long_walk_recording)
    assert not any("evenly spaced samples" in n for n in full.notes)
    assert thin.mag_calibration.fit == full.mag_calibration.fit
    # Offset: 0.05 uT moves a compass heading by at most 0.05 / H rad; with the horizontal field H >= 15 uT
    # that is < 0.2 deg, far below the compass's own errors (several degrees while walking).
    np.testing.assert_allclose(thin.mag_calibration.b, full.mag_calibration.b, rtol=0, atol=0.05)
    np.testing.assert_allclose(thin.mag_calibration.A, full.mag_calibration.A, rtol=0, atol=2e-3)
    # The fused heading then differs by well under that bound (0.2 deg).
    d = np.degrees(np.abs(wrap_pi(thin.series("fused") - full.series("fused"))))
    assert float(np.nanmax(d)) < 0.2


def test_gravity_directions_once_equals_per_call(long_walk_recording):
    from pdrkit.heading import gravity_direction, gravity_directions

    acc = long_walk_recording.accelerometer
    t_other = acc.t_s[::3] + 0.004
    outs = gravity_directions(acc.t_s, acc.values, [acc.t_s, acc.t_s.copy(), t_other], 0.5)
    for t_out, got in zip([acc.t_s, acc.t_s, t_other], outs):
        np.testing.assert_array_equal(got, gravity_direction(acc.t_s, acc.values, t_out, cutoff_hz=0.5))


# ----------------------------------------------------------------------------------------------
# Track exports: the fast CSV rows and GeoJSON rounding give the plain formulations' bytes
# ----------------------------------------------------------------------------------------------


def _awkward_track(rng, n=4000):
    from pdrkit.path import Track

    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.0, 1.5, n - 1))])
    t[1:200] = np.round(t[1:200], 3) + 0.0005  # near-ties at 3 decimals
    t = np.sort(t)
    east = rng.normal(0, 300, n)
    north = rng.normal(0, 300, n)
    east[rng.random(n) < 0.02] = -0.0
    north[rng.random(n) < 0.02] = -0.0004  # rounds to -0.000
    return Track(t, east, north)


def test_write_track_csv_equals_savetxt(tmp_path):
    from pdrkit import outputs as export

    rng = np.random.default_rng(5)
    tr = _awkward_track(rng)
    lat = -37.8 + rng.normal(0, 1e-3, len(tr))
    lon = 144.96 + rng.normal(0, 1e-3, len(tr))
    lat[:100] = np.round(lat[:100], 9) + 5e-9  # ties at 8 decimals
    lon[100:150] = -180.0 + rng.uniform(0, 1e-5, 50)
    for geo in (False, True):
        path = export.write_track_csv(tmp_path / f"t{geo}.csv", tr, *((lat, lon) if geo else (None, None)))
        cols = [tr.t_s, tr.east_m, tr.north_m] + ([lat, lon] if geo else [])
        fmt = ["%.3f"] * 3 + (["%.8f"] * 2 if geo else [])
        header = "t_s,east_m,north_m" + (",lat,lon" if geo else "")
        ref = tmp_path / "ref.csv"
        with ref.open("w", encoding="utf-8", newline="") as f:
            np.savetxt(f, np.column_stack(cols), fmt=fmt, delimiter=",", header=header, comments="")
        assert path.read_bytes() == ref.read_bytes()


def test_round_half_even_equals_python_round():
    from pdrkit.outputs import _round_half_even

    rng = np.random.default_rng(6)
    for d in (3, 8):
        x = np.concatenate([
            rng.uniform(-180, 180, 20000),
            np.round(rng.uniform(-180, 180, 5000), d) + 0.5 * 10.0**-d,  # near-ties
            rng.integers(-10**6, 10**6, 2000) / 1024.0,  # exact binary values, exact ties at some d
            rng.normal(0, 1e-6, 1000),  # tiny (repr in exponent form), rounding to 0 or -0
            [0.0, -0.0, 1e300, -1e300, np.inf, -np.inf, 2.0**52 + 0.5],
        ])
        got = _round_half_even(x, d)
        want = [round(float(v), d) for v in x.tolist()]
        assert [repr(v) for v in got.tolist()] == [repr(v) for v in want]


def test_write_geojson_equals_plain_json(tmp_path):
    import json

    from pdrkit import outputs as export

    rng = np.random.default_rng(7)
    tracks = {"a": _awkward_track(rng), "b": _awkward_track(rng, 1)}
    o = (-37.8, 144.96, 10.0)
    got = export.write_geojson(tmp_path / "g.geojson", tracks, *o).read_text()
    features = []
    for name, tr in tracks.items():  # the plain formulation (round() per coordinate)
        lat, lon = export._latlon(tr, *o)
        coords = [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat)]
        geometry = {"type": "LineString", "coordinates": coords} if len(coords) > 1 else {"type": "Point", "coordinates": coords[0]}
        features.append({"type": "Feature", "geometry": geometry, "properties": {
            "name": name, "points": len(tr), "path_length_m": round(tr.path_length_m, 3),
            "t_start_s": round(float(tr.t_s[0]), 3), "t_end_s": round(float(tr.t_s[-1]), 3),
            "t_s": [round(float(x), 3) for x in tr.t_s]}})
    assert got == json.dumps({"type": "FeatureCollection", "features": features}, allow_nan=False)


def test_unwrap_shortcut_equals_numpy():
    from pdrkit.angles import unwrap as _unwrap

    rng = np.random.default_rng(8)
    smooth = np.cumsum(rng.normal(0, 0.05, 5000))
    jumpy = np.angle(np.exp(1j * smooth * 40))
    with_nan = smooth.copy()
    with_nan[100] = np.nan
    edge = np.array([0.0, -0.0, np.pi - 1e-12, -1e-13, 3.0, 3.0 - np.pi, -0.0])
    for p in (smooth, jumpy, with_nan, edge, smooth[:1], smooth[:0], -np.zeros(4)):
        got, want = _unwrap(p), np.unwrap(p)
        np.testing.assert_array_equal(got, want)
        assert np.array_equal(np.signbit(got[np.isfinite(got)]), np.signbit(want[np.isfinite(want)]))


def test_step_lengths_with_precomputed_features(long_walk_recording):
    from pdrkit.step_length import METHODS, step_features, step_lengths
    from pdrkit.steps import detect_steps

    acc = long_walk_recording.accelerometer
    steps = detect_steps(acc.t_s, acc.values)
    f = step_features(steps)
    for m in METHODS:
        np.testing.assert_array_equal(step_lengths(steps, method=m, features=f), step_lengths(steps, method=m))


def test_compass_heading_components_equal_cross_products():
    from pdrkit.heading import compass_heading

    rng = np.random.default_rng(9)
    m = rng.normal(0, 40, (20000, 3))
    u = rng.normal(0, 1, (20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    m[:50] = 0.0
    for up in (u, np.array([0.0, 0.0, 1.0]), u[:1]):
        uu = np.broadcast_to(up, m.shape)
        east = np.cross(m, uu)
        want = np.arctan2(east[:, 1], np.cross(uu, east)[:, 1])
        np.testing.assert_array_equal(compass_heading(m, up), want)
    np.testing.assert_array_equal(compass_heading(m[5], u[5]), np.arctan2(np.cross(m[5], u[5])[1], np.cross(u[5], np.cross(m[5], u[5]))[1]))


@pytest.mark.parametrize("with_time", [False, True])
def test_gpx_points_equal_fstrings(with_time):
    import datetime as dt

    from pdrkit import outputs as export

    rng = np.random.default_rng(10)
    lat = np.concatenate([rng.uniform(-89.9, 89.9, 3000), np.round(rng.uniform(-10, 10, 200), 8) + 5e-9, [0.0, -0.0, -1e-9]])
    lon = rng.uniform(-180, 180, lat.size)
    times = export._iso_many(dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.timezone.utc), np.arange(lat.size) * 0.37) if with_time else None
    if times is None:
        want = [f'   <trkpt lat="{a:.8f}" lon="{b:.8f}" />' for a, b in zip(lat.tolist(), lon.tolist())]
    else:
        want = [f'   <trkpt lat="{a:.8f}" lon="{b:.8f}">\n    <time>{t}</time>\n   </trkpt>' for a, b, t in zip(lat.tolist(), lon.tolist(), times)]
    assert export._trkpts(lat, lon, times) == "\n".join(want)
    assert export._trkpts(lat[:1], lon[:1], None if times is None else times[:1]) == want[0]
