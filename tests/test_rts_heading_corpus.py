"""The whole-recording smoother (issue 12) on real recordings with known truth."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import corpus_path, truth
from pdrkit import read
from pdrkit.evaluation import WORSE_THAN_GYRO_M, truth_waypoints
from pdrkit.heading import HeadingSettings, estimate_heading
from pdrkit.heading_cv import candidate_settings, route_of, score_loop
from pdrkit.pipeline import run

FILTER = replace(HeadingSettings(), smoother=None)  # the causal filter
SMOOTHER = HeadingSettings()  # the default: the smoother


def test_the_default_is_the_cross_validated_choice():
    # every route held out chose this candidate of the grid (docs/accuracy.md, heading-cv block)
    assert SMOOTHER.smoother == candidate_settings()["rts t1 c5 gate5 rigid300"].smoother


class TestStillPhone:
    def test_a_still_phone_keeps_its_heading(self):
        # neva-y mag-cov.mat: 40 s of a phone lying still (the compass wanders by 13 deg peak to peak).
        rec = read(corpus_path("matlab-mobile/neva-y/mag-cov.mat"))
        smooth = estimate_heading(rec, settings=SMOOTHER)
        assert smooth.method == "rts smoother"
        # measured: 0.04 deg; the causal filter follows the compass by 1.6 deg
        assert np.ptp(np.degrees(smooth.fused_rad)) < 0.2
        assert np.ptp(np.degrees(estimate_heading(rec, settings=FILTER).fused_rad)) > 1.0


IPIN_LOOP = "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial04_repetition02.txt"


@pytest.fixture(scope="module")
def scored():
    rec = read(corpus_path(IPIN_LOOP))
    res = run(rec, heading_options={"settings": SMOOTHER})
    wp = truth_waypoints(truth(IPIN_LOOP))
    cands = {"filter": FILTER, "default": SMOOTHER}
    return {r.candidate: r for r in score_loop(IPIN_LOOP, rec, res, wp, cands)}, res


class TestIpinLoop:
    def test_the_default_is_not_worse_than_the_gyroscope(self, scored):
        # Route 04 is where the causal filter bent the track (here 2.45 m aligned against the gyroscope's
        # 1.90); the smoother: 1.78 m.  (On Trial04_repetition03 it is still 0.35 m worse than the
        # gyroscope: docs/accuracy.md.)
        rows, _ = scored
        assert rows["filter"].fused_aligned_p75_m > rows["filter"].gyroscope_aligned_p75_m + WORSE_THAN_GYRO_M
        d = rows["default"]
        assert d.fused_aligned_p75_m <= d.gyroscope_aligned_p75_m + WORSE_THAN_GYRO_M
        assert d.fused_aligned_p75_m < rows["filter"].fused_aligned_p75_m - 0.3
        assert d.fused_p75_m < rows["filter"].fused_p75_m

    def test_the_run_says_which_estimator_produced_the_heading(self, scored):
        _, res = scored
        s = res.heading.summary()
        assert s["heading_method"] == "rts smoother"
        assert any(n.startswith("RTS smoother over [heading, yaw bias]") for n in s["notes"])
        assert any(n.startswith("quasi-static field test") for n in s["notes"])


ROUTE_04 = [f"getsensordata/ipin2023/IPIN2023_T3_TrainingTrial04_repetition0{k}.txt" for k in (1, 2, 3, 4)]


@pytest.mark.parametrize("loop", ROUTE_04)
def test_the_rigid_shape_floor_straightens_route_04(loop):
    # On route 04 the compass passes the magnitude, dip, field and consistency checks while bending the
    # track (its spread about the offset spline is 5-8 deg, about the gyroscope's rigid shape 13-26 deg):
    # with the variance floored at the latter (the default), every repetition's aligned p75 is lower.
    # Measured: 2.37 -> 2.02, 1.95 -> 1.78, 2.28 -> 1.80, 2.41 -> 2.17 m.
    rec = read(corpus_path(loop))
    res = run(rec, heading_options={"settings": SMOOTHER})
    wp = truth_waypoints(truth(loop))
    no_floor = replace(SMOOTHER, smoother=replace(SMOOTHER.smoother, rigid_spread_window_s=math.inf))
    rows = {r.candidate: r for r in score_loop(loop, rec, res, wp, {"default": SMOOTHER, "no floor": no_floor})}
    assert rows["default"].fused_aligned_p75_m < rows["no floor"].fused_aligned_p75_m - 0.1
    assert any("rigid shape" in n for n in res.heading.summary()["notes"])


def test_route_is_the_trial_number():
    assert route_of("IPIN2023_T3_TrainingTrial04_repetition03.txt") == "04"
    with pytest.raises(Exception, match="Trial"):
        route_of("fieldwalk3.mat")


def test_the_grid_has_the_filter_and_names_every_candidate_once():
    c = candidate_settings()
    assert c["filter"].smoother is None
    assert len(c) == len(set(c)) and all(s.smoother is not None for k, s in c.items() if k != "filter")
    assert len(c) == 1 + 36 + 4 + 12 + 12 + 2
    bias_walks = {k: s.smoother.noise.bias_walk_rad2ps3 for k, s in c.items() if "bw" in k}
    assert sorted(bias_walks.values()) == [math.radians(d) ** 2 / 60.0 for d in (0.2, 1.0)]
    assert all(s.smoother.noise.bias_walk_rad2ps3 == math.radians(0.5) ** 2 / 60.0 for k, s in c.items()
               if k != "filter" and "bw" not in k)  # the default's, as before


def test_run_causal_flag_gives_the_filter(tmp_path):
    import json
    import subprocess
    import sys

    sim = tmp_path / "sim"
    subprocess.run([sys.executable, "-m", "pdrkit", "simulate", "--duration", "30", "--rate", "50", "--out", str(sim)],
                   check=True, capture_output=True)
    for flag, method in (([], "rts smoother"), (["--smoother"], "rts smoother"), (["--causal"], "kalman filter")):
        out = tmp_path / ("o" + "".join(flag))
        subprocess.run([sys.executable, "-m", "pdrkit", "run", str(sim / "walk.csv"), "--out", str(out), "--no-figures", *flag],
                       check=True, capture_output=True)
        assert json.loads((out / "summary.json").read_text())["heading_method"] == method
