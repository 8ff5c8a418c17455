"""The compass variance floored at its spread about the gyroscope's rigid shape (pdrkit.heading.rts,
``HeadingSmootherSettings.rigid_spread_window_s``), on walks with exact truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdrkit.errors import PdrkitError
from pdrkit.heading.rts import HeadingSmootherSettings, _rigid_spreads, smoothed_heading

DEG = math.radians(1.0)
OFF = math.inf
DT = 0.02  # the spacing of _loop's grid, s


def _loop(duration_s=240.0, rate_hz=50.0):
    """Times and a true heading: straight 38 s legs joined by 2 s right turns (rad, unwrapped)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    h = 0.4 + (math.pi / 2) * np.floor(t / 40.0) + (math.pi / 2) * np.clip((t % 40.0 - 38.0) / 2.0, 0.0, 1.0)
    return t, h


def _smooth(t, g, z, var, window_s):
    # the field test needs a field; these walks give the compass heading only
    s = HeadingSmootherSettings(rigid_spread_window_s=window_s, field_gate_rad=math.inf)
    return smoothed_heading(t, g, z, np.ones(t.size, bool), var, settings=s)


class TestSpread:
    def test_white_compass_noise_about_a_drifting_gyroscope(self):
        # 2 deg of white compass noise; the gyroscope drifts linearly (a yaw bias of 0.3 deg/s), which
        # the rigid shape's linear term absorbs: the spread is the noise, within 10 % (the 2,400
        # samples measured, ten a second, pin a MAD-based spread to about 2 %: 2.00 +- 0.04 deg over
        # 60 seeds).
        t, h = _loop()
        rng = np.random.default_rng(3)
        z = h + 2 * DEG * rng.standard_normal(t.size)
        (a, b, sd), = _rigid_spreads(t, z, h + 0.3 * DEG * t, np.ones(t.size, bool), 300.0, DT)  # 240 s: one window
        assert (a, b) == (0, t.size)
        assert math.degrees(sd) == pytest.approx(2.0, rel=0.1)

    def test_gross_outliers_barely_move_it(self):
        # 10 % of the samples 90 deg off: a robust spread (1.4826 MAD) grows by the outliers' share of the
        # median, by about 13 % (the MAD of the clean 90 % must cover 0.5 / 0.9 of them: 0.765 against
        # 0.674 sigma), to about 3.4 deg, not to the tens of degrees an RMS would give.  Measured
        # 3.44 +- 0.08 deg over 60 seeds; the bounds are 3.4 +- 0.35 deg.
        t, h = _loop()
        rng = np.random.default_rng(4)
        z = h + 3 * DEG * rng.standard_normal(t.size)
        z[rng.random(t.size) < 0.1] += math.pi / 2
        (_, _, sd), = _rigid_spreads(t, z, h, np.ones(t.size, bool), 300.0, DT)
        assert 3.05 <= math.degrees(sd) <= 3.75

    def test_an_offset_near_180_deg_and_a_drift_of_turns_are_not_spread(self):
        # The compass 179 deg off the gyroscope (the residual straddles +-pi), and a gyroscope drifting
        # 2 deg/s (480 deg in the window, more than a turn): both are the rigid shape's constant and
        # line, so the spread is the 2 deg noise (unwrapped in time; wrapped, it would be ~100 deg).
        t, h = _loop()
        rng = np.random.default_rng(6)
        z = h + 2 * DEG * rng.standard_normal(t.size)
        ones = np.ones(t.size, bool)
        (_, _, sd_offset), = _rigid_spreads(t, z + math.radians(179.0), h, ones, 300.0, DT)
        (_, _, sd_drift), = _rigid_spreads(t, z, h + 2.0 * DEG * t, ones, 300.0, DT)
        assert math.degrees(sd_offset) == pytest.approx(2.0, rel=0.1)
        assert math.degrees(sd_drift) == pytest.approx(2.0, rel=0.1)

    def test_fewest_samples_are_counted_after_thinning(self):
        # Ten measured samples a second: 49 of them (4.9 s of accepted 50 Hz samples) are too few, 50 are not.
        t, h = _loop()
        z = h + 2 * DEG * np.random.default_rng(7).standard_normal(t.size)
        for n, measured in ((245, False), (250, True)):
            valid = np.zeros(t.size, bool)
            valid[1000:1000 + n] = True
            (_, _, sd), = _rigid_spreads(t, z, h, valid, 300.0, DT)
            assert math.isfinite(sd) == measured

    def test_non_finite_samples_are_left_out(self):
        t, h = _loop()
        z = h + 2 * DEG * np.random.default_rng(8).standard_normal(t.size)
        z[::70] = np.nan
        (_, _, sd), = _rigid_spreads(t, z, h, np.ones(t.size, bool), 300.0, DT)
        assert math.degrees(sd) == pytest.approx(2.0, rel=0.1)

    def test_windows_measure_their_own_spread_and_sparse_windows_none(self):
        t, h = _loop(duration_s=600.0)
        rng = np.random.default_rng(5)
        z = h + np.where(t < 300.0, 1.0, 6.0) * DEG * rng.standard_normal(t.size)
        valid = np.ones(t.size, bool)
        (a0, b0, sd0), (a1, b1, sd1) = _rigid_spreads(t, z, h, valid, 300.0, DT)
        assert (a0, b0, b1) == (0, a1, t.size) and t[a1] == pytest.approx(300.0, abs=0.05)
        assert math.degrees(sd0) == pytest.approx(1.0, rel=0.1)
        assert math.degrees(sd1) == pytest.approx(6.0, rel=0.1)
        valid[t >= 300.0] = False
        valid[np.flatnonzero(t >= 300.0)[:10]] = True  # 10 accepted samples: too few to measure a spread
        (_, _, sd0), (_, _, sd1) = _rigid_spreads(t, z, h, valid, 300.0, DT)
        assert math.degrees(sd0) == pytest.approx(1.0, rel=0.1) and math.isnan(sd1)


class TestSmoother:
    def test_a_slowly_wandering_compass_no_longer_bends_the_track(self):
        # The compass wanders +-15 deg with an 80 s period (a disturbance slow enough for the estimator's
        # offset spline to follow, so the variance it hands over is the 2 deg white noise only); the
        # gyroscope is exact.  Floored at the spread about the gyroscope's rigid shape (about 14 deg),
        # the compass weighs less and the smoothed heading keeps the gyroscope's shape: RMS error
        # measured 9.3 deg without the floor and 4.0 deg with it.
        t, h = _loop()
        rng = np.random.default_rng(0)
        z = h + 15 * DEG * np.sin(2 * math.pi * t / 80.0) + 2 * DEG * rng.standard_normal(t.size)
        rms = {}
        for w in (OFF, 300.0):
            out = _smooth(t, h, z, (2 * DEG) ** 2, w)
            rms[w] = math.degrees(float(np.sqrt(np.mean((out.smoothed_rad - h) ** 2))))
        assert rms[OFF] > 8.0
        assert rms[300.0] < 0.5 * rms[OFF]
        assert any("rigid shape" in n for n in _smooth(t, h, z, (2 * DEG) ** 2, 300.0).notes)

    def test_each_window_weighs_its_own_disturbance(self):
        # 600 s: the first 300 s window clean, the second wandering +-15 deg.  Only the second window's
        # variance is raised, so only there does the heading improve (8.5 -> 2.8 deg RMS measured); in
        # the first it moves by hundredths of a degree (0.11 -> 0.07), what the smoother carries across.
        t, h = _loop(duration_s=600.0)
        rng = np.random.default_rng(2)
        z = h + 2 * DEG * rng.standard_normal(t.size)
        second = t >= 300.0
        z[second] += 15 * DEG * np.sin(2 * math.pi * t[second] / 80.0)
        off, on = _smooth(t, h, z, (2.5 * DEG) ** 2, OFF), _smooth(t, h, z, (2.5 * DEG) ** 2, 300.0)

        def rms(out, m):
            return math.degrees(float(np.sqrt(np.mean((out.smoothed_rad[m] - h[m]) ** 2))))

        late = t >= 320.0  # (the smoother carries a little of the second window's correction back across the edge)
        assert rms(on, late) < 0.6 * rms(off, late)
        early = t < 280.0
        assert rms(on, early) == pytest.approx(rms(off, early), abs=0.05)

    def test_a_clean_compass_is_left_as_it_was(self):
        # white 2 deg noise handed over with its own variance: the floor does not raise it, the
        # heading is the same bits and no note is written
        t, h = _loop()
        rng = np.random.default_rng(1)
        z = h + 2 * DEG * rng.standard_normal(t.size)
        a, b = _smooth(t, h, z, (2.5 * DEG) ** 2, OFF), _smooth(t, h, z, (2.5 * DEG) ** 2, 300.0)
        assert np.array_equal(a.smoothed_rad, b.smoothed_rad)
        assert not any("rigid shape" in n for n in b.notes)

    def test_the_default_floors_per_300_s(self):
        # chosen by leave-one-route-out on the IPIN 2023 dev loops (docs/accuracy.md, heading-cv block)
        assert HeadingSmootherSettings().rigid_spread_window_s == 300.0


@pytest.mark.parametrize("bad", [0.0, -5.0, float("nan"), "300"])
def test_the_window_is_checked(bad):
    with pytest.raises(PdrkitError, match="rigid_spread_window_s"):
        HeadingSmootherSettings(rigid_spread_window_s=bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_the_compass_variance_is_checked(bad):
    # a variance of 0 used to drop the compass silently; the floor would have revived it in some windows
    t, h = _loop(duration_s=30.0)
    with pytest.raises(PdrkitError, match="compass_var_rad2"):
        _smooth(t, h, h, bad, 300.0)
