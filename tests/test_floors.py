"""Floors from the barometer: synthetic walks with exact truth, the IPIN 2023 multi-floor loops'
landmark floors, one-level recordings, bad pressure data, and the pipeline's columns."""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest

import pdrkit
from pdrkit.errors import PdrkitError
from pdrkit.floors import (FloorSettings, SCALE_HEIGHT_M, clean_pressure, estimate_floors, floors_of_recording,
                           pressure_to_height)
from pdrkit.recording import build_recording

from conftest import corpus_path, truth

P0_PA = 100_000.0
NOISE_PA = 2.0  # a phone barometer's sample noise, 1-sigma (BMP280-class: 1.3 Pa rms at high resolution)
STORM_PA_PER_S = -200.0 / 3600.0  # 2 hPa/h: a fast weather change, twice the 1 hPa/h of a passing front
UP_TOL_M = 0.3  # height after a change: noise after smoothing plus the level-stretch medians


def height_to_pressure(h_m):
    return P0_PA * np.exp(-np.asarray(h_m) / SCALE_HEIGHT_M)


def profile(segments, rate_hz=10.0):
    """Height profile from ``(duration_s, rise_m)`` segments (constant vertical speed in each)."""
    t_end = np.cumsum([d for d, _ in segments])
    h_end = np.cumsum([r for _, r in segments])
    t = np.arange(0.0, t_end[-1], 1.0 / rate_hz)
    return t, np.interp(t, np.concatenate([[0.0], t_end]), np.concatenate([[0.0], h_end]))


def walk_pressure(segments, seed=0, drift_pa_per_s=STORM_PA_PER_S, rate_hz=10.0):
    t, h = profile(segments, rate_hz)
    rng = np.random.default_rng(seed)
    return t, h, height_to_pressure(h) + drift_pa_per_s * t + rng.normal(0.0, NOISE_PA, t.size)


# level 60 s, stairs up 3.2 m in 20 s (0.16 m/s), level 60 s, lift down 6.4 m at 1.6 m/s, level 60 s
STAIRS_AND_LIFT = [(60, 0.0), (20, 3.2), (60, 0.0), (4, -6.4), (60, 0.0)]


class TestSynthetic:
    def test_stairs_then_lift_in_a_storm(self):
        t, h, p = walk_pressure(STAIRS_AND_LIFT)
        steps = np.concatenate([np.arange(0, 60, 0.55), np.arange(60, 80, 0.6), np.arange(80, 140, 0.55)])
        est = estimate_floors(t, p, step_t_s=steps)
        assert [(c.floors, c.kind) for c in est.changes] == [(1, "stairs"), (-2, "lift")]
        assert est.changes[0].up_m == pytest.approx(3.2, abs=UP_TOL_M)
        assert est.changes[1].up_m == pytest.approx(-6.4, abs=UP_TOL_M)
        up, fl = est.at([30.0, 120.0, 200.0])
        assert list(fl) == [0, 1, -1]
        np.testing.assert_allclose(up, [0.0, 3.2, -3.2], atol=UP_TOL_M)
        # the floor switches half way up the stairs (t = 70 s), not at their end
        assert list(est.at([68.0, 72.0])[1]) == [0, 1]

    def test_weather_drift_over_an_hour_is_no_floor_change(self):
        t, _, p = walk_pressure([(3600, 0.0)], seed=1)
        assert pressure_to_height(p)[-1] > 6.0  # the storm alone would read as two floors
        est = estimate_floors(t, p)
        assert est.changes == ()
        assert np.ptp(est.up_m) == 0.0  # drift removed entirely: up_m moves only during changes
        assert np.all(est.floor == 0)

    def test_a_small_excursion_is_no_floor_change(self):
        # a 1.2 m ramp (less than half a 3 m storey) at walking speed: not a floor
        t, _, p = walk_pressure([(60, 0.0), (15, 1.2), (60, 0.0)], seed=2)
        assert estimate_floors(t, p).changes == ()

    def test_landing_pause_is_one_change(self):
        t, _, p = walk_pressure([(60, 0.0), (10, 1.6), (5, 0.0), (10, 1.6), (60, 0.0)], seed=3)
        est = estimate_floors(t, p)
        assert [c.floors for c in est.changes] == [1]

    def test_one_hz_barometer(self):
        t, _, p = walk_pressure(STAIRS_AND_LIFT, seed=4, rate_hz=1.0)
        assert [c.floors for c in estimate_floors(t, p).changes] == [1, -2]

    def test_hour_at_100_hz_is_cheap(self):
        t, _, p = walk_pressure([(3600, 0.0)], seed=5, rate_hz=100.0)
        tick = time.perf_counter()
        estimate_floors(t, p)
        assert time.perf_counter() - tick < 1.5  # measured 0.35 s on the 2-core dev machine


class TestBadPressure:
    def test_nonsense_values_and_spikes_are_noted_and_ignored(self):
        t, _, p = walk_pressure(STAIRS_AND_LIFT, seed=6)
        clean = estimate_floors(t, p)
        bad = p.copy()
        bad[100:110] = np.nan
        bad[500] = 0.0
        bad[900:905] = 1.0e6
        bad[1300] = p[1300] + 400.0  # one spike: 33 m
        bad[1700] = p[1700] - 80.0
        est = estimate_floors(t, bad)
        assert [(c.floors, round(c.t_start_s)) for c in est.changes] == [(c.floors, round(c.t_start_s)) for c in clean.changes]
        text = " ".join(est.notes)
        assert "10 non-finite" in text and "6 samples outside" in text and "2 spike samples" in text

    def test_gap_is_noted_and_a_change_inside_it_not_counted(self):
        t, _, p = walk_pressure(STAIRS_AND_LIFT, seed=7)
        keep = (t < 55) | (t > 85)  # the stairs (60-80 s) fall in a 30 s gap
        est = estimate_floors(t[keep], p[keep])
        assert [c.floors for c in est.changes] == [-2]
        assert any("gaps longer than 5 s" in n for n in est.notes)

    def test_no_usable_sample_is_noted_not_raised(self):
        rec = build_recording({"pressure": (np.arange(5.0), np.full((5, 1), 0.0))}, source="x", format="test")
        est, notes = floors_of_recording(rec)
        assert est is None
        assert any("5 samples outside" in n for n in notes) and any("floors: skipped" in n for n in notes)

    def test_clean_pressure_shapes_named(self):
        with pytest.raises(PdrkitError, match="'t_s' and 'p_pa'"):
            clean_pressure(np.arange(3.0), np.arange(4.0))

    def test_settings_name_the_parameter(self):
        with pytest.raises(PdrkitError, match="floor_height_m"):
            FloorSettings(floor_height_m=0)


IPIN = "getsensordata/ipin2023/IPIN2023_T3_Training"


def landmark_floors(rel):
    rec = pdrkit.read(corpus_path(rel))
    wps = [w for w in truth(rel)["waypoints"] if w.get("floor") is not None]
    t = np.array([w["t_s"] for w in wps]) + rec.metadata["truth_base_offset_s"]
    return rec, t, np.array([w["floor"] for w in wps], int)


@pytest.mark.corpus
@pytest.mark.parametrize("trial", ["Trial51_repetition02", "Trial52_repetition01"])
def test_multi_floor_loop_floor_at_every_landmark(trial):
    rec, t, floors = landmark_floors(f"{IPIN}{trial}.txt")
    assert len(set(floors)) == 3 if trial.startswith("Trial51") else 2
    est, _ = floors_of_recording(rec)
    assert est.reference == "absolute"  # from the recording's first POSI line (the given start)
    np.testing.assert_array_equal(est.at(t)[1], floors)
    # relative, without the start floor: every landmark's change since the first is right
    p = rec.get("pressure")
    rel = estimate_floors(p.t_s, p.values[:, 0]).at(t)[1]
    np.testing.assert_array_equal(rel - rel[0], floors - floors[0])


@pytest.mark.corpus
@pytest.mark.parametrize("rel", [f"{IPIN}Trial01_repetition04.txt", f"{IPIN}Trial02_repetition03.txt",
                                 f"{IPIN}Trial04_repetition01.txt", f"{IPIN}Trial21_repetition02.txt",
                                 "hcu-hamburg/EightExperiment", "sensorlogger/inpocket-27-steps-Matan"])
def test_one_level_recording_reports_no_floor_change(rel):
    rec = pdrkit.read(corpus_path(rel))
    est, _ = floors_of_recording(rec)
    assert est.changes == ()
    assert len(np.unique(est.floor)) == 1


def test_pipeline_columns_only_with_a_barometer(tmp_path):
    t, _, p = walk_pressure(STAIRS_AND_LIFT, seed=8)
    walk = pdrkit.simulate_walk(duration_s=t[-1], rate_hz=50.0, seed=1)
    motion = {"accelerometer": (walk.t_s, walk.acc_mps2), "gyroscope": (walk.t_s, walk.gyro_radps),
              "magnetometer": (walk.t_s, walk.mag_uT)}
    rec = build_recording(motion, source="sim", format="test")
    with_baro = build_recording({**motion, "pressure": (t, p[:, None])}, source="sim", format="test")
    for r, has in ((rec, False), (with_baro, True)):
        out = tmp_path / str(has)
        res = pdrkit.run(r)
        pdrkit.write_outputs(res, out, figures=False)
        track = pd.read_csv(out / "track.csv")
        steps = pd.read_csv(out / "steps.csv")
        summary = json.loads((out / "summary.json").read_text())
        assert ({"up_m", "floor"} <= set(track.columns)) is has
        assert ({"up_m", "floor"} <= set(steps.columns)) is has
        assert ("floors" in summary) is has
        if has:
            assert [c["floors"] for c in summary["floors"]["changes"]] == [1, -2]
            assert summary["floors"]["reference"] == "relative"
            assert track["floor"].iloc[0] == 0 and track["floor"].iloc[-1] == -1
        else:
            assert any(s.startswith("floors") for s in summary["skipped"])


class TestReadersExposePressure:
    """Pressure in Pa from the formats that carry it and have no corpus file with it."""

    def test_generic_csv_pressure_columns(self, tmp_path):
        t = np.arange(0.0, 5.0, 0.1)
        for header, scale in (("pressure_hpa", 0.01), ("pressure (Pa)", 1.0), ("baro_kpa", 0.001), ("pressure", 0.01)):
            p = tmp_path / "walk.csv"
            df = pd.DataFrame({"t_s": t, "acc_x": 0.0, "acc_y": 0.0, "acc_z": 9.81, header: 100_000.0 * scale})
            df.loc[3, header] = np.nan  # a row without a barometer sample
            df.to_csv(p, index=False)
            rec = pdrkit.read(p)
            s = rec.get("pressure")
            assert len(s) == t.size - 1
            np.testing.assert_allclose(s.values[:, 0], 100_000.0)

    def test_generic_csv_pressure_unit_is_checked(self, tmp_path):
        p = tmp_path / "walk.csv"
        pd.DataFrame({"t_s": [0.0, 0.1], "acc_x": 0.0, "acc_y": 0.0, "acc_z": 9.81, "pressure_psi": 14.7}).to_csv(p, index=False)
        with pytest.raises(PdrkitError, match="pressure unit 'psi'"):
            pdrkit.read(p)

    @pytest.mark.parametrize("quoting", [1, 0])  # csv.QUOTE_ALL as phyphox writes, and re-saved unquoted
    def test_phyphox_pressure_export(self, tmp_path, quoting):
        t = np.arange(0.0, 3.0, 0.5)
        pd.DataFrame({"Time (s)": t, "Acceleration x (m/s^2)": 0.0, "Acceleration y (m/s^2)": 0.0,
                      "Acceleration z (m/s^2)": 9.81}).to_csv(tmp_path / "Accelerometer.csv", index=False, quoting=quoting)
        pd.DataFrame({"Time (s)": t, "Pressure (hPa)": 1013.25}).to_csv(tmp_path / "Pressure.csv", index=False,
                                                                          quoting=quoting)
        rec = pdrkit.read(tmp_path)
        assert rec.format == "phyphox"
        np.testing.assert_allclose(rec.get("pressure").values[:, 0], 101_325.0)

    def test_generic_csv_walk_down_stairs_through_the_cli_files(self, tmp_path):
        # a simulated walk with a barometer column: pdrkit run's track.csv carries the floor
        t, _, p = walk_pressure(STAIRS_AND_LIFT, seed=9, rate_hz=50.0)
        walk = pdrkit.simulate_walk(duration_s=float(t[-1]), rate_hz=50.0, seed=2)
        n = min(t.size, walk.t_s.size)
        df = pd.DataFrame({"t_s": walk.t_s[:n], "acc_x": walk.acc_mps2[:n, 0], "acc_y": walk.acc_mps2[:n, 1],
                           "acc_z": walk.acc_mps2[:n, 2], "gyro_x": walk.gyro_radps[:n, 0],
                           "gyro_y": walk.gyro_radps[:n, 1], "gyro_z": walk.gyro_radps[:n, 2],
                           "pressure_pa": p[:n]})
        df.to_csv(tmp_path / "walk.csv", index=False)
        res = pdrkit.run(pdrkit.read(tmp_path / "walk.csv"))
        pdrkit.write_outputs(res, tmp_path / "out", figures=False)
        track = pd.read_csv(tmp_path / "out" / "track.csv")
        assert list(track.columns[-2:]) == ["up_m", "floor"]
        assert set(track["floor"]) == {0, 1, -1}


@pytest.mark.corpus
@pytest.mark.parametrize("burst_s, sign", [(1.5, 1.0), (1.5, -1.0), (3.0, 1.0)])
def test_a_barometer_glitch_of_a_second_is_not_a_hundred_floors(burst_s, sign):
    # +-50 hPa for 1.5 s at 10 Hz on Trial51 (a barometer glitch, found by an audit helper): the
    # spike test, over 3 neighbours either side, kept it, and the loop got a 140-floor change and
    # 13 of 16 landmark floors wrong, with no note.  Now the burst is left out and noted; every
    # landmark floor is the truth's, and the changes are the unmodified recording's.
    rec, t, floors = landmark_floors(f"{IPIN}Trial51_repetition02.txt")
    p = rec.get("pressure")
    v = p.values[:, 0].copy()
    glitch = (p.t_s >= 100.0) & (p.t_s < 100.0 + burst_s)
    v[glitch] += sign * 5000.0
    base, _ = floors_of_recording(rec)
    est = estimate_floors(p.t_s, v, settings=FloorSettings())
    _, _, notes = clean_pressure(p.t_s, v)
    assert any("burst(s)" in n and "barometer glitch" in n for n in notes), notes
    assert [(c.floors, c.kind) for c in est.changes] == [(c.floors, c.kind) for c in base.changes]
    assert est.with_known_floor(*floors_known(rec)).at(t)[1].tolist() == floors.tolist()


def floors_known(rec):
    from pdrkit.floors import known_floor
    return known_floor(rec)


def test_stairs_and_a_fast_lift_are_not_bursts():
    # A height that only rises or only falls is its window's median wherever it is: a lift 10
    # floors down at 5 m/s (the burst test's limit) and stairs lose no sample.
    t, h, p = walk_pressure([(60, 0.0), (6, -30.0), (60, 0.0), (20, 3.2), (60, 0.0)])
    _, _, notes = clean_pressure(t, p)
    assert not any("burst" in n for n in notes), notes
    est = estimate_floors(t, p)
    assert [c.floors for c in est.changes] == [-10, 1]


@pytest.mark.corpus
def test_a_start_floor_the_barometer_did_not_see_leaves_the_floors_relative():
    # Trial51 with the barometer starting 100 s late (found by an audit helper): the first POSI
    # landmark (61.4 s, floor 0) set the absolute floors from the barometer's first level, mid-descent,
    # and every floor came out one too high ('absolute', unnoted).  Now relative, and said.
    rec, t, floors = landmark_floors(f"{IPIN}Trial51_repetition02.txt")
    p = rec.get("pressure")
    keep = p.t_s >= 100.0
    streams = {n: (s.t_s, s.values) for n, s in rec.streams.items() if n != "pressure"}
    streams["pressure"] = (p.t_s[keep], p.values[keep])
    late = build_recording(streams, source=rec.source + "#late", format=rec.format, reference=rec.reference)
    est, notes = floors_of_recording(late)
    assert est.reference == "relative"
    assert any(n.startswith("floors: relative; the recording gives floor 0 at") for n in notes), notes
    full, _ = floors_of_recording(rec)
    assert full.reference == "absolute"  # the unmodified loop keeps its absolute floors
