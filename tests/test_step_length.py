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
    # The simulator's steps follow Weinberg's law with K = 0.45; a fit on one walk predicts another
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
