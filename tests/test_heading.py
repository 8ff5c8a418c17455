"""Heading estimation: conventions on synthetic recordings with exact truth, and the seed's real recordings."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from conftest import corpus_path
from pdrkit.errors import PdrkitError, RecordingError
from pdrkit.angles import wrap_pi
from pdrkit.heading import (
    HeadingSettings,
    circular_mean,
    compass_heading,
    estimate_heading,
    steady_segments,
)
from pdrkit.recording import build_recording

G = 9.80665
DECL_DEG = 11.5
INCL_DEG = -68.8  # Melbourne: the field points up out of the ground
FIELD_UT = 60.0  # with INCL_DEG, what the World Magnetic Model gives at MELBOURNE in 2023
MELBOURNE = (-37.799, 144.94)


def _attitude(heading, pitch, roll):
    """Device -> ENU rotation: yaw so the y axis points at ``heading`` (clockwise from north), pitch about x, roll about y."""
    n = heading.shape[0]
    ch, sh = np.cos(heading), np.sin(heading)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = ch, sh, -sh, ch, 1
    cp, sp = np.cos(pitch), np.sin(pitch)
    Rx = np.zeros((n, 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1, cp, -sp, sp, cp
    cr, sr = np.cos(roll), np.sin(roll)
    Ry = np.zeros((n, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = cr, sr, 1, -sr, cr
    return Rz @ Rx @ Ry


def _to_device(R, v_world):
    return np.einsum("nji,nj->ni", R, np.broadcast_to(v_world, (R.shape[0], 3)))


def _b_world(decl_deg=DECL_DEG):
    d, i = math.radians(decl_deg), math.radians(INCL_DEG)
    return FIELD_UT * np.array([math.cos(i) * math.sin(d), math.cos(i) * math.cos(d), -math.sin(i)])


def _truth_heading(t):
    """True heading (rad, true north): still 3 s at 350 deg, then turns across 0/360 and +-180."""
    knots_t = [0, 3, 5, 15, 18, 28, 30, 40, 44, 54, 56, 70]
    knots_h = [350, 350, 20, 20, 170, 170, 200, 200, 90, 90, -20, -20]  # degrees, continuous
    smooth = np.interp(t, knots_t, knots_h)
    return np.radians(smooth)


def _recording(*, seed=0, gyro_hz=100.0, mag_hz=50.0, acc_hz=100.0, with_gyro=True, with_mag=True, with_acc=True, gps=False, disturbance=None, orientation=True):
    """Phone held in front, pitched 20 deg with roll sway; streams at different rates, jittered, offset."""
    rng = np.random.default_rng(seed)
    duration = 70.0

    def times(rate, offset):
        t = offset + np.arange(int(duration * rate)) / rate
        return t + rng.uniform(0, 0.2 / rate, t.size)

    def att(t):
        pitch = np.radians(20.0) + np.radians(3.0) * np.sin(2 * np.pi * 0.9 * t) * (t > 3)
        roll = np.radians(4.0) * np.sin(2 * np.pi * 0.45 * t) * (t > 3)
        return _attitude(_truth_heading(t), pitch, roll)

    streams = {}
    gyro_bias = np.array([0.004, -0.003, 0.006])
    if with_gyro:
        tg = times(gyro_hz, 0.0)
        # body rates from the attitude's derivative, at each gyro sample (central difference, 1 ms)
        Rm, Rp = att(tg - 5e-4), att(tg + 5e-4)
        W = (Rp - Rm) / 1e-3 @ np.transpose(att(tg), (0, 2, 1))
        w_world = np.column_stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])
        streams["gyroscope"] = (tg, _to_device(att(tg), w_world) + gyro_bias + rng.normal(0, 0.005, (tg.size, 3)))
    if with_mag:
        tm = times(mag_hz, 0.013)
        b = _to_device(att(tm), _b_world()) + np.array([14.0, -9.0, 6.0]) + rng.normal(0, 0.4, (tm.size, 3))
        if disturbance is not None:
            t0, t1, extra = disturbance
            b[(tm >= t0) & (tm <= t1)] += extra
        streams["magnetometer"] = (tm, b)
    if with_acc:
        ta = times(acc_hz, 0.004)
        sway = np.column_stack([np.zeros(ta.size), 0.6 * np.sin(2 * np.pi * 1.8 * ta), 1.5 * np.sin(2 * np.pi * 1.8 * ta)]) * (ta > 3)[:, None]
        streams["accelerometer"] = (ta, _to_device(att(ta), np.array([0, 0, G])) + sway + rng.normal(0, 0.05, (ta.size, 3)))
    if orientation:
        to = times(20.0, 0.02)
        streams["orientation"] = (to, np.column_stack([wrap_pi(_truth_heading(to) - math.radians(DECL_DEG)), np.zeros(to.size), np.zeros(to.size)]))
    fixes = None
    if gps:
        tf = np.arange(1.0, duration, 1.0)
        fixes = {"t": tf, "lat_deg": np.full(tf.size, -37.799), "lon_deg": np.full(tf.size, 144.94), "alt_m": np.full(tf.size, 30.0)}
    import datetime as dt

    return build_recording(streams, gps=fixes, source="synthetic", format="test", clock_origin=dt.datetime(2023, 5, 7, 9, 0, 0), metadata={"orientation_reference": "magnetic"})


def _err_deg(est_rad, t, offset_deg=0.0):
    return np.degrees(wrap_pi(est_rad - _truth_heading(t) + math.radians(offset_deg)))


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


class TestCompassHeading:
    @pytest.mark.parametrize("heading_deg", [0.0, 45.0, 90.0, 179.999, 180.0, -179.999, -90.0, 359.0])
    @pytest.mark.parametrize("pitch_deg,roll_deg", [(0, 0), (30, 0), (0, -25), (40, 15), (-20, 30)])
    def test_exact_under_tilt(self, heading_deg, pitch_deg, roll_deg):
        R = _attitude(np.radians([heading_deg]), math.radians(pitch_deg), math.radians(roll_deg))
        b = _to_device(R, _b_world(0.0))
        up = _to_device(R, np.array([0.0, 0.0, 1.0]))
        h = compass_heading(b, up)
        assert abs(math.degrees(wrap_pi(h[0] - math.radians(heading_deg)))) < 1e-9

    def test_flat_phone_formula(self):
        # Face up, y to the east: the field's horizontal part lies along -x.
        assert math.degrees(compass_heading(np.array([[-20.0, 0.0, 50.0]]), [0, 0, 1])[0]) == pytest.approx(90.0)


class TestSyntheticRecording:
    def test_fused_follows_the_truth(self):
        est = estimate_heading(_recording(), declination_deg=DECL_DEG, location=MELBOURNE)
        assert est.reference == "true"
        err = _err_deg(est.fused_rad, est.t_s)
        # Compass errors: 0.4 uT noise on 21.7 uT horizontal field (~1 deg) plus tilt-estimate errors
        # from the 1.8 Hz sway that the 0.5 Hz gravity filter leaves (~1-2 deg); the filter averages.
        assert _rms(err) < 2.5
        assert np.max(np.abs(err)) < 8.0

    def test_each_heading_series(self):
        est = estimate_heading(_recording(), declination_deg=DECL_DEG, location=MELBOURNE)
        assert _rms(_err_deg(est.magnetometer_rad, est.t_s)) < 4.0
        assert _rms(_err_deg(est.orientation_rad, est.t_s)) < 0.5  # synthetic azimuth is exact (magnetic)
        # The gyroscope, bias removed from the 3 s still start, drifts little over 70 s.
        g = _err_deg(est.gyroscope_rad, est.t_s)
        assert abs(g[-1] - g[0]) < 3.0
        np.testing.assert_allclose(est.gyro_bias_radps, [0.004, -0.003, 0.006], atol=1e-3)

    def test_common_grid_is_uniform_at_the_fastest_rate(self):
        rec = _recording(gyro_hz=100.0, mag_hz=40.0)
        est = estimate_heading(rec)
        dt = np.diff(est.t_s)
        assert np.allclose(dt, dt[0]) and 1 / dt[0] == pytest.approx(rec.gyroscope.rate_hz)
        assert est.t_s[0] >= max(rec.gyroscope.t_s[0], rec.magnetometer.t_s[0])

    def test_magnetic_reference_without_declination(self):
        est = estimate_heading(_recording())
        assert est.reference == "magnetic" and est.declination_deg is None
        assert any(s.startswith("true north") for s in est.skipped)
        # Without the expected field the ring calibration cannot find the 6 uT offset along the vertical;
        # with the phone pitched 20 deg that leaks 2 uT into the 21.7 uT horizontal field: ~5 deg.
        assert any("undetermined" in n for n in est.notes)
        assert _rms(_err_deg(est.fused_rad, est.t_s, offset_deg=DECL_DEG)) < 5.0

    def test_declination_from_gps_and_world_magnetic_model(self):
        from pdrkit.geomag import magnetic_field

        est = estimate_heading(_recording(gps=True))
        expected = magnetic_field(-37.799, 144.94, est_date(), alt_m=30.0).declination_deg
        assert est.reference == "true"
        assert est.declination_deg == pytest.approx(expected, abs=1e-6)
        assert any("first GPS fix" in n for n in est.notes)

    def test_declination_from_location(self):
        est = estimate_heading(_recording(), location=(-37.799, 144.94))
        assert est.reference == "true" and est.declination_deg == pytest.approx(11.8, abs=0.2)

    def test_magnetic_disturbance_is_rejected(self):
        # A magnet near the phone for 5 s: +20 uT along the device's -x axis and +25 uT along z.
        rec = _recording(disturbance=(33.0, 38.0, np.array([-20.0, 0.0, 25.0])))
        est = estimate_heading(rec, declination_deg=DECL_DEG, location=MELBOURNE)
        window = (est.t_s > 33.2) & (est.t_s < 37.8)
        assert not est.compass_valid[window].any()
        assert np.max(np.abs(_err_deg(est.magnetometer_rad, est.t_s)[window])) > 30.0
        assert np.max(np.abs(_err_deg(est.fused_rad, est.t_s)[window])) < 5.0

    def test_disturbance_perpendicular_to_the_field_is_caught_by_the_gyroscope(self):
        # 27 uT across the 60 uT field changes its magnitude by 3 % and dip by < 8 deg, inside the
        # tolerances (15 %, 10 deg); the compass swings by up to 68 deg.  The magnitude and dip checks
        # pass it, but the compass disagrees with the gyroscope-propagated heading, so it is rejected.
        rec = _recording(disturbance=(33.0, 38.0, np.array([25.0, 10.0, -5.0])))
        window = None
        for gate, rejected, max_err in ((math.radians(15.0), True, 8.0), (math.inf, False, None)):
            est = estimate_heading(rec, declination_deg=DECL_DEG, location=MELBOURNE,
                                   settings=HeadingSettings(consistency_gate_rad=gate, smoother=None))
            window = (est.t_s > 33.2) & (est.t_s < 37.8)
            assert np.max(np.abs(_err_deg(est.magnetometer_rad, est.t_s)[window])) > 40.0
            err = np.max(np.abs(_err_deg(est.fused_rad, est.t_s)[window]))
            if rejected:
                assert est.compass_valid[window].mean() < 0.05
                # 8 deg: the gyroscope's drift over the 5 s patch plus the filter's lag after the 30 s turn.
                assert err < max_err
            else:  # the gate is what does it: without it the field checks alone let the compass pull
                assert est.compass_valid[window].mean() > 0.5
                assert err > 20.0
        # The default smoother, even without the gate, fuses the compass as one independent heading per
        # 5 s against the gyroscope's whole-recording bias, so the 5 s patch (68 deg swing) moves it
        # little: measured 6.6 deg, where the filter without the gate was pulled by more than 20.
        est = estimate_heading(rec, declination_deg=DECL_DEG, location=MELBOURNE,
                               settings=HeadingSettings(consistency_gate_rad=math.inf))
        window = (est.t_s > 33.2) & (est.t_s < 37.8)
        assert est.method == "rts smoother" and est.compass_valid[window].mean() > 0.5
        assert np.max(np.abs(_err_deg(est.fused_rad, est.t_s)[window])) < 8.0

    def test_no_magnetometer_takes_north_from_the_phone_orientation(self):
        # The phone's orientation azimuth is absolute (its own fusion, on its calibrated
        # magnetometer): without a magnetometer stream it gives the heading its north.
        est = estimate_heading(_recording(with_mag=False), declination_deg=DECL_DEG)
        assert est.reference == "true" and est.magnetometer_rad is None
        assert any("north from the phone's own orientation" in s for s in est.notes)
        assert _rms(_err_deg(est.fused_rad, est.t_s)) < 4.0

    def test_no_magnetometer_is_relative(self):
        est = estimate_heading(_recording(with_mag=False, orientation=False))
        assert est.reference == "relative" and est.magnetometer_rad is None
        assert est.fused_rad[0] == 0.0
        assert any(s.startswith("magnetometer heading") for s in est.skipped)
        rel = est.fused_rad - (_truth_heading(est.t_s) - _truth_heading(est.t_s[:1]))
        assert np.max(np.abs(np.degrees(rel))) < 3.0

    def test_no_gyroscope_is_magnetometer_only(self):
        est = estimate_heading(_recording(with_gyro=False), declination_deg=DECL_DEG)
        assert est.gyroscope_rad is None
        assert any(s.startswith("gyroscope heading") for s in est.skipped)
        assert _rms(_err_deg(est.fused_rad, est.t_s)) < 4.0

    def test_no_accelerometer_assumes_flat(self):
        est = estimate_heading(_recording(with_acc=False))
        assert any("assumed to lie flat" in n for n in est.notes)

    def test_no_heading_sensors(self):
        with pytest.raises(RecordingError, match="no gyroscope or magnetometer"):
            estimate_heading(_recording(with_gyro=False, with_mag=False))

    def test_lead_simulator_walk(self):
        from pdrkit.simulate import simulate_walk

        w = simulate_walk()
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps), "magnetometer": (w.t_s, w.mag_uT)}, source="sim")
        est = estimate_heading(rec, declination_deg=w.settings.declination_deg)
        err = np.degrees(wrap_pi(est.fused_rad - np.interp(est.t_s, w.t_s, w.heading_rad)))
        assert _rms(err) < 3.0


def est_date():
    import datetime as dt

    return dt.datetime(2023, 5, 7, 9, 0, 0)


class TestEstimateApi:
    def test_at_interpolates_across_the_wrap(self):
        from pdrkit.heading import HeadingEstimate

        t = np.array([0.0, 1.0, 2.0])
        est = HeadingEstimate(t, np.radians([350.0, 370.0, 190.0]), None, None, None, "true", 11.5)
        assert math.degrees(est.at(0.5)) == pytest.approx(0.0, abs=1e-9)
        assert math.degrees(est.at(0.25)) == pytest.approx(355.0)
        np.testing.assert_allclose(np.degrees(est.at([-5.0, 9.0])), [350.0, 190.0])  # held at the ends
        with pytest.raises(PdrkitError, match="no gyroscope heading"):
            est.at(0.5, which="gyroscope")
        with pytest.raises(PdrkitError, match="'which' must be one of"):
            est.at(0.5, which="compass")

    def test_to_frame(self):
        est = estimate_heading(_recording(), declination_deg=DECL_DEG)
        df = est.to_frame()
        assert list(df.columns) == ["t_s", "fused_deg", "magnetometer_deg", "gyroscope_deg", "orientation_deg"]
        vals = df.drop(columns="t_s").to_numpy()
        assert vals.min() >= 0.0 and vals.max() < 360.0
        assert list(estimate_heading(_recording(with_mag=False, orientation=False)).to_frame().columns) == ["t_s", "fused_deg", "gyroscope_deg"]

    def test_summary(self):
        s = estimate_heading(_recording(), declination_deg=DECL_DEG).summary()
        assert s["heading_reference"] == "true" and s["declination_deg"] == 11.5
        assert 0.0 <= s["compass_rejected_fraction"] < 0.5

    def test_bad_arguments(self):
        rec = _recording()
        with pytest.raises(PdrkitError, match="'declination_deg'"):
            estimate_heading(rec, declination_deg="east")
        with pytest.raises(PdrkitError, match="'location'"):
            estimate_heading(rec, location=(1.0,))
        with pytest.raises(PdrkitError, match="'mag_calibration'"):
            estimate_heading(rec, mag_calibration="magcal.mat")
        with pytest.raises(PdrkitError, match="'field_tolerance'"):
            HeadingSettings(field_tolerance=0)


def _turns(est, which="fused", min_still_s=0.8):
    """Turns between consecutive steady periods of the fused heading: differences of unwrapped means, deg."""
    segs = steady_segments(est.t_s, est.fused_rad, min_duration_s=min_still_s)
    arr = getattr(est, f"{which}_rad")
    means = [np.mean(arr[(est.t_s >= a) & (est.t_s <= b)]) for a, b, _ in segs]
    return np.degrees(np.diff(means))


class TestSeedRecordings:
    def test_rotate_four_turns_within_ten_degrees(self):
        from pdrkit.io import read

        truth_turns = [-90.0, 90.0, -90.0, 180.0]  # the report: 90 anticlockwise, 90 cw, 90 acw, 180 cw
        est = estimate_heading(read(corpus_path("seed/rotate.mat")))
        assert any("assumed to lie flat" in n for n in est.notes)  # rotate.mat has no accelerometer
        turns = _turns(est)
        assert len(turns) == 4
        np.testing.assert_allclose(turns, truth_turns, atol=10.0)  # the 10 deg

    def test_fieldwalk3_legs_match_gps_course(self):
        from pdrkit.io import read

        rec = read(corpus_path("seed/fieldwalk3.mat"))
        est = estimate_heading(rec)
        assert est.reference == "true" and est.declination_deg == pytest.approx(11.8, abs=0.3)
        g = rec.gps
        moving = np.isfinite(g.course_deg) & (g.speed_mps > 0.5)
        tg, course = g.t_s[moving], np.unwrap(np.radians(g.course_deg[moving]))
        # Legs: the GPS course steady (< 10 deg/s over 3 s) for 5 s or more; trim 1 s at each end.
        legs = steady_segments(tg, course, max_rate_radps=math.radians(10), min_duration_s=5.0, smoothing_s=3.0)
        assert len(legs) == 4  # the rectangle
        for a, b, _ in legs:
            m = (est.t_s >= a + 1) & (est.t_s <= b - 1)
            mg = (tg >= a + 1) & (tg <= b - 1)
            err = math.degrees(wrap_pi(circular_mean(est.fused_rad[m]) - circular_mean(course[mg])))
            assert abs(err) < 10.0, f"leg {a:.0f}-{b:.0f} s: fused off the GPS course by {err:.1f} deg"


class TestNevaTableTurns:
    """Turns on a table (50 Hz, still between): the gyroscope with its bias removed is the best reference;
    the phone's own orientation disagrees with both gyroscope and compass by up to 25 deg per turn."""

    @pytest.mark.parametrize(
        "name, smoother",
        [
            ("heading_north.mat", True),
            ("heading_north.mat", False),
            ("heading_test.mat", True),
            pytest.param(
                "heading_test.mat", False,
                marks=pytest.mark.xfail(
                    strict=True,
                    reason="causal filter, indoor field: the compass turns 139-253 deg for the gyroscope's 91-189 (a heading-"
                    "dependent distortion the calibration does not remove); magnitude and dip pass the checks, and "
                    "the gyroscope consistency gate (15 deg) passes most of it, so the last turn is 194 deg, gyroscope "
                    "189 (was 203 before the gate); the default smoother keeps it within 5 deg",
                ),
            ),
        ],
    )
    def test_fused_turns_agree_with_gyroscope(self, name, smoother):
        from pdrkit.io import read

        settings = HeadingSettings() if smoother else HeadingSettings(smoother=None)
        est = estimate_heading(read(corpus_path(f"matlab-mobile/neva-y/{name}")), settings=settings)
        assert any("bias" in n and "still" in n for n in est.notes)
        fused, gyro = _turns(est), _turns(est, "gyroscope")
        assert len(fused) >= 4
        # The compass (rejected while turning) corrects the gyro only between turns: 5 deg.
        np.testing.assert_allclose(fused, gyro, atol=5.0)


def test_plot_heading(tmp_path):
    from pdrkit.plots.heading import plot_heading

    est = estimate_heading(_recording(disturbance=(33.0, 38.0, np.array([-20.0, 0.0, 25.0]))), declination_deg=DECL_DEG)
    p = plot_heading(est, tmp_path / "heading.png", title="synthetic")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


class TestCliOptions:
    def _parse(self, argv):
        from pdrkit.cli._heading_args import add_heading_arguments

        p = argparse.ArgumentParser()
        add_heading_arguments(p)
        return p.parse_args(argv)

    def test_options(self):
        from pdrkit.cli._heading_args import heading_options
        from pdrkit.heading import HeadingNoise
        from pdrkit.magnetometer import MagneticCalibration

        args = self._parse([
            "--mag-calibration", str(corpus_path("matlab-mobile/neva-y/magcal.mat")),
            "--declination", "11.5", "--location=-37.8,144.96",
            "--noise", str(corpus_path("matlab-mobile/neva-y/mag-cov.mat")),
        ])
        opts = heading_options(args)
        assert isinstance(opts["mag_calibration"], MagneticCalibration) and opts["mag_calibration"].fit in ("eye", "diag", "sym")
        assert opts["declination_deg"] == 11.5 and opts["location"] == (-37.8, 144.96)
        assert isinstance(opts["noise"], HeadingNoise)
        assert heading_options(self._parse([])) == {}

    def test_calibration_recording_without_magnetometer(self):
        from pdrkit.cli._heading_args import heading_options

        with pytest.raises(RecordingError, match="no magnetometer"):
            heading_options(self._parse(["--mag-calibration", str(corpus_path("seed/uni47steps_run2.mat"))]))

    @pytest.mark.parametrize("argv", [["--location", "north"], ["--location", "95,10"], ["--declination", "east"]])
    def test_bad_values_are_usage_errors(self, argv, capsys):
        with pytest.raises(SystemExit) as e:
            self._parse(argv)
        assert e.value.code == 2


def test_field_without_a_date_is_reproducible_within_a_day():
    # Regression: the model was evaluated at the current second, so two runs differed in the last digits.
    import datetime as dt

    from pdrkit.geomag import magnetic_field

    midnight = dt.datetime.combine(dt.datetime.now(dt.timezone.utc).date(), dt.time(), dt.timezone.utc)
    assert magnetic_field(-37.8, 144.96).declination_deg == magnetic_field(-37.8, 144.96, midnight).declination_deg


def _rotate_about(v, axis, angle):
    """Rodrigues: rotate rows of v about the unit rows of axis by angle (rad)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.einsum("ij,ij->i", axis, v)[:, None] * (1 - c)


class TestUnusableCompass:
    """A compass that points anywhere carries no north: the heading must say it is relative."""

    def _walk(self):
        from pdrkit.simulate import simulate_walk

        return simulate_walk(duration_s=120.0, rate_hz=50.0, seed=4)

    def test_random_compass_gives_relative_gyroscope_heading(self):
        w = self._walk()
        up = w.acc_mps2 / np.linalg.norm(w.acc_mps2, axis=1, keepdims=True)
        # The field turned about the vertical by a new uniformly random angle every 3 s: magnitude
        # and dip stay right (every disturbance check passes), the direction is noise.
        rng = np.random.default_rng(0)
        angle = rng.uniform(-np.pi, np.pi, int(w.t_s[-1] / 3) + 1)[(w.t_s / 3).astype(int)]
        mag = _rotate_about(w.mag_uT, up, angle)
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                               "magnetometer": (w.t_s, mag)}, source="sim")
        est = estimate_heading(rec, declination_deg=w.settings.declination_deg)
        assert est.reference == "relative"
        assert any("compass is unusable" in s for s in est.skipped)
        assert not any(s.startswith("true north") for s in est.skipped)
        assert est.magnetometer_rad is None
        np.testing.assert_allclose(est.fused_rad, est.gyroscope_rad)
        assert est.fused_rad[0] == pytest.approx(0.0, abs=1e-12)

    def test_random_compass_with_phone_orientation_takes_north_from_it(self):
        w = self._walk()
        up = w.acc_mps2 / np.linalg.norm(w.acc_mps2, axis=1, keepdims=True)
        rng = np.random.default_rng(0)
        angle = rng.uniform(-np.pi, np.pi, int(w.t_s[-1] / 3) + 1)[(w.t_s / 3).astype(int)]
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                               "magnetometer": (w.t_s, _rotate_about(w.mag_uT, up, angle)),
                               "orientation": (w.t_s, w.orientation_rad)},
                              source="sim", metadata={"orientation_reference": "magnetic"})
        est = estimate_heading(rec, declination_deg=w.settings.declination_deg)
        assert est.reference == "true" and est.magnetometer_rad is None
        assert any("compass is unusable" in s and "orientation instead" in s for s in est.skipped)
        err = np.degrees(wrap_pi(est.fused_rad - np.interp(est.t_s, w.t_s, w.heading_rad)))
        assert _rms(err) < 3.0  # as good as with a clean compass (test_lead_simulator_walk: 3 deg)

    def test_rejected_compass_without_declination_takes_north_from_the_phone_orientation(self):
        # No declination (no GPS): a "true north" skipped entry precedes the magnetometer's; every
        # compass sample is rejected (field magnitude alternating 0.3x / 3x), and the phone's
        # orientation gives magnetic north.  The magnetometer's entry must say so.
        w = self._walk()
        factor = np.where((w.t_s.astype(int) % 2) == 0, 0.3, 3.0)[:, None]
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                               "magnetometer": (w.t_s, w.mag_uT * factor), "orientation": (w.t_s, w.orientation_rad)},
                              source="sim", metadata={"orientation_reference": "magnetic"})
        est = estimate_heading(rec, settings=HeadingSettings(self_calibrate=False))
        assert est.reference == "magnetic"
        mag_entries = [s for s in est.skipped if s.startswith("magnetometer heading")]
        assert len(mag_entries) == 1 and mag_entries[0].endswith("north from the phone's orientation instead")
        assert any(s.startswith("true north") for s in est.skipped)  # magnetic north: still no declination

    def test_true_compass_is_still_fused(self):
        w = self._walk()
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                               "magnetometer": (w.t_s, w.mag_uT)}, source="sim")
        est = estimate_heading(rec, declination_deg=w.settings.declination_deg)
        assert est.reference == "true" and est.magnetometer_rad is not None
        assert math.degrees(est.offset_fit.spread_rad) < 10.0

    def test_no_accepted_compass_sample_gives_relative(self):
        w = self._walk()
        # The field's magnitude alternates between 0.3 and 3 times the true one every second: no sample
        # is within 15 % of the recording's median field, so every one is rejected as disturbed.
        factor = np.where((w.t_s.astype(int) % 2) == 0, 0.3, 3.0)[:, None]
        rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                               "magnetometer": (w.t_s, w.mag_uT * factor)}, source="sim")
        est = estimate_heading(rec, declination_deg=w.settings.declination_deg,
                               mag_calibration=None, settings=HeadingSettings(self_calibrate=False))
        assert est.reference == "relative"
        assert any("no compass sample passed" in s for s in est.skipped)
