"""Step length and distance: leave-one-out on the seed walks, exact recovery on synthetic walks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import corpus_path, truth

import pdrkit
from pdrkit.errors import PdrkitError
from pdrkit.simulate import simulate_walk
from pdrkit.step_length import (METHODS, StepLengthProfile, fit_profile, integrated_distance, load_profile,
                                peak_to_trough,
                                step_lengths)
from pdrkit.steps import detect_steps

SEED_WALKS = ["seed/capstonewalk_12steps_8.2m.mat", "seed/capstonewalk2_22steps.mat", "seed/uni47steps_run2.mat"]


@pytest.fixture(scope="module")
def seed_walks():
    out = []
    for rel in SEED_WALKS:
        acc = pdrkit.read(corpus_path(rel)).accelerometer
        out.append((detect_steps(acc.t_s, acc.values), truth(rel)["distance_m"]))
    return out


@pytest.mark.parametrize("held_out", range(3))
def test_leave_one_out_default_estimator_within_5_percent(seed_walks, held_out):
    # The bound: calibrate on two seed walks, run the third, distance error <= 5 %.
    train = [w for i, w in enumerate(seed_walks) if i != held_out]
    profile = fit_profile(train)
    steps, d_true = seed_walks[held_out]
    d = step_lengths(steps, profile).sum()
    assert abs(d - d_true) / d_true <= 0.05


def test_integrated_distance_drifts_far_more_than_steps(seed_walks):
    # Double integration of a 37 m walk lands far off; it exists to show that.
    acc = pdrkit.read(corpus_path(SEED_WALKS[2])).accelerometer
    _, cum = integrated_distance(acc.t_s, acc.values)
    assert abs(cum[-1] - 37.48) / 37.48 > 0.5


def test_fixed_fit_is_least_squares():
    w = simulate_walk(duration_s=40, seed=1)
    st = detect_steps(w.t_s, w.acc_mps2)
    p = fit_profile([(st, 10.0 * st.count * 0.1)])
    assert p.fixed_length_m == pytest.approx(1.0)


def test_weinberg_recovers_simulated_gain():
    # The simulator's steps follow Weinberg's law (the default K); a fit on one walk predicts another
    # walk of a different step length within 4 % (band-pass attenuation and jitter).
    a = simulate_walk(duration_s=60, seed=2, step_length_m=0.65)
    b = simulate_walk(duration_s=60, seed=3, step_length_m=0.80)
    sa, sb = detect_steps(a.t_s, a.acc_mps2), detect_steps(b.t_s, b.acc_mps2)
    p = fit_profile([(sa, a.distance_m)])
    est = step_lengths(sb, p, method="weinberg").sum()
    assert abs(est - b.distance_m) / b.distance_m < 0.04
    fixed = step_lengths(sb, p, method="fixed").sum()
    assert abs(fixed - b.distance_m) > abs(est - b.distance_m)


def test_seed_adaptive_formula_with_walk_means():
    # With no references the seed's formula gives the mean step (alpha+beta)/2*mean+shoe on average.
    w = simulate_walk(duration_s=40, seed=4)
    st = detect_steps(w.t_s, w.acc_mps2)
    p = StepLengthProfile()
    L = step_lengths(st, p, method="adaptive")
    assert L.mean() == pytest.approx((p.alpha + p.beta) / 2 * p.mean_step_m + p.shoe_m, rel=1e-9)


def test_profile_round_trip(tmp_path):
    p = dataclasses.replace(StepLengthProfile(), weinberg_k=0.5, fitted_on=("a.mat",))
    p.save(tmp_path / "p.json")
    assert load_profile(tmp_path / "p.json") == p


def test_profile_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{\"schema\": \"nope\"}")
    with pytest.raises(PdrkitError, match="not a pdrkit profile"):
        load_profile(bad)
    with pytest.raises(PdrkitError, match="method"):
        step_lengths(detect_steps(*_walk()), method="magic")
    with pytest.raises(PdrkitError, match="walks"):
        fit_profile([])


def _walk():
    w = simulate_walk(duration_s=30, seed=0)
    return w.t_s, w.acc_mps2


def test_every_method_gives_positive_lengths():
    st = detect_steps(*_walk())
    for m in METHODS:
        assert np.all(step_lengths(st, method=m) > 0)


def _sinusoid_steps(rate_hz, f_hz=1.9, amp_pp=6.0, duration_s=40.0, phase=0.3):
    """A StepDetection on a pure band-passed cycle ``amp_pp/2 cos(2 pi f t + phase)`` sampled at
    ``rate_hz``, with each step's toe at the grid maximum and heel at the grid minimum before it."""
    from pdrkit.steps import StepDetection

    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    x = 0.5 * amp_pp * np.cos(2 * np.pi * f_hz * t + phase)
    cyc = np.floor((2 * np.pi * f_hz * t + phase) / (2 * np.pi) + 0.5).astype(int)  # cycle of each sample
    toe, heel = [], []
    for c in range(cyc[0] + 2, cyc[-1] - 1):  # whole cycles away from the ends
        i = np.flatnonzero(cyc == c)
        toe.append(i[np.argmax(x[i])])
        j = np.flatnonzero((t > t[toe[-1]] - 1 / f_hz) & (t < t[toe[-1]]))
        heel.append(j[np.argmin(x[j])])
    toe, heel = np.array(toe), np.array(heel)
    dur = np.full(toe.size, 1 / f_hz)
    return StepDetection(t[toe], t[toe], t[heel], dur, x[toe], x[toe] - x[heel], f_hz, t, x, x, toe, heel, rate_hz)


@pytest.mark.parametrize("rate_hz", [10.3, 20.0, 50.0])
def test_peak_to_trough_is_refined_between_samples(rate_hz):
    # Exact truth: the cycle's peak-to-trough is 6 m/s^2 whatever the rate.  On the grid the
    # extremes fall up to half a sample off: at 10.3 Hz (5.4 samples a cycle) that loses several
    # percent; the band-limited interpolation recovers it to 0.5 % (the polyphase filter's ripple).
    st = _sinusoid_steps(rate_hz)
    refined = peak_to_trough(st)
    assert np.all(refined >= st.amplitude_mps2)  # never below the grid's own extremes
    assert np.max(np.abs(refined - 6.0)) / 6.0 < 0.005
    if rate_hz < 15:
        assert np.mean(6.0 - st.amplitude_mps2) / 6.0 > 0.03


def test_weinberg_step_length_does_not_depend_on_the_sampling_rate():
    # The same simulated walk (same steps and lengths; only the sampling differs) at 100 Hz and 10 Hz:
    # the median Weinberg step length agrees within 0.8 % (measured 0.1-0.6 % over six seeds; on the
    # grid amplitude alone the 10 Hz walk came out 1.3-2.2 % short).  Median step, not distance,
    # because the two pedometer runs may differ by a step.
    p = StepLengthProfile()
    for seed in range(3):
        hi = simulate_walk(duration_s=60, seed=seed, rate_hz=100)
        lo = simulate_walk(duration_s=60, seed=seed, rate_hz=10)
        assert np.array_equal(lo.step_length_m, hi.step_length_m)
        l_hi = np.median(step_lengths(detect_steps(hi.t_s, hi.acc_mps2), p, method="weinberg"))
        l_lo = np.median(step_lengths(detect_steps(lo.t_s, lo.acc_mps2), p, method="weinberg"))
        assert abs(l_lo / l_hi - 1) < 0.008


def test_defaults_are_a_cross_source_fit_not_the_seed_walkers():
    # The default Weinberg gain is fitted on 22 walks of 6 sources (see StepLengthProfile), below the
    # seed walker's own 0.445: the seed walks come out short with the defaults (they are one walker
    # among many), and a fit on them alone recovers their gain.
    st = [(detect_steps(*_acc(rel)), truth(rel)["distance_m"]) for rel in SEED_WALKS]
    own = fit_profile(st)
    assert 0.43 < own.weinberg_k < 0.46
    assert StepLengthProfile().weinberg_k < own.weinberg_k


def _acc(rel):
    acc = pdrkit.read(corpus_path(rel)).accelerometer
    return acc.t_s, acc.values


def test_integrated_distance_equals_scipy_double_cumulative_trapezoid():
    # pdrkit integrates with numpy (scipy.integrate costs 0.5 s to import); the reference is scipy's
    # cumulative_trapezoid on uneven time stamps, equal to rounding.
    from scipy.integrate import cumulative_trapezoid

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.015, 2000))
    a = rng.normal(0, 1, (2000, 3)) + [0, 0, 9.81]
    lin = a - np.median(a, axis=0)
    x = cumulative_trapezoid(cumulative_trapezoid(lin, t, axis=0, initial=0), t, axis=0, initial=0)
    expected = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))])
    _, got = integrated_distance(t, a)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
