"""``pdrkit calibrate --gps`` and the distance source on ``pdrkit run``'s line (issue 17)."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from conftest import corpus_path
from test_cli import pdrkit

from pdrkit.simulate import simulate_walk, write_simulation
from pdrkit.step_length import StepLengthProfile


@pytest.fixture(scope="module")
def gps_walk(tmp_path_factory):
    """A walker whose steps are 1.2x what the default model predicts, with 2 m GPS noise."""
    walk = simulate_walk(duration_s=150.0, rate_hz=50.0, step_length_m=0.85,
                         weinberg_k=StepLengthProfile().weinberg_k * 1.2, leg_s=30.0, seed=5)
    return walk, write_simulation(walk, tmp_path_factory.mktemp("gpswalk"))


def test_calibrate_gps_profile_used_indoors(gps_walk, tmp_path):
    walk, path = gps_walk
    r = pdrkit("calibrate", "--gps", path, "--out", tmp_path / "p.json")
    assert r.returncode == 0, r.stderr
    assert "from GPS (gain" in r.stdout
    prof = json.loads((tmp_path / "p.json").read_text())
    # the walker's gain is 1.2x the default; 3 % is the GPS fit's tolerance on a simulated walk
    assert prof["weinberg_k"] / StepLengthProfile().weinberg_k == pytest.approx(1.2, rel=0.03)
    r = pdrkit("run", path, "--profile", tmp_path / "p.json", "--out", tmp_path / "o", "--no-figures")
    assert r.returncode == 0, r.stderr
    assert "(weinberg, profile)" in r.stdout.splitlines()[0]
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["distance_source"] == "profile"


def test_run_line_says_gps_calibrated(gps_walk, tmp_path):
    walk, path = gps_walk
    r = pdrkit("run", path, "--out", tmp_path / "o", "--no-figures")
    assert r.returncode == 0, r.stderr
    assert "(weinberg, gps-calibrated)" in r.stdout.splitlines()[0]
    assert "distance: GPS-calibrated, gain" in r.stdout
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    steps = pd.read_csv(tmp_path / "o" / "steps.csv")
    assert steps["length_m"].sum() == pytest.approx(s["distance_m"], rel=1e-4)  # the lengths used, rounded to 0.1 mm
    assert steps["length_weinberg_m"].sum() == pytest.approx(s["distance_by_method_m"]["weinberg"], rel=1e-4)


def test_run_without_gps_is_default():
    import pdrkit as lib

    s = lib.run(lib.read(corpus_path("seed/uni47steps_run2.mat"))).summary()
    assert s["distance_source"] == "default" and "gps_calibration" not in s


def test_calibrate_gps_on_indoor_gps_is_exit_2(tmp_path):
    rec = corpus_path("getsensordata/ipin2023/IPIN2023_T3_TrainingTrial02_repetition01.txt")
    r = pdrkit("calibrate", "--gps", rec, "--out", tmp_path / "p.json")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "GPS cannot calibrate this walk" in r.stderr
    assert not (tmp_path / "p.json").exists()


def test_calibrate_gps_with_distance_is_usage_error(gps_walk, tmp_path):
    r = pdrkit("calibrate", "--gps", gps_walk[1], "--distance", "100", "--out", tmp_path / "p.json")
    assert r.returncode == 2 and "--gps" in r.stderr


def test_calibrate_gps_gives_the_walk_the_distance_run_gives_it(tmp_path):
    # pdrkit run fits the gain on displacements along the fused heading; calibrate --gps fitted it
    # on path lengths (which cut corners), so the same walk's profile gave it 117.62 m where run gave
    # 121.11 m, and run --profile then noted that GPS would scale it by 1.030 (found by an audit helper).
    rec = corpus_path("seed/fieldwalk3.mat")
    r = pdrkit("run", rec, "--out", tmp_path / "plain", "--no-figures", "--no-report")
    assert r.returncode == 0, r.stderr
    plain = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert plain["distance_source"] == "gps-calibrated"
    r = pdrkit("calibrate", "--gps", rec, "--out", tmp_path / "p.json")
    assert r.returncode == 0, r.stderr
    assert f"{plain['distance_m']:.2f} m from GPS" in r.stdout
    r = pdrkit("run", rec, "--profile", tmp_path / "p.json", "--out", tmp_path / "prof", "--no-figures", "--no-report")
    assert r.returncode == 0, r.stderr
    prof = json.loads((tmp_path / "prof" / "summary.json").read_text())
    assert prof["distance_source"] == "profile"
    assert prof["distance_m"] == pytest.approx(plain["distance_m"], rel=1e-6)
    assert any("the recording's GPS would scale it by 1.000" in n for n in prof["notes"]), prof["notes"]
