"""GPS self-calibration of the step length (issue 17): synthetic walks with exact truth, GPS made
bad at test time (jumps, teleports, nan, +-1e308), and the corpus walks the issue names."""

from __future__ import annotations

import dataclasses
import glob
import json
import math

import numpy as np
import pandas as pd
import pytest

import pdrkit
from pdrkit.errors import PdrkitError
from pdrkit.gps_calibration import (SIGMA_PER_ACCURACY, GpsCalibrationSettings, choose_lengths, fit_gps_gain,
                                    chi2_survival, gps_path_length, stretch_covariance,
                                    screen_fixes, walking_stretches)
from pdrkit.recording import GpsFixes
from pdrkit.simulate import simulate_walk, write_simulation
from pdrkit.step_length import StepLengthProfile, step_lengths
from pdrkit.steps import detect_steps

from conftest import CORPUS, corpus_path

#: The simulated walker's own Weinberg gain: 1.2 times the library's default, so the default model
#: puts its steps a sixth short (a long-striding walker, as in the issue).
WALKER_GAIN = 1.2
#: Calibrated distance against the simulation's exact distance.  The GPS noise is 2 m per fix
#: (white), smoothed over 5 fixes and compared over 20 s stretches of about 28 m; the residual is
#: the corner cutting of the smoothed path at the walk's four 90-degree turns (about 1 % of the
#: path) and the stretch noise; 3 % is the issue's calibrated target.
SIM_TOL = 0.03
#: Bad fixes are dropped, and dropping fixes changes which noisy fixes the moving means average;
#: the scale of that change is the gain's own standard error (0.032, 2.7 % here, from the fixes' stated
#: 4 m accuracy), so a corrupted walk's gain must lie within two standard errors of the clean walk's
#: (measured: at most 1.0 %, for 10 % of the fixes gone).
BAD_FIX_SDS = 2.0


@pytest.fixture(scope="module")
def walk():
    return simulate_walk(duration_s=150.0, rate_hz=50.0, step_length_m=0.85,
                         weinberg_k=StepLengthProfile().weinberg_k * WALKER_GAIN, leg_s=30.0, seed=4)


@pytest.fixture(scope="module")
def walk_steps(walk):
    st = detect_steps(walk.t_s, walk.acc_mps2)
    return st, step_lengths(st)


def _fixes(walk, **changes) -> GpsFixes:
    g = {k: np.array(v, float) for k, v in walk.gps.items() if k in GpsFixes.__dataclass_fields__}
    g.update(changes)
    return GpsFixes(**g)


class TestSynthetic:
    def test_long_strides_recovered(self, walk, walk_steps):
        st, L = walk_steps
        assert st.count == walk.step_t_s.size
        assert L.sum() < 0.9 * walk.distance_m  # the default model is short for this walker
        cal = fit_gps_gain(st.t_s, L, _fixes(walk))
        assert cal.trusted, cal.reason
        assert cal.gain * L.sum() == pytest.approx(walk.distance_m, rel=SIM_TOL)
        assert cal.gain_sd < 0.04 * cal.gain
        assert cal.n_stretches >= 3
        assert cal.chi2_dof < 1  # the simulated noise (2 m a fix, averaged) is within the stated 4 m

    def test_pipeline_reports_the_source(self, walk, tmp_path):
        path = write_simulation(walk, tmp_path)
        res = pdrkit.run(pdrkit.read(path))
        s = res.summary()
        assert s["distance_source"] == "gps-calibrated"
        assert s["distance_m"] == pytest.approx(walk.distance_m, rel=SIM_TOL)
        # the uncalibrated totals stay
        assert s["distance_by_method_m"]["weinberg"] == pytest.approx(np.sum(res.lengths_m["weinberg"]))
        assert s["distance_by_method_m"]["weinberg"] < 0.9 * walk.distance_m
        assert any(n.startswith("distance: GPS-calibrated, gain") for n in s["notes"])
        assert s["gps_calibration"]["used"] is True
        spans = np.array(s["gps_calibration"]["stretches_t_s"])
        assert spans.shape == (s["gps_calibration"]["stretches"], 2) and np.all(np.diff(spans, axis=1) > 5)
        np.testing.assert_allclose(res.step_lengths_m, res.gps_calibration.gain * res.lengths_m["weinberg"])

    def test_calibrated_profile_wins(self, walk, walk_steps):
        st, L = walk_steps
        ch = choose_lengths(st.t_s, L, _fixes(walk), profile_calibrated=True)
        assert ch.source == "profile"
        np.testing.assert_array_equal(ch.lengths_m, L)
        assert ch.calibration.trusted and "would scale it" in ch.note

    def test_without_gps_default(self, walk_steps):
        st, L = walk_steps
        ch = choose_lengths(st.t_s, L, None, profile_calibrated=False)
        assert ch.source == "default" and ch.calibration is None
        cal = fit_gps_gain(st.t_s, L, None)
        assert not cal.trusted and "no GPS" in cal.reason


BAD = {
    "nan": lambda lat, lon, i: (np.where(i % 7 == 3, np.nan, lat), lon),
    "+1e308": lambda lat, lon, i: (np.where(i % 9 == 4, 1e308, lat), np.where(i % 9 == 4, 1e308, lon)),
    "-1e308": lambda lat, lon, i: (lat, np.where(i % 11 == 5, -1e308, lon)),
    "zero": lambda lat, lon, i: (np.where(i % 13 == 6, 0.0, lat), np.where(i % 13 == 6, 0.0, lon)),
    # single fixes 150 m off (multipath), every 10th fix
    "jumps": lambda lat, lon, i: (np.where(i % 10 == 5, lat + 150 / 111_000, lat), lon),
    # 8 consecutive fixes 2 km away, then back
    "teleport": lambda lat, lon, i: (np.where((i >= 60) & (i < 68), lat + 0.02, lat), lon),
}


class TestBadGps:
    @pytest.mark.parametrize("kind", sorted(BAD))
    def test_bad_coordinates_never_move_the_gain(self, walk, walk_steps, kind):
        st, L = walk_steps
        clean = fit_gps_gain(st.t_s, L, _fixes(walk))
        g = walk.gps
        lat, lon = BAD[kind](np.asarray(g["lat_deg"]), np.asarray(g["lon_deg"]), np.arange(len(g["t_s"])))
        bad = fit_gps_gain(st.t_s, L, _fixes(walk, lat_deg=lat, lon_deg=lon))
        assert bad.trusted, bad.reason
        assert abs(bad.gain - clean.gain) <= BAD_FIX_SDS * clean.gain_sd
        if kind == "teleport":  # the two stretches across the teleport's jumps are left out
            assert bad.n_stretches_rejected == clean.n_stretches_rejected + 2
            return
        # every corrupted fix is found: the same gain as with those fixes removed from the file
        hit = (lat != g["lat_deg"]) | (lon != g["lon_deg"])
        assert sum(bad.fixes.dropped.values()) == np.count_nonzero(hit)
        kept = {k: np.asarray(v)[~hit] for k, v in g.items() if k in GpsFixes.__dataclass_fields__}
        assert bad.gain == pytest.approx(fit_gps_gain(st.t_s, L, GpsFixes(**kept)).gain, rel=1e-12)

    def test_all_invalid_is_not_calibrated_and_says_why(self, walk, walk_steps):
        st, L = walk_steps
        n = len(walk.gps["t_s"])
        cal = fit_gps_gain(st.t_s, L, _fixes(walk, lat_deg=np.full(n, np.nan)))
        assert not cal.trusted and np.isnan(cal.gain)
        assert f"0 of {n} GPS fixes usable (dropped {n} invalid)" in cal.reason

    def test_poor_accuracy_is_not_calibrated(self, walk, walk_steps):
        st, L = walk_steps
        n = len(walk.gps["t_s"])
        rng = np.random.default_rng(0)
        cal = fit_gps_gain(st.t_s, L, _fixes(walk, accuracy_m=rng.uniform(20, 700, n)))
        assert not cal.trusted and "dropped" in cal.reason and "accuracy" in cal.reason

    def test_stalled_gps_is_not_calibrated(self, walk, walk_steps):
        """Indoors a phone repeats a stale fix: the positions stop while the steps go on."""
        st, L = walk_steps
        g = walk.gps
        idx = np.arange(len(g["t_s"])) // 15 * 15  # every fix repeats the one of 15 s before
        cal = fit_gps_gain(st.t_s, L, _fixes(walk, lat_deg=np.asarray(g["lat_deg"])[idx],
                                             lon_deg=np.asarray(g["lon_deg"])[idx]))
        assert not cal.trusted, cal.gain
        assert "scatter" in cal.reason and cal.chi2_dof > 3  # far beyond the stated 4 m accuracy

    def test_receiver_standing_still_is_not_calibrated(self, walk, walk_steps):
        """Indoors (the IPIN logs) positions of a few metres' accuracy come with a receiver speed of
        about 0 while the steps go on: the receiver is not tracking the walk."""
        st, L = walk_steps
        n = len(walk.gps["t_s"])
        clean = fit_gps_gain(st.t_s, L, _fixes(walk))
        still = fit_gps_gain(st.t_s, L, _fixes(walk, speed_mps=np.full(n, 0.3)))
        assert clean.trusted and not still.trusted
        assert still.reason.startswith("the receiver's own speed (median 0.30 m/s")
        assert still.gain == clean.gain  # the positions are the same; only the trust differs
        no_speed = fit_gps_gain(st.t_s, L, _fixes(walk, speed_mps=np.full(n, np.nan)))
        assert no_speed.trusted  # without a speed column the check is not made
        zeros = fit_gps_gain(st.t_s, L, _fixes(walk, speed_mps=np.zeros(n)))
        assert zeros.trusted  # nor with zeros only (a phone that writes 0 for "no Doppler speed")

    @pytest.mark.parametrize("kind", ["nan", "+1e308", "jumps", "teleport"])
    def test_bad_gps_in_a_file(self, walk, tmp_path, kind):
        """The same corruptions written into a recording file made at test time, through read and run."""
        path = write_simulation(walk, tmp_path / "clean")
        clean = pdrkit.run(pdrkit.read(path)).gps_calibration
        df = pd.read_csv(path)
        fix = df["lat_deg"].notna().to_numpy()
        i = np.arange(int(fix.sum()))
        lat, lon = BAD[kind](df.loc[fix, "lat_deg"].to_numpy(), df.loc[fix, "lon_deg"].to_numpy(), i)
        df.loc[fix, "lat_deg"], df.loc[fix, "lon_deg"] = lat, lon
        bad_dir = tmp_path / "bad"
        bad_dir.mkdir()
        df.to_csv(bad_dir / "walk.csv", index=False, float_format="%.9g")
        res = pdrkit.run(pdrkit.read(bad_dir / "walk.csv"))
        assert res.distance_source == "gps-calibrated", res.gps_calibration.reason
        assert abs(res.gps_calibration.gain - clean.gain) <= BAD_FIX_SDS * clean.gain_sd


class TestParts:
    def test_walking_stretches_split_at_pauses(self):
        t = np.r_[np.arange(0, 30, 0.5), np.arange(40, 52, 0.5), np.arange(60, 62, 0.5)]
        st = walking_stretches(t, stretch_s=10.0, max_step_gap_s=2.0)
        spans = t[st[:, 1]] - t[st[:, 0]]
        assert np.all(t[st[:, 1]] - t[st[:, 0]] > 0)
        assert np.all((spans >= 5) & (spans <= 15))
        assert not np.any((t[st[:, 0]] < 35) & (t[st[:, 1]] > 35))  # never across a pause
        assert not np.any(t[st[:, 1]] > 58)  # the 2 s bout is too short

    def test_stretch_covariance_telescopes_along_a_straight_bout(self):
        """Consecutive stretches share a vertex: along a straight line the error of their sum is that
        of the bout's two ends alone, and stretches of different bouts are independent."""
        acc = np.array([4.0, 6.0, 8.0, 5.0, 3.0])
        rows = np.zeros((4, 13))
        rows[:, 5], rows[:, 6] = acc[:-1], acc[1:]  # start and end vertex accuracy
        rows[:, 7], rows[:, 9] = 1.0, 1.0  # heading east at both ends
        rows[:, 11], rows[:, 12] = [0, 10, 20, 35], [10, 20, 30, 45]  # the 4th starts a new bout
        cov = stretch_covariance(rows)
        sig = SIGMA_PER_ACCURACY * acc
        ones = np.r_[1.0, 1.0, 1.0, 0.0]
        assert ones @ cov @ ones == pytest.approx(sig[0] ** 2 + sig[3] ** 2)
        assert cov[2, 3] == 0 and cov[3, 3] == pytest.approx(sig[3] ** 2 + sig[4] ** 2)
        assert SIGMA_PER_ACCURACY == pytest.approx(1 / 1.5096, rel=1e-4)  # 68 % radius of a circular normal
        rows[1, 9], rows[1, 10] = 0.0, 1.0  # stretch 2 ends heading north: a right angle at vertex 2
        assert stretch_covariance(rows)[1, 2] == pytest.approx(0.0)

    def test_long_recordings_solve_the_tridiagonal_covariance_as_banded(self, monkeypatch):
        """Above _DENSE_MAX_STRETCHES stretches the GLS gain solves the covariance as the tridiagonal
        matrix it is; it gives the dense solve's gain, standard error and chi^2 to rounding."""
        import pdrkit.gps_calibration as gc

        rng = np.random.default_rng(2)
        k = 600
        rows = np.zeros((k, 13))
        rows[:, gc._GPS] = rng.uniform(20, 30, k)
        rows[:, gc._MODEL] = rows[:, gc._GPS] / 1.1 + rng.normal(0, 1, k)
        rows[:, gc._ACC0], rows[:, gc._ACC1] = rng.uniform(3, 10, k), rng.uniform(3, 10, k)
        rows[:, gc._FIRST] = np.arange(k) * 10
        rows[:, gc._LAST] = rows[:, gc._FIRST] + 10 + (rng.random(k) < 0.1)  # some bouts break
        a, b = rng.uniform(0, 2 * np.pi, k), rng.uniform(0, 2 * np.pi, k)
        rows[:, gc._U0E], rows[:, gc._U0N], rows[:, gc._U1E], rows[:, gc._U1N] = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        monkeypatch.setattr(gc, "_DENSE_MAX_STRETCHES", 0)
        banded = gc._gls_gain(rows)
        monkeypatch.setattr(gc, "_DENSE_MAX_STRETCHES", 10**9)
        dense = gc._gls_gain(rows)
        assert banded == pytest.approx(dense, rel=1e-10)

    @pytest.mark.parametrize("dof", [1, 2, 3, 4, 7, 12, 40, 1799, 4000])
    def test_chi2_survival_equals_scipy(self, dof):
        from scipy.special import chdtrc

        for x in (0.0, 0.01, 0.5, dof - 0.5, dof, 1.1 * dof, 2.0 * dof, 5.0 * dof + 10, 300.0):
            assert chi2_survival(x, dof) == pytest.approx(chdtrc(dof, x), rel=1e-9, abs=1e-300)
        with pytest.raises(PdrkitError, match="'dof'"):
            chi2_survival(1.0, 0)
        assert chi2_survival(math.inf, dof) == 0.0 and math.isnan(chi2_survival(math.nan, dof))

    def test_path_length_of_a_straight_walk(self):
        t = np.arange(0.0, 61.0)
        fixes = screen_fixes(GpsFixes.from_columns(t, -37.8 + t * 1.2 / 111_000, np.full(t.size, 144.9),
                                                   accuracy_m=np.full(t.size, 4.0)))
        d, acc = gps_path_length(fixes, 10.0, 50.0)
        assert d == pytest.approx(40 * 1.2 * 111_000 / 111_132, rel=0.01)  # 1 deg of latitude at 38 S
        assert acc == 4.0

    @pytest.mark.parametrize("kw,name", [({"smoothing_s": 0.0}, "smoothing_s"), ({"min_stretches": 1}, "min_stretches"),
                                         ({"gain_range": (1.1, 2.0)}, "gain_range"),
                                         ({"max_accuracy_m": float("nan")}, "max_accuracy_m")])
    def test_settings_errors_name_the_parameter(self, kw, name):
        with pytest.raises(PdrkitError, match=name):
            GpsCalibrationSettings(**kw)

    def test_lengths_must_match_steps(self):
        with pytest.raises(PdrkitError, match="model_lengths_m"):
            fit_gps_gain(np.arange(5.0), np.ones(4), None)


@pytest.mark.corpus
class TestCorpus:
    def test_sannatikk_walk_calibrated(self):
        """Linear acceleration only, no heading: 544 steps, 399-441 m against its GPS (issue 17)."""
        res = pdrkit.run(pdrkit.read(corpus_path("phyphox/sannatikk-walk")))
        s = res.summary()
        assert s["steps"] == 544
        assert s["distance_source"] == "gps-calibrated"
        assert 399 <= s["distance_m"] <= 441
        assert s["distance_by_method_m"]["weinberg"] == pytest.approx(355.8, abs=0.5)  # uncalibrated, as before

    @pytest.mark.parametrize("name", ["Trial01_repetition02", "Trial02_repetition01", "Trial04_repetition03",
                                      "Trial21_repetition03", "Trial52_repetition01"])
    def test_ipin_indoor_gps_not_calibrated(self, name):
        rel = f"getsensordata/ipin2023/IPIN2023_T3_Training{name}.txt"
        rec = pdrkit.read(corpus_path(rel))
        st = detect_steps(rec.accelerometer.t_s, rec.accelerometer.values)
        ch = choose_lengths(st.t_s, step_lengths(st), rec.gps, profile_calibrated=False)
        assert ch.source == "default"
        assert ch.note.startswith("distance: not GPS-calibrated: ") and len(ch.note) > 40


class TestDisplacement:
    """With the steps' headings the fit compares chords, which a corner cuts alike on both sides."""

    def test_displacement_fit_recovers_the_walker(self, walk, walk_steps):
        st, L = walk_steps
        heading = np.interp(st.t_s, walk.t_s, np.unwrap(walk.heading_rad))
        disp = fit_gps_gain(st.t_s, L, _fixes(walk), step_heading_rad=heading)
        path = fit_gps_gain(st.t_s, L, _fixes(walk))
        assert disp.measure == "displacement" and path.measure == "path"
        assert disp.trusted, disp.reason
        assert disp.gain * L.sum() == pytest.approx(walk.distance_m, rel=SIM_TOL)
        # the chords are unbiased at the turns; the smoothed path is short there
        assert abs(disp.gain * L.sum() / walk.distance_m - 1) <= abs(path.gain * L.sum() / walk.distance_m - 1) + 0.005

    def test_a_rotated_heading_gives_the_same_gain(self, walk, walk_steps):
        st, L = walk_steps
        heading = np.interp(st.t_s, walk.t_s, np.unwrap(walk.heading_rad))
        a = fit_gps_gain(st.t_s, L, _fixes(walk), step_heading_rad=heading)
        b = fit_gps_gain(st.t_s, L, _fixes(walk), step_heading_rad=heading + 1.0)  # a relative heading's offset
        assert b.gain == pytest.approx(a.gain, rel=1e-9)

    def test_untrusted_displacements_fall_back_to_the_path(self, walk, walk_steps):
        st, L = walk_steps
        rng = np.random.default_rng(0)
        wild = rng.uniform(-np.pi, np.pi, st.t_s.size)  # a heading with no shape: chords scatter
        choice = choose_lengths(st.t_s, L, _fixes(walk), profile_calibrated=False, step_heading_rad=wild)
        assert choice.source == "gps-calibrated"
        assert choice.calibration.measure == "path"

    def test_headings_must_match_the_steps(self, walk, walk_steps):
        st, L = walk_steps
        with pytest.raises(PdrkitError, match="'step_heading_rad' must hold"):
            fit_gps_gain(st.t_s, L, _fixes(walk), step_heading_rad=np.zeros(3))


def test_window_medians_equal_numpy_median_bit_for_bit():
    from pdrkit.gps_calibration import window_medians

    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 600, 2000))
    x = rng.normal(0, 50, t.size)
    lo, hi = np.searchsorted(t, t - 5.0, side="left"), np.searchsorted(t, t + 5.0, side="right")
    want = np.array([np.median(x[a:b]) for a, b in zip(lo, hi)])
    np.testing.assert_array_equal(window_medians(x, lo, hi), want)


def test_steps_beyond_the_heading_span_are_said_and_the_gps_fit_uses_path_lengths(tmp_path):
    """The heading covers only the time both the gyroscope and the magnetometer have samples.  A
    magnetometer that stops half-way left the second half's steps with the last heading, without a
    note, and the GPS fit compared those stretches' chords (short: the turns were lost) with the
    GPS displacement, a gain 20 % low on a simulated square walk found by a conventions audit.  Now
    the run says so and the GPS fit compares path lengths there."""
    from pdrkit.pipeline import run

    walk = simulate_walk(duration_s=240.0, rate_hz=50.0, seed=3)
    whole = write_simulation(walk, tmp_path / "whole")
    df = pd.read_csv(whole)
    cut = tmp_path / "cut.csv"
    df.loc[df["t_s"] > 120.0, [c for c in df.columns if c.startswith("mag_")]] = np.nan
    df.to_csv(cut, index=False)
    a, b = run(pdrkit.read(whole)), run(pdrkit.read(cut))
    assert not any(n.startswith("heading: covers") for n in a.notes)
    assert a.gps_calibration is not None and a.gps_calibration.measure == "displacement"
    note = next(n for n in b.notes if n.startswith("heading: covers"))
    later = int(np.count_nonzero(b.steps.t_s > b.heading.t_s[-1] + 0.5))
    assert later > 50 and f"{later} after it of the {b.steps.count} steps" in note
    assert b.gps_calibration is not None and b.gps_calibration.measure == "path"


#: The track-path fit on a walk turning every 4 s with 2 m white fix noise: the noise lengthens the
#: smoothed GPS path and not the smoothed track, so the fit leans long (a review helper, this set-up
#: over seeds 1-12: -3.9 to +6.8 %; with the true steps, +4.4 % on average); the plain path it replaces
#: was 24-27 % short.
TRACK_PATH_TOL = 0.08


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_a_walk_that_keeps_turning_is_calibrated_on_a_path_smoothed_alike(seed):
    # A simulated walk turning every 4 s (found by a simulator sweep helper): its 20 s stretches' chords
    # are too short to trust, and the fallback compared the smoothed GPS path, which cuts every
    # corner, with the summed step lengths, which do not: 24-27 % short, trusted.  Now the fallback
    # smooths the dead-reckoned track exactly as the GPS path (the same fixes' times, weights and
    # vertices), so both cut each corner alike.
    walk = simulate_walk(duration_s=150.0, rate_hz=50.0, step_length_m=0.85, leg_s=4.0, seed=seed,
                         weinberg_k=StepLengthProfile().weinberg_k * WALKER_GAIN)
    st = detect_steps(walk.t_s, walk.acc_mps2)
    L = step_lengths(st)
    heading = np.interp(st.t_s, walk.t_s, np.unwrap(walk.heading_rad))
    choice = choose_lengths(st.t_s, L, _fixes(walk), profile_calibrated=False, step_heading_rad=heading)
    assert choice.source == "gps-calibrated" and choice.calibration.measure == "track-path"
    assert choice.lengths_m.sum() == pytest.approx(walk.distance_m, rel=TRACK_PATH_TOL)
    plain = fit_gps_gain(st.t_s, L, _fixes(walk))  # what the fallback was: the corners cut on one side only
    assert plain.measure == "path" and plain.gain * L.sum() < 0.85 * walk.distance_m
    assert "path, against the dead-reckoned track's smoothed alike" in choice.note


def test_measure_is_checked():
    with pytest.raises(PdrkitError, match="'measure' must be"):
        fit_gps_gain(np.arange(5.0), np.ones(5), None, measure="track-path")  # needs the headings
    with pytest.raises(PdrkitError, match="'measure' must be"):
        fit_gps_gain(np.arange(5.0), np.ones(5), None, step_heading_rad=np.zeros(5), measure="chord")
