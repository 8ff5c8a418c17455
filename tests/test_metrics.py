"""Metrics: alignment, error statistics, track/GPS comparison, turns, heading against GPS course."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import corpus_path
from pdrkit import read
from pdrkit.errors import PdrkitError
from pdrkit.geo import local2geodetic
from pdrkit.metrics import (
    ate_m,
    compare_with_gps,
    compare_with_track,
    distance_error,
    leg_heading_errors,
    loop_closure,
    position_errors,
    rigid_align_2d,
    rotation_deg,
    step_count_error,
    turn_errors,
    turns_from_heading,
)
from pdrkit.path import Track, dead_reckon
from pdrkit.recording import GpsFixes

ATOL = 1e-9  # exact transforms: only float rounding remains


def read_quietly(rel):
    """``import matio`` emits a pandas deprecation warning at import time (third-party); import it
    quietly before reading so warnings-as-errors tests the reader, not the dependency."""
    path = corpus_path(rel)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import matio  # noqa: F401
    return read(path)


def compass_rotate(xy, deg):
    """Rotate (east, north) points clockwise by ``deg`` (every bearing increases by deg)."""
    a = np.radians(deg)
    e, n = xy[:, 0], xy[:, 1]
    return np.column_stack([e * np.cos(a) + n * np.sin(a), -e * np.sin(a) + n * np.cos(a)])


def square_track():
    h = np.repeat(np.radians([0.0, 90.0, 180.0, 270.0]), 10)
    return dead_reckon(1.0 + 0.5 * np.arange(40), 0.5, h)


class TestRigidAlign:
    @settings(max_examples=50, deadline=None)
    @given(deg=st.floats(-179.0, 179.0), dx=st.floats(-100, 100), dy=st.floats(-100, 100), seed=st.integers(0, 1000))
    def test_recovers_rotation_and_translation(self, deg, dx, dy, seed):
        est = np.random.default_rng(seed).uniform(-50, 50, (30, 2))
        ref = compass_rotate(est, deg) + [dx, dy]
        R, t, aligned = rigid_align_2d(est, ref)
        np.testing.assert_allclose(aligned, ref, atol=ATOL)
        np.testing.assert_allclose(t, [dx, dy], atol=ATOL)
        assert rotation_deg(R) == pytest.approx(deg, abs=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)

    def test_compass_sign(self):
        # A track whose bearings are all 10 degrees too small needs +10 degrees (clockwise).
        ref = np.array([[0.0, 10.0], [10.0, 10.0], [10.0, 0.0]])
        est = compass_rotate(ref, -10.0)
        R, _, _ = rigid_align_2d(est, ref)
        assert rotation_deg(R) == pytest.approx(10.0, abs=ATOL)

    def test_with_scale(self):
        est = np.random.default_rng(3).normal(size=(20, 2)) * 10
        ref = 1.3 * compass_rotate(est, 40.0) + [5.0, -2.0]
        R, t, aligned = rigid_align_2d(est, ref, with_scale=True)
        np.testing.assert_allclose(aligned, ref, atol=ATOL)
        assert np.sqrt(np.linalg.det(R)) == pytest.approx(1.3, abs=1e-12)
        assert rotation_deg(R) == pytest.approx(40.0, abs=1e-9)

    def test_no_reflection(self):
        est = np.random.default_rng(4).normal(size=(20, 2))
        mirrored = est * [-1.0, 1.0]
        R, _, _ = rigid_align_2d(est, mirrored)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)

    def test_single_pair_is_translation(self):
        R, t, aligned = rigid_align_2d([[1.0, 2.0]], [[4.0, 6.0]])
        np.testing.assert_array_equal(R, np.eye(2))
        np.testing.assert_allclose(aligned, [[4.0, 6.0]])

    def test_nan_rows_ignored(self):
        est = np.random.default_rng(5).normal(size=(10, 2))
        ref = compass_rotate(est, 30.0)
        ref[3] = np.nan
        R, _, aligned = rigid_align_2d(est, ref)
        assert rotation_deg(R) == pytest.approx(30.0, abs=1e-9)
        assert np.all(np.isfinite(aligned))

    def test_bad_shape(self):
        with pytest.raises(PdrkitError, match="est_xy"):
            rigid_align_2d(np.zeros((3, 3)), np.zeros((3, 2)))


class TestPositionErrors:
    def test_hand_example(self):
        est = np.zeros((4, 2))
        ref = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0], [0.0, -4.0]])  # distances 1, 2, 3, 4
        e = position_errors(est, ref)
        assert e["n"] == 4
        assert e["mean_m"] == 2.5
        assert e["rmse_m"] == pytest.approx(np.sqrt(7.5))
        assert e["p75_m"] == pytest.approx(3.25)  # linear interpolation (Hyndman-Fan type 7)
        assert e["median_m"] == 2.5 and e["max_m"] == 4.0

    @settings(max_examples=50, deadline=None)
    @given(seed=st.integers(0, 10_000), n=st.integers(1, 60))
    def test_percentile_matches_numpy(self, seed, n):
        rng = np.random.default_rng(seed)
        est, ref = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        d = np.linalg.norm(est - ref, axis=1)
        e = position_errors(est, ref)
        assert e["p75_m"] == pytest.approx(np.percentile(d, 75, method="linear"), abs=1e-12)
        assert e["rmse_m"] == pytest.approx(np.sqrt(np.mean(d**2)), abs=1e-12)
        assert ate_m(est, ref) == pytest.approx(e["rmse_m"] / np.sqrt(2), abs=1e-12)

    def test_empty(self):
        e = position_errors(np.full((2, 2), np.nan), np.zeros((2, 2)))
        assert e["n"] == 0 and np.isnan(e["rmse_m"])


class TestCompareWithTrack:
    def test_rotated_reference_aligns_exactly(self):
        tr = square_track()
        ref = compass_rotate(tr.en_m, 12.0) + [3.0, -1.0]
        c = compare_with_track(tr, tr.t_s, ref)
        assert c["n"] == len(tr) and c["n_outside"] == 0
        assert c["rmse_m"] > 1.0
        assert c["aligned_rmse_m"] == pytest.approx(0.0, abs=1e-9)
        assert c["aligned_p75_m"] == pytest.approx(0.0, abs=1e-9)
        assert c["alignment_rotation_deg"] == pytest.approx(12.0, abs=1e-9)
        assert c["ate_m"] == pytest.approx(0.0, abs=1e-9)

    def test_interpolates_in_time(self):
        tr = Track([0.0, 1.0, 2.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0])
        c = compare_with_track(tr, [0.5, 1.5], [[0.5, 0.0], [1.0, 0.5]])
        assert c["max_m"] == pytest.approx(0.0, abs=ATOL)

    def test_outside_span_hold_and_drop(self):
        tr = Track([1.0, 2.0], [0.0, 1.0], [0.0, 0.0])
        ref_t = [0.0, 1.5, 5.0]
        ref = [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]  # walker stood at start before and at end after
        hold = compare_with_track(tr, ref_t, ref)
        assert hold["n"] == 3 and hold["n_outside"] == 2 and hold["max_m"] == pytest.approx(0.0)
        drop = compare_with_track(tr, ref_t, ref, outside="drop")
        assert drop["n"] == 1 and drop["n_outside"] == 2

    def test_drift_and_loop_closure(self):
        # An east-going 10 m track that truly went 10 m north-east of... its end is 3 m off.
        tr = dead_reckon([1.0, 2.0], [5.0, 5.0], [np.pi / 2, np.pi / 2])
        ref = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 3.0]])
        c = compare_with_track(tr, tr.t_s, ref)
        assert c["final_error_m"] == pytest.approx(3.0)
        assert c["path_length_m"] == pytest.approx(10.0)
        assert c["drift_pct"] == pytest.approx(30.0)
        assert c["loop_closure_m"] == pytest.approx(10.0)
        assert c["loop_closure_pct"] == pytest.approx(100.0)
        assert compare_with_track(tr, tr.t_s, ref, path_length_m=20.0)["drift_pct"] == pytest.approx(15.0)

    def test_square_closes(self):
        lc = loop_closure(square_track())
        assert lc["loop_closure_m"] == pytest.approx(0.0, abs=1e-9)

    def test_no_reference_points(self):
        c = compare_with_track(square_track(), [], np.zeros((0, 2)))
        assert c["n"] == 0 and np.isnan(c["rmse_m"]) and np.isnan(c["aligned_rmse_m"])


class TestCompareWithGps:
    def test_gps_on_the_track(self):
        tr = square_track()
        origin = (-37.8, 144.96, 30.0)
        t = np.arange(1.0, 20.0, 1.0)
        en = tr.position_at(t)
        lat, lon, alt = local2geodetic(en[:, 0], en[:, 1], None, *origin)
        gps = GpsFixes.from_columns(t, lat, lon, alt_m=alt, speed_mps=np.full(t.size, 1.0),
                                    accuracy_m=np.full(t.size, 3.0))
        c = compare_with_gps(tr, gps, origin)
        assert c["rmse_m"] == pytest.approx(0.0, abs=1e-6)  # pymap3d round trip: micrometres
        assert c["gps_fixes"] == t.size and c["gps_median_accuracy_m"] == 3.0
        assert c["distance_m"] == pytest.approx(20.0)
        # Speed 1 m/s from the first fix (1 s) to the track's last step (20.5 s), but no fixes after 19 s.
        assert c["gps_distance_m"] == pytest.approx(18.0, abs=1e-9)
        assert c["distance_error_pct"] == pytest.approx(100 * (20.0 - 18.0) / 18.0)


class TestCounts:
    def test_step_count_error(self):
        assert step_count_error(102, 100) == {"error": 2, "error_pct": 2.0, "abs_error_pct": 2.0}
        assert step_count_error(95, 100)["error_pct"] == -5.0
        with pytest.raises(PdrkitError, match="truth"):
            step_count_error(5, 0)

    def test_distance_error(self):
        d = distance_error(36.8, 37.48)
        assert d["error_m"] == pytest.approx(-0.68)
        assert d["abs_error_pct"] == pytest.approx(100 * 0.68 / 37.48)


def synthetic_heading(turns_deg, *, leg_s=6.0, turn_s=1.5, start_deg=0.0, sway_deg=8.0, noise_deg=1.0,
                      rate_hz=50.0, seed=0):
    """A walk's heading: straight legs joined by smooth turns, with step sway and noise; wrapped."""
    n_legs = len(turns_deg) + 1
    t = np.arange(0.0, n_legs * leg_s + len(turns_deg) * turn_s, 1.0 / rate_hz)
    h = np.full(t.size, np.radians(start_deg))
    for k, ang in enumerate(turns_deg):
        t0 = (k + 1) * leg_s + k * turn_s
        prog = np.clip((t - t0) / turn_s, 0, 1)
        h += np.radians(ang) * (0.5 - 0.5 * np.cos(np.pi * prog))
    rng = np.random.default_rng(seed)
    h += np.radians(sway_deg) * np.sin(2 * np.pi * 1.8 * t) + np.radians(noise_deg) * rng.standard_normal(t.size)
    return t, np.angle(np.exp(1j * h))


class TestTurns:
    TURN_TOL_DEG = 3.0  # 1 degree noise, 8 degree sway at 1.8 Hz: medians over 1 s settle within 3

    def test_synthetic_turns(self):
        truth = [90.0, -90.0, 45.0, 180.0, -135.0]
        t, h = synthetic_heading(truth)
        tr = turns_from_heading(t, h)
        assert len(tr) == len(truth)
        np.testing.assert_allclose(tr.angle_deg, truth, atol=self.TURN_TOL_DEG)
        assert np.all(tr.t_end_s > tr.t_start_s)

    def test_across_plus_minus_180(self):
        t, h = synthetic_heading([45.0, -60.0], start_deg=160.0)  # 160 -> 205 -> 145 degrees
        tr = turns_from_heading(t, h)
        np.testing.assert_allclose(tr.angle_deg, [45.0, -60.0], atol=self.TURN_TOL_DEG)

    def test_still_phone_has_no_turns(self):
        t = np.arange(0.0, 60.0, 0.02)
        h = np.radians(123.0) + np.radians(1.0) * np.random.default_rng(1).standard_normal(t.size)
        assert len(turns_from_heading(t, h)) == 0

    def test_sway_alone_is_not_a_turn(self):
        t, h = synthetic_heading([], leg_s=60.0, sway_deg=15.0)
        assert len(turns_from_heading(t, h)) == 0

    def test_rotate_mat_gyroscope(self):
        rec = read_quietly("seed/rotate.mat")
        truth = [-90.0, 90.0, -90.0, 180.0]  # rotate.mat.truth.json: turns_deg
        g = rec.gyroscope
        # Phone flat: heading (clockwise) = -integral of the z rate.
        rate = -g.values[:, 2]
        h = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(g.t_s))])
        tr = turns_from_heading(g.t_s, h)
        # Hand rotations to nominal angles: the report says "90" and "180"; the gyroscope
        # agrees within 10 degrees on each (measured -91, 95, -99, 189), so allow 15.
        np.testing.assert_allclose(tr.angle_deg, truth, atol=15.0)

    def test_fieldwalk3_orientation_four_left_turns(self):
        rec = read_quietly("seed/fieldwalk3.mat")
        o = rec.orientation
        tr = turns_from_heading(o.t_s, o.values[:, 0])
        # Truth note: four left (anticlockwise) turns around a rectangle.  The phone's azimuth is
        # magnetically disturbed, so only count and direction, with a wide angle window.
        assert len(tr) == 4
        assert np.all((tr.angle_deg < -60) & (tr.angle_deg > -120))


class TestTurnErrors:
    def test_exact_match(self):
        e = turn_errors([92.0, -88.0], [90.0, -90.0])
        assert e["n_matched"] == 2 and e["errors_deg"] == [2.0, 2.0]
        assert e["mean_abs_deg"] == 2.0 and e["bias_deg"] == 2.0

    def test_missed_and_extra(self):
        e = turn_errors([88.0, 91.0], [90.0, -90.0, 90.0])
        assert e["n_matched"] == 2 and e["n_missed"] == 1 and e["n_extra"] == 0
        assert e["errors_deg"] == [-2.0, 1.0]
        e = turn_errors([88.0, 40.0, -91.0], [90.0, -90.0])
        assert e["n_extra"] == 1 and e["errors_deg"] == [-2.0, -1.0]

    def test_no_wrap_for_rotations(self):
        assert turn_errors([-180.0], [180.0], gap_penalty_deg=400.0)["errors_deg"] == [-360.0]

    def test_empty(self):
        e = turn_errors([], [90.0])
        assert e["n_missed"] == 1 and np.isnan(e["mean_abs_deg"])


class TestLegHeading:
    def test_constant_offset(self):
        t = np.arange(48.0)
        course = np.repeat([0.0, 90.0, 180.0, 270.0], 12)
        gps = GpsFixes.from_columns(t, np.zeros(48), np.zeros(48), speed_mps=np.full(48, 1.4), course_deg=course)
        ht = np.arange(0.0, 48.0, 0.1)
        heading = np.radians(np.repeat([0.0, 90.0, 180.0, 270.0], 120) + 5.0)
        e = leg_heading_errors(ht, heading, gps)
        assert e["n_legs"] == 4
        np.testing.assert_allclose(e["errors_deg"], 5.0, atol=1e-9)
        assert e["bias_deg"] == pytest.approx(5.0) and e["debiased_max_abs_deg"] == pytest.approx(0.0, abs=1e-9)
