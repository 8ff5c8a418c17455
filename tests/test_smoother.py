"""The [heading, yaw bias] Kalman filter and RTS smoother (pdrkit.heading.smoother) on walks with exact truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdrkit.errors import PdrkitError
from pdrkit.heading.smoother import HeadingBiasFilter, SmootherSettings, bin_measurements, smooth_heading

DEG = math.radians(1.0)


def _walk(duration_s=120.0, rate_hz=5.0, seed=0):
    """Times and a true heading with four right turns (rad, unwrapped)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    h = 0.3 + (math.pi / 2) * np.clip((t % 30.0 - 14.0) / 2.0, 0.0, 1.0) + (math.pi / 2) * np.floor(t / 30.0)
    return t, h


def _gyro_delta(t, h, bias_radps, noise_rad=0.0, seed=0):
    rng = np.random.default_rng(seed)
    d = np.concatenate([[0.0], np.diff(h) + bias_radps * np.diff(t)])
    d[1:] += noise_rad * rng.standard_normal(t.size - 1)
    return d


class TestSmoothHeading:
    def test_recovers_a_constant_bias(self):
        t, h = _walk()
        bias = math.radians(0.5)  # 0.5 deg/s, the default bias prior
        rng = np.random.default_rng(1)
        z = h + 3 * DEG * rng.standard_normal(t.size)
        out = smooth_heading(t, _gyro_delta(t, h, bias), [(z, np.full(t.size, (3 * DEG) ** 2))],
                             settings=SmootherSettings(bias_walk_rad2ps3=0.0))
        # 600 compass headings of 3 deg over 120 s fix the bias to about 3 deg / sqrt(600) / 35 s ~ 0.004 deg/s;
        # 0.02 deg/s (4 % of the bias) is five times that.
        assert out.smoothed_bias_radps == pytest.approx(bias, abs=0.02 * DEG)
        assert np.max(np.abs(out.smoothed_heading_rad - h)) < 1.5 * DEG

    def test_a_later_compass_stretch_corrects_the_heading_before_it(self):
        t, h = _walk()
        z = np.where(t >= 60.0, h, np.nan)  # no compass for the first minute
        var = np.full(t.size, (2 * DEG) ** 2)
        out = smooth_heading(t, _gyro_delta(t, h, 0.0), [(z, var)])
        first = t < 60.0
        # The causal filter starts from the first measurement back-propagated by the gyro: exact here,
        # so test the bias case, where it cannot know the heading before the compass arrives.
        out_b = smooth_heading(t, _gyro_delta(t, h, math.radians(0.3)), [(z, var)],
                               settings=SmootherSettings(bias_walk_rad2ps3=0.0))
        assert np.max(np.abs(out.smoothed_heading_rad[first] - h[first])) < 0.5 * DEG
        err_f = np.abs(out_b.filtered_heading_rad[first] - h[first])
        err_s = np.abs(out_b.smoothed_heading_rad[first] - h[first])
        assert err_s.max() < 2 * DEG  # the smoother knows the bias from the second minute
        assert err_f.max() > 5 * DEG  # the filter, seeing only the gyro, does not (0.3 deg/s x 60 s = 18 deg)

    def test_wraps_across_plus_minus_pi(self):
        t = np.arange(0.0, 60.0, 0.2)
        h = math.pi - 0.2 + 0.05 * t  # crosses +pi once and keeps going: 3 rad in total
        z = np.remainder(h + math.pi, 2 * math.pi) - math.pi  # the compass reports (-pi, pi]
        out = smooth_heading(t, _gyro_delta(t, h, 0.0), [(z, np.full(t.size, (5 * DEG) ** 2))])
        assert np.max(np.abs(out.smoothed_heading_rad - h)) < 1e-6
        assert np.max(np.abs(np.diff(out.smoothed_heading_rad))) < 0.05  # continuous: no 2 pi jumps

    def test_a_still_phone_keeps_its_heading(self):
        t = np.arange(0.0, 600.0, 0.2)
        rng = np.random.default_rng(3)
        h_true = 1.0
        z = h_true + 5 * DEG * rng.standard_normal(t.size)
        d = np.concatenate([[0.0], 0.01 * DEG * rng.standard_normal(t.size - 1)])  # gyro white noise only
        out = smooth_heading(t, d, [(z, np.full(t.size, (5 * DEG) ** 2))], still=np.ones(t.size, bool))
        # 3000 compass samples of 5 deg average to 0.09 deg; with the bias held, nothing else moves it
        err = np.degrees(out.smoothed_heading_rad - h_true)
        assert np.max(np.abs(err)) < 0.5
        # no drift: measured 0.02 deg/min, 30 times less than a free 0.01 deg/s bias would allow
        assert abs(np.polyfit(t / 60.0, err, 1)[0]) < 0.05

    def test_still_periods_hold_the_bias_so_the_heading_ignores_compass_wander(self):
        t = np.arange(0.0, 120.0, 0.2)
        z = 1.0 + math.radians(3.0) * np.sin(2 * math.pi * t / 120.0)  # a compass wandering slowly by 3 deg
        var = np.full(t.size, (3 * DEG) ** 2)
        free = smooth_heading(t, np.zeros(t.size), [(z, var)])
        held = smooth_heading(t, np.zeros(t.size), [(z, var)], still=np.ones(t.size, bool))
        assert np.ptp(free.smoothed_heading_rad) > 1.0 * DEG  # without the still update the bias follows the wander
        # with it, the phone keeps its heading: the bias is held to 0.01 deg/s, so at most ~0.3 deg in 120 s
        assert np.ptp(held.smoothed_heading_rad) < 0.3 * DEG

    def test_on_a_table_without_measurements_the_heading_does_not_move(self):
        t = np.arange(0.0, 300.0, 0.2)
        out = smooth_heading(t, np.zeros(t.size), [], initial_heading_rad=0.7)
        assert np.all(out.smoothed_heading_rad == 0.7)
        assert np.all(out.filtered_heading_rad == 0.7)

    def test_two_streams_weigh_by_their_variances(self):
        t = np.arange(0.0, 10.0, 0.2)
        a = np.full(t.size, 0.0)
        b = np.full(t.size, 0.1)
        out = smooth_heading(t, np.zeros(t.size), [(a, np.full(t.size, 1.0)), (b, np.full(t.size, 1.0 / 3.0))],
                             settings=SmootherSettings(heading_noise_rad2ps=0.0, bias_walk_rad2ps3=0.0,
                                                       initial_bias_var_rad2ps2=0.0))
        # a constant heading seen by two streams: the weighted mean (1 x 0 + 3 x 0.1) / 4
        assert out.smoothed_heading_rad == pytest.approx(np.full(t.size, 0.075), abs=1e-6)
        assert out.measurements_used == (t.size, t.size)

    def test_batch_filter_equals_the_streaming_filter(self):
        t, h = _walk(duration_s=60.0)
        rng = np.random.default_rng(7)
        z = np.where(rng.random(t.size) < 0.6, h + 4 * DEG * rng.standard_normal(t.size), np.nan)
        z2 = np.where(rng.random(t.size) < 0.3, h + 8 * DEG * rng.standard_normal(t.size), np.nan)
        v, v2 = np.full(t.size, (4 * DEG) ** 2), np.full(t.size, (8 * DEG) ** 2)
        d = _gyro_delta(t, h, 0.01, 0.2 * DEG, seed=2)
        s = SmootherSettings(initial_heading_var_rad2=0.1)
        still = (t > 20.0) & (t < 25.0)
        out = smooth_heading(t, d, [(z, v), (z2, v2)], settings=s, initial_heading_rad=0.2, still=still)
        f = HeadingBiasFilter(s, initial_heading_rad=0.2)
        got = []
        for k in range(t.size):
            if k:
                f.predict(t[k] - t[k - 1], d[k], still=bool(still[k]))
            if still[k]:
                f.still()
            f.update(z[k], v[k])
            f.update(z2[k], v2[k])
            got.append((f.heading_rad, f.bias_radps, f.covariance[0, 0]))
        got = np.array(got)
        np.testing.assert_array_equal(out.filtered_heading_rad, got[:, 0])
        np.testing.assert_array_equal(out.filtered_bias_radps, got[:, 1])
        np.testing.assert_array_equal(out.filtered_heading_var_rad2, got[:, 2])
        # the smoother's last sample is the filter's, and its variance is never above the filter's
        assert out.smoothed_heading_rad[-1] == out.filtered_heading_rad[-1]
        assert np.all(out.smoothed_heading_var_rad2 <= out.filtered_heading_var_rad2 + 1e-15)


class TestValidation:
    def test_shapes_are_checked(self):
        t = np.arange(5.0)
        with pytest.raises(PdrkitError, match="gyro_delta_rad"):
            smooth_heading(t, np.zeros(4), [])
        with pytest.raises(PdrkitError, match=r"measurements\[0\]"):
            smooth_heading(t, np.zeros(5), [(np.zeros(4), np.ones(4))])
        with pytest.raises(PdrkitError, match="t_s"):
            smooth_heading(t[::-1], np.zeros(5), [])
        with pytest.raises(PdrkitError, match="variances must be positive"):
            smooth_heading(t, np.zeros(5), [(np.zeros(5), np.zeros(5))])

    def test_settings_are_checked(self):
        with pytest.raises(PdrkitError, match="heading_noise_rad2ps"):
            SmootherSettings(heading_noise_rad2ps=-1.0)
        with pytest.raises(PdrkitError, match="initial_heading_var_rad2"):
            SmootherSettings(initial_heading_var_rad2=0.0)


class TestBinMeasurements:
    def test_weighted_circular_mean_per_node_with_correlation(self):
        t = np.arange(0.0, 1.0, 0.1)  # 10 samples, dt 0.1 s
        ref = np.zeros(t.size)
        z = np.full(t.size, math.pi - 0.01)
        z[1::2] = -math.pi + 0.01  # straddles the branch cut: the mean is pi, not 0
        zn, vn = bin_measurements(t, z, np.full(t.size, 0.04), ref, np.array([0.45, 0.9]), correlation_s=0.5)
        # node 0: three samples at pi - 0.01, two at -pi + 0.01: mean pi - 0.002; node 1 the reverse
        assert np.remainder(zn, 2 * math.pi) == pytest.approx([math.pi - 0.002, math.pi + 0.002], abs=1e-6)
        # node 0 holds 5 samples (t <= 0.45), node 1 the other 5; variance 0.04 / 5 x (0.5 / 0.1)
        assert vn == pytest.approx([0.04, 0.04])

    def test_empty_nodes_are_missing(self):
        t = np.arange(0.0, 1.0, 0.1)
        z = np.where(t < 0.5, 0.2, np.nan)
        zn, vn = bin_measurements(t, z, np.ones(t.size), np.zeros(t.size), np.array([0.4, 0.9]))
        assert zn[0] == pytest.approx(0.2) and np.isnan(zn[1]) and np.isinf(vn[1])


def _rts_reference(xf, pf, xp, pp, dt):
    """The backward pass one node at a time from the per-node states (the smoother's first form)."""
    xs, ps = [None] * len(xf), [None] * len(xf)
    xs[-1], ps[-1] = xf[-1], pf[-1]
    for k in range(len(xf) - 2, -1, -1):
        a, c, d = pf[k]
        e = dt[k]
        m00, m01, m10, m11 = a - e * c, c, c - e * d, d
        pa, pc, pd = pp[k + 1]
        det = pa * pd - pc * pc
        if det <= 0.0:
            det = 1e-300
        ia, ic, id_ = pd / det, -pc / det, pa / det
        c00, c01 = m00 * ia + m01 * ic, m00 * ic + m01 * id_
        c10, c11 = m10 * ia + m11 * ic, m10 * ic + m11 * id_
        (sh, sb), (sa, sc, sd) = xs[k + 1], ps[k + 1]
        dh, db = sh - xp[k + 1][0], sb - xp[k + 1][1]
        xs[k] = (xf[k][0] + c00 * dh + c01 * db, xf[k][1] + c10 * dh + c11 * db)
        ea, ec, ed = sa - pa, sc - pc, sd - pd
        t00, t01 = c00 * ea + c01 * ec, c00 * ec + c01 * ed
        t10, t11 = c10 * ea + c11 * ec, c10 * ec + c11 * ed
        ps[k] = (a + t00 * c00 + t01 * c01, c + t00 * c10 + t01 * c11, d + t10 * c10 + t11 * c11)
    return np.array(xs), np.array(ps)


def test_smoother_equals_the_streaming_filter_and_a_node_by_node_backward_pass():
    """smooth_heading's forward loop and backward pass (flat buffers, operations written out) give
    the same bits as HeadingBiasFilter step by step and the RTS recursion node by node."""
    t, h = _walk(duration_s=120.0)
    rng = np.random.default_rng(11)
    z = np.where(rng.random(t.size) < 0.5, h + 5 * DEG * rng.standard_normal(t.size), np.nan)
    z[::97] = h[::97] + 3.5  # residuals beyond pi: the wrap
    v = np.full(t.size, (5 * DEG) ** 2)
    d = _gyro_delta(t, h, 0.02, 0.3 * DEG, seed=5)
    still = (t > 30.0) & (t < 41.0)
    s = SmootherSettings()
    out = smooth_heading(t, d, [(z, v)], settings=s, still=still)
    f = HeadingBiasFilter(s)
    f._x[0] = float(z[np.isfinite(z)][0]) - float(np.sum(d[1:int(np.argmax(np.isfinite(z))) + 1]))
    xf, pf, xp, pp = [], [], [], []
    for k in range(t.size):
        if k:
            f.predict(t[k] - t[k - 1], d[k], still=bool(still[k]))
        xp.append(tuple(f._x)), pp.append(tuple(f._p))
        if still[k]:
            f.still()
        f.update(z[k], v[k])
        xf.append(tuple(f._x)), pf.append(tuple(f._p))
    np.testing.assert_array_equal(out.filtered_heading_rad, np.array(xf)[:, 0])
    xs, ps = _rts_reference(xf, pf, xp, pp, np.diff(t).tolist())
    np.testing.assert_array_equal(out.smoothed_heading_rad, xs[:, 0])
    np.testing.assert_array_equal(out.smoothed_bias_radps, xs[:, 1])
    np.testing.assert_array_equal(out.smoothed_heading_var_rad2, ps[:, 0])


@pytest.mark.parametrize("per_list", [1, 7])
def test_smoother_lists_by_chunks_give_the_same_bits(per_list, monkeypatch):
    """The forward and backward passes hold their inputs as Python lists a chunk of nodes at a time:
    any chunk length gives the bits of one chunk."""
    from pdrkit.heading import smoother
    t, h = _walk(duration_s=60.0)
    rng = np.random.default_rng(3)
    z = np.where(rng.random(t.size) < 0.6, h + 4 * DEG * rng.standard_normal(t.size), np.nan)
    d = _gyro_delta(t, h, 0.01, 0.2 * DEG, seed=4)
    still = (t > 20.0) & (t < 25.0)
    args = (t, d, [(z, np.full(t.size, (4 * DEG) ** 2))])
    monkeypatch.setattr(smoother, "_NODES_PER_LIST", 10 ** 9)
    whole = smooth_heading(*args, still=still)
    monkeypatch.setattr(smoother, "_NODES_PER_LIST", per_list)
    got = smooth_heading(*args, still=still)
    for name in ("filtered_heading_rad", "filtered_bias_radps", "smoothed_heading_rad", "smoothed_bias_radps",
                 "smoothed_heading_var_rad2"):
        np.testing.assert_array_equal(getattr(got, name), getattr(whole, name))
