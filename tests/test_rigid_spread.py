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
        # the rigid shape's linear term absorbs: the spread is the noise, within 10 % (24,000 samples
        # pin a MAD-based spread to about 1 %).
        t, h = _loop()
        rng = np.random.default_rng(3)
        z = h + 2 * DEG * rng.standard_normal(t.size)
        (a, b, sd), = _rigid_spreads(t, z, h + 0.3 * DEG * t, np.ones(t.size, bool), 300.0)  # 240 s: one window
        assert (a, b) == (0, t.size)
        assert math.degrees(sd) == pytest.approx(2.0, rel=0.1)

    def test_gross_outliers_barely_move_it(self):
        # 10 % of the samples 90 deg off: a robust spread (1.4826 MAD) grows by the outliers' share of the
        # median, about 15 % here, not to the tens of degrees an RMS would give.
        t, h = _loop()
        rng = np.random.default_rng(4)
        z = h + 3 * DEG * rng.standard_normal(t.size)
        z[rng.random(t.size) < 0.1] += math.pi / 2
        (_, _, sd), = _rigid_spreads(t, z, h, np.ones(t.size, bool), 300.0)
        assert 3.0 <= math.degrees(sd) <= 3.6

    def test_windows_measure_their_own_spread_and_sparse_windows_none(self):
        t, h = _loop(duration_s=600.0)
        rng = np.random.default_rng(5)
        z = h + np.where(t < 300.0, 1.0, 6.0) * DEG * rng.standard_normal(t.size)
        valid = np.ones(t.size, bool)
        (a0, b0, sd0), (a1, b1, sd1) = _rigid_spreads(t, z, h, valid, 300.0)
        assert (a0, b0, b1) == (0, a1, t.size) and t[a1] == pytest.approx(300.0, abs=0.05)
        assert math.degrees(sd0) == pytest.approx(1.0, rel=0.1)
        assert math.degrees(sd1) == pytest.approx(6.0, rel=0.1)
        valid[t >= 300.0] = False
        valid[np.flatnonzero(t >= 300.0)[:10]] = True  # 10 accepted samples: too few to measure a spread
        (_, _, sd0), (_, _, sd1) = _rigid_spreads(t, z, h, valid, 300.0)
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
