"""Evaluation harness: a simulated corpus with exact truth, a damaged file, exact metric arithmetic,
UTM conversion against independent geodesy, the pendulum step height, and the seed tables in the docs."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import CORPUS, REPO, corpus_path

from pdrkit import evaluation, seedtables
from pdrkit.errors import PdrkitError
from pdrkit.geo import utm_to_geodetic
from pdrkit.io import read
from pdrkit.io.mocap import load_mocap, qualisys_mat_path
from pdrkit.pipeline import run
from pdrkit.simulate import simulate_walk, write_simulation


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """Two simulated walks (exact truth) and a damaged recording with a sidecar."""
    root = tmp_path_factory.mktemp("corpus")
    write_simulation(simulate_walk(duration_s=50, rate_hz=100, seed=11), root / "sim" / "a")
    write_simulation(simulate_walk(duration_s=45, rate_hz=50, seed=12, step_length_m=0.78), root / "sim" / "b")
    broken = root / "broken"
    broken.mkdir()
    (broken / "walk.csv").write_text("t_s,acc_x_mps2,acc_y_mps2\n0.0,1.0\n")
    shutil.copy(root / "sim" / "a" / "walk.csv.truth.json", broken / "walk.csv.truth.json")
    return root


@pytest.fixture(scope="module")
def evaluated(corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    evals = evaluation.evaluate_corpus(corpus, jobs=1, progress=False)
    csv, md = evaluation.write_results(evals, out)
    return evals, pd.read_csv(csv, dtype={"heading_reference": str}), md


def test_finds_every_sidecar(corpus):
    entries = evaluation.find_recordings(corpus)
    assert [e.rel for e in entries] == ["broken/walk.csv", "sim/a/walk.csv", "sim/b/walk.csv"]
    assert [e.source for e in entries] == ["broken", "sim", "sim"]


def test_results_columns_and_error_row(evaluated):
    _, df, md = evaluated
    assert list(df.columns[: len(evaluation.BASE_COLUMNS)]) == evaluation.BASE_COLUMNS
    assert set(evaluation.columns()) <= set(df.columns)
    assert len(df) == 3
    bad = df[df["path"] == "broken/walk.csv"].iloc[0]
    assert bad["status"] == "error"
    assert "broken/walk.csv" in bad["error"]
    assert (df[df["source"] == "sim"]["status"] == "ok").all()
    text = md.read_text()
    assert "## Failed recordings" in text and "broken/walk.csv" in text
    assert "| sim | hand | 2 |" in text


def test_step_and_distance_errors_are_exact(evaluated, corpus):
    evals, df, _ = evaluated
    for rel in ("sim/a/walk.csv", "sim/b/walk.csv"):
        row = df[df["path"] == rel].iloc[0]
        truth = json.loads((corpus / (rel + ".truth.json")).read_text())
        res = run(read(corpus / rel))  # independent run: the harness adds nothing to the pipeline
        assert row["steps_true"] == truth["steps"]
        assert row["steps_est"] == res.step_count
        assert row["steps_error"] == res.step_count - truth["steps"]
        assert row["steps_error_pct"] == pytest.approx(100 * (res.step_count - truth["steps"]) / truth["steps"], abs=1e-4)
        # A clean simulated walk: the pedometer finds every step but at most one.
        assert abs(row["steps_error"]) <= 1
        assert row["distance_true_m"] == pytest.approx(truth["distance_m"], abs=1e-4)
        assert row["distance_ref"] == "truth"
        for m, lengths in res.lengths_m.items():
            est = float(np.sum(lengths))
            assert row[f"dist_{m}_m"] == pytest.approx(est, abs=1e-4)
            assert row[f"dist_{m}_error_pct"] == pytest.approx(100 * (est - truth["distance_m"]) / truth["distance_m"],
                                                               abs=1e-3)
        # The simulator's steps follow Weinberg's law with the default gain: within 3 % (band-pass
        # attenuation and the odd missed step).
        assert abs(row["dist_weinberg_error_pct"]) < 3.0
    walks = [e.walk for e in evals if e.walk is not None]
    assert sorted(w.name for w in walks) == ["sim/a/walk.csv", "sim/b/walk.csv"]


def test_turn_and_position_columns_when_heading_available(evaluated):
    _, df, _ = evaluated
    row = df[df["path"] == "sim/a/walk.csv"].iloc[0]
    assert row["heading_reference"] == "true"
    assert row["wp_frame"] == "geodetic"
    assert row["turns_true"] == 2
    assert np.isfinite(row["aligned_p75_m"]) and np.isfinite(row["ate_m"])
    # ATE is the RMS over both coordinates: the Euclidean RMSE / sqrt(2) (same aligned pairs).
    assert row["ate_m"] == pytest.approx(row["aligned_rmse_m"] / math.sqrt(2), rel=1e-3)


def test_heading_against_the_phones_orientation(corpus):
    # The simulated phone azimuth errs by 4 sin(2 pi t / 97 s) degrees (referred to the same north as
    # the fused heading): the fused heading stays within that plus ~1 degree of its own error.
    rel = "sim/a/walk.csv"
    truth = json.loads((corpus / (rel + ".truth.json")).read_text())
    truth["reference"] = "orientation"
    row = evaluation.evaluate_recording(corpus / rel, truth).row
    assert row["heading_reference"] == "true"
    assert row["orient_median_abs_diff_deg"] < 5.0
    assert row["orient_p95_abs_diff_deg"] < 6.0
    assert row["orient_debiased_median_abs_diff_deg"] <= row["orient_median_abs_diff_deg"] + 1e-9


def test_parallel_run_gives_the_same_rows(corpus, evaluated):
    _, df, _ = evaluated
    par = evaluation.results_frame(evaluation.evaluate_corpus(corpus, jobs=2, progress=False))
    cols = ["path", "status", "steps_est", "dist_weinberg_m", "aligned_p75_m"]
    pd.testing.assert_frame_equal(par[cols].reset_index(drop=True), df[cols].reset_index(drop=True),
                                  check_dtype=False, atol=1e-3)


def test_cli_writes_the_files(corpus, tmp_path):
    from pdrkit.cli import main

    out = tmp_path / "ev"
    assert main(["evaluate", str(corpus), "--out", str(out), "--jobs", "1", "--no-progress"]) == 0
    for name in ("results.csv", "summary.md", "step_length_cv.csv", "step_length_cv.md"):
        assert (out / name).is_file()
    assert main(["evaluate", str(tmp_path / "nowhere"), "--out", str(out), "--no-progress"]) == 2


# --------------------------------------------------------------------------------------------------
# Position metrics on exact tracks


def _truth_track(walk):
    from pdrkit.path import Track

    return Track(np.concatenate([[0.0], walk.step_t_s]), walk.east_m, walk.north_m)


@pytest.fixture(scope="module")
def sim_walk_and_waypoints(tmp_path_factory):
    w = simulate_walk(duration_s=40, rate_hz=50, seed=5)
    d = tmp_path_factory.mktemp("wp")
    path = write_simulation(w, d)
    truth = json.loads(Path(str(path) + ".truth.json").read_text())
    return w, evaluation.truth_waypoints(truth)


def test_waypoint_metrics_zero_for_the_true_track(sim_walk_and_waypoints):
    w, wp = sim_walk_and_waypoints
    out, _ = evaluation.waypoint_metrics(_truth_track(w), wp, heading_reference="true")
    tol = 1e-3  # m: lat/lon written with 1e-9 degree resolution and a tangent-plane round trip
    for k in ("pos_mean_m", "pos_rmse_m", "pos_p75_m", "pos_max_m", "aligned_rmse_m", "ate_m", "final_error_m"):
        assert out[k] == pytest.approx(0.0, abs=tol), k


def test_waypoint_metrics_of_a_rotated_track(sim_walk_and_waypoints):
    from pdrkit.path import Track

    w, wp = sim_walk_and_waypoints
    tr = _truth_track(w)
    a = np.radians(10.0)  # rotate the whole track 10 degrees anticlockwise about its start
    e = np.cos(a) * tr.east_m - np.sin(a) * tr.north_m
    n = np.sin(a) * tr.east_m + np.cos(a) * tr.north_m
    out, _ = evaluation.waypoint_metrics(Track(tr.t_s, e, n), wp, heading_reference="true")
    r = np.hypot(wp.en_m[:, 0], wp.en_m[:, 1])  # distance of each waypoint from the start
    chord = 2 * r * np.sin(a / 2)  # exact as-is error of a rotation about the start
    assert out["pos_max_m"] == pytest.approx(chord.max(), abs=1e-3)
    assert out["pos_mean_m"] == pytest.approx(chord.mean(), abs=1e-3)
    assert out["final_error_m"] == pytest.approx(chord[-1], abs=1e-3)
    assert out["aligned_max_m"] == pytest.approx(0.0, abs=1e-3)
    assert out["alignment_rotation_deg"] == pytest.approx(10.0, abs=1e-3)  # clockwise back onto the truth
    assert out["drift_pct"] == pytest.approx(100 * chord[-1] / tr.path_length_m, rel=1e-4)


def test_map_frame_has_no_as_is_error(sim_walk_and_waypoints):
    import dataclasses

    w, wp = sim_walk_and_waypoints
    map_wp = dataclasses.replace(wp, frame="map")
    out, notes = evaluation.waypoint_metrics(_truth_track(w), map_wp, heading_reference="true")
    assert "pos_p75_m" not in out and "drift_pct" not in out
    assert out["aligned_p75_m"] == pytest.approx(0.0, abs=1e-3)
    assert any("not north-aligned" in n for n in notes)


def test_waypoints_segments_skip_floor_changes():
    truth = {"waypoints": [
        {"t_s": 0, "x_m": 0, "y_m": 0, "floor": 0}, {"t_s": 5, "x_m": 3, "y_m": 4, "floor": 0},
        {"t_s": 9, "x_m": 3, "y_m": 4, "floor": 1}, {"t_s": 12, "x_m": 3, "y_m": 10, "floor": 1}]}
    wp = evaluation.truth_waypoints(truth)
    assert wp.frame == "map" and not wp.north_aligned
    seg = evaluation._segments(wp)
    assert seg.tolist() == [[0, 1], [2, 3]]
    assert float(np.sum(np.hypot(*(wp.en_m[seg[:, 1]] - wp.en_m[seg[:, 0]]).T))) == pytest.approx(11.0)


# --------------------------------------------------------------------------------------------------
# UTM


def test_utm_central_meridian_latitude_matches_meridian_arc():
    from scipy.integrate import quad

    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    for lat_deg in (10.0, 53.5, 70.0):
        phi = np.radians(lat_deg)
        arc = quad(lambda p: a * (1 - e2) / (1 - e2 * np.sin(p) ** 2) ** 1.5, 0, phi, epsabs=1e-9)[0]
        lat, lon = utm_to_geodetic([500000.0], [0.9996 * arc], "32N")
        assert lat[0] == pytest.approx(lat_deg, abs=1e-8)  # ~1 mm
        assert lon[0] == pytest.approx(9.0, abs=1e-12)
    lat, _ = utm_to_geodetic([500000.0], [10_000_000.0], "33S")
    assert lat[0] == pytest.approx(0.0, abs=1e-9)


def test_utm_scale_and_convergence_off_the_meridian():
    from pdrkit import geo

    # 66.6 km east of the central meridian (the HCU Hamburg walk): grid distances are true distances
    # times the point scale k = k0 (1 + x^2 / (2 R^2)), and grid north lies clockwise of true north
    # by the convergence gamma = atan(tan(dlon) sin(lat)) (east of the central meridian, north).
    e0, n0 = 566578.7, 5932830.4
    lat, lon = utm_to_geodetic([e0, e0, e0 + 100.0], [n0, n0 + 100.0, n0], "32N")
    e, n, _ = geo.geodetic2local(lat, lon, None, lat[0], lon[0], 0.0)
    R = 6381000.0  # m, geometric mean radius at 53.5 deg
    k = 0.9996 * (1 + (e0 - 500000.0) ** 2 / (2 * R**2))
    assert np.hypot(e[1], n[1]) == pytest.approx(100.0 / k, abs=2e-4)
    gamma = np.degrees(np.arctan(np.tan(np.radians(lon[0] - 9.0)) * np.sin(np.radians(lat[0]))))
    assert gamma > 0.8
    assert np.degrees(np.arctan2(e[1], n[1])) == pytest.approx(gamma, abs=1e-3)  # compass bearing of grid north
    assert np.degrees(np.arctan2(n[2], e[2])) == pytest.approx(-gamma, abs=1e-3)  # grid east, anticlockwise from east


@pytest.mark.parametrize("zone", ["north", "55", 55, "61N", "32NN"])
def test_utm_zone_is_validated(zone):
    # "55" (no letter) was taken for the northern hemisphere: "55S"'s waypoints 10,000 km off
    with pytest.raises(PdrkitError, match=r"'zone' must be a zone number and a hemisphere or band letter"):
        utm_to_geodetic([320000.0], [5814000.0], zone)


# --------------------------------------------------------------------------------------------------
# Pendulum step height and cross-validation


def test_pendulum_height_of_a_sinusoid():
    from pdrkit.step_length import pendulum_heights
    from pdrkit.steps import StepDetection

    rate, f, amp = 100.0, 2.0, 1.5  # Hz, Hz, m/s^2
    t = np.arange(0, 10, 1 / rate)
    x = amp * np.sin(2 * np.pi * f * t)
    toe = np.arange(int(rate / f), t.size, int(rate / f))
    n = toe.size
    st = StepDetection(t[toe], t[toe], t[toe], np.full(n, 1 / f), x[toe], np.full(n, 2 * amp), f, t, x, x, toe, toe,
                       rate)
    # a = A sin(w t) -> z = -A/w^2 sin(w t): peak-to-peak 2 A / w^2; 1 % for the rectangle-rule
    # integration at 50 samples per cycle.
    assert np.allclose(pendulum_heights(st), 2 * amp / (2 * np.pi * f) ** 2, rtol=0.01)


def test_cross_validation_schemes(evaluated):
    from pdrkit.step_length import METHODS

    evals, _, _ = evaluated
    walks = [e.walk for e in evals if e.walk is not None]
    walks = [walks[0], evaluation.DistanceWalk("other", "elsewhere", "hand", walks[1].steps, walks[1].distance_m, "truth")]
    cv = pd.DataFrame(evaluation.cross_validate_step_length(walks))
    assert len(cv) == 2 * len(METHODS) * 3  # default, loso, loo for each walk and method
    loso = cv[(cv.scheme == "loso") & (cv.method == "weinberg")]
    # Both walks follow Weinberg's law with one gain: fitted on one, the other within 3 %.
    assert (loso["error_pct"].abs() < 3.0).all()
    assert "Step length: cross-validation" in evaluation.cv_markdown(cv.to_dict("records"))


# --------------------------------------------------------------------------------------------------
# The seed tables in docs/accuracy.md


def test_seed_rerun_reproduces_the_published_tables():
    corpus_path("seed/uni47steps_run2.mat")
    tables = seedtables.compute(CORPUS)
    for w in tables:
        alg1, alg2, alg3 = seedtables.PUBLISHED[w.rel]
        assert w.seed["alg1_m"] == pytest.approx(alg1, abs=0.005)
        assert w.seed["alg2_m"] == pytest.approx(alg2, abs=0.005)
        # The first walk's published 42.46 m is 0.06 % below the re-run (42.49 m).
        assert w.seed["alg3_m"] == pytest.approx(alg3, rel=1e-3)


def test_seed_tables_in_the_docs_are_current():
    corpus_path("seed/uni47steps_run2.mat")
    doc = (REPO / "docs" / "accuracy.md").read_text()
    claimed = seedtables.extract(doc)
    assert claimed is not None, "docs/accuracy.md lacks the generated seed-tables block"
    assert claimed.strip() == seedtables.render(seedtables.compute(CORPUS)).strip(), (
        "docs/accuracy.md is stale: run `pdrkit evaluate --seed-tables`")


# --------------------------------------------------------------------------------------------------
# Motion capture (Tyrex)


@pytest.mark.parametrize("rel, expected_lag_s", [
    # timeAlignment.txt: 0.98 s on the Android file clock, which starts 0.154 s before t_s = 0
    ("tyrex/android/Thibaud_Nexus5_NoDist_Texting", 0.98 + 0.154),
    ("tyrex/ios/Guillaume_iPhone5_NoDist_Texting", -2.42),
])
def test_mocap_clock_found_by_rotation_rate(rel, expected_lag_s):
    path = corpus_path(rel)
    rec = read(path)
    assert rec.format == "tyrex"
    ref = load_mocap(qualisys_mat_path(path), rec)
    assert ref.correlation > 0.95
    assert ref.lag_s == pytest.approx(expected_lag_s, abs=0.05)  # 50 ms: 20 ms search grid + clock jitter
    # A 2-minute walk around a motion-capture room of about 4.5 m x 5 m.
    assert np.ptp(ref.en_m[:, 0]) < 6 and np.ptp(ref.en_m[:, 1]) < 6
    assert 30 < evaluation.mocap_path_length_m(ref) < 100


def test_heading_by_route_table():
    # Three loops of two routes (IPIN names) and one other walk: medians per route and the count of loops
    # whose fused track is worse than the gyroscope-only one by more than 0.3 m aligned.
    rows = [
        dict(path="x/IPIN2023_T3_TrainingTrial04_repetition01.txt", pos_p75_m=3.0, aligned_p75_m=2.0, aligned_p75_gyroscope_m=1.5),
        dict(path="x/IPIN2023_T3_TrainingTrial04_repetition02.txt", pos_p75_m=5.0, aligned_p75_m=2.4, aligned_p75_gyroscope_m=2.3),
        dict(path="x/IPIN2023_T3_TrainingTrial21_repetition01.txt", pos_p75_m=4.0, aligned_p75_m=1.0, aligned_p75_gyroscope_m=2.0),
        dict(path="ms/trace.txt", pos_p75_m=1.0, aligned_p75_m=1.0, aligned_p75_gyroscope_m=1.0),
    ]
    df = pd.DataFrame([{**r, "pos_p75_orientation_m": np.nan, "aligned_p75_orientation_m": np.nan,
                        "heading_method": "rts smoother"} for r in rows])
    lines = evaluation._summary_routes(df)
    table = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| route")]
    assert table == [
        "| 04 | 2 | rts smoother | 4.00 | 2.20 | 1.90 | - / - | 1 |",
        "| 21 | 1 | rts smoother | 4.00 | 1.00 | 2.00 | - / - | 0 |",
        "| **all** | 3 | rts smoother | 4.00 | 2.00 | 2.00 | - / - | 1 |",
    ]
    assert evaluation._summary_routes(df.iloc[3:]) == []
    # loops without an orientation stream (and so no orientation columns) and without a method
    bare = df.drop(columns=["pos_p75_orientation_m", "aligned_p75_orientation_m"]).assign(heading_method=np.nan)
    assert "| 04 | 2 | - | 4.00 | 2.20 | 1.90 | - / - | 1 |" in evaluation._summary_routes(bare)
    assert evaluation.route_of("IPIN2023_T3_TrainingTrial04_repetition01.txt") == "04"
    assert evaluation.route_of("fieldwalk3.mat") is None


def test_results_say_which_heading_method(evaluated):
    _, df, _ = evaluated
    ok = df[df["status"] == "ok"]
    assert set(ok["heading_method"]) == {"rts smoother"}


@pytest.mark.corpus
def test_landmarks_are_scored_on_the_recordings_clock():
    """A GetSensorData log's t_s is 0.02-0.13 s from its sidecar's time base (the reader says where,
    ``truth_base_offset_s``); the evaluation used the sidecar's times as they were (found by a
    metrics audit: up to 0.05 m on a loop's p75).  The position at each landmark is now the track's
    at the landmark's time on the recording's clock."""
    rel = "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial51_repetition02.txt"
    rec = read(corpus_path(rel))
    truth = evaluation.load_truth(corpus_path(rel + ".truth.json"))
    off = rec.metadata["truth_base_offset_s"]
    assert 0.0 < off < 0.2
    given = evaluation.truth_waypoints(truth)
    wp = evaluation.on_recording_clock(given, rec)
    np.testing.assert_allclose(wp.t_s - given.t_s, off, atol=1e-12)
    np.testing.assert_array_equal(wp.en_m, given.en_m)
    ev = evaluation.evaluate_recording(corpus_path(rel), truth, source="getsensordata", rel=rel)
    res = run(rec)
    heading = evaluation._heading_series(res)
    for w, same in ((wp, True), (given, False)):
        track = evaluation._build_track(res, heading, t0_s=float(w.t_s[0]), origin_en_m=w.en_m[0])
        row, _ = evaluation.waypoint_metrics(track, w, heading_reference=heading[2])
        assert (ev.row["pos_p75_m"] == pytest.approx(row["pos_p75_m"], abs=1e-9)) == same
