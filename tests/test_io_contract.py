"""The reader contract, checked on every recording of the corpus catalog (one or more per format).

Every reader must return streams with strictly increasing ``t_s`` on one base (the earliest stream
starts at 0), ``(n, 3)`` vector samples in the package units, gravity-inclusive acceleration of
~9.8 m/s^2 when the phone is at rest, an orientation whose vertical agrees with the accelerometer,
and GPS / reference times on the same base.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import CORPUS, corpus_path

import pdrkit
from pdrkit.recording import STREAM_UNITS

G = 9.80665
VECTOR_STREAMS = {"accelerometer", "gyroscope", "magnetometer", "orientation", "gravity", "linear_acceleration"}
#: A 1-s window whose acceleration varies less than this (RMS over axes) counts as the phone at rest.
REST_SD_MPS2 = 0.3
#: At rest |a| may differ from g by a phone accelerometer's zero-g offset: datasheets give up to
#: +-40 mg per axis (e.g. Bosch BMI160), ~0.4 m/s^2; the corpus's worst still phone reads 9.43.
REST_TOL_MPS2 = 0.45
#: Without a still second (continuous walking) the 1-s mean still points along gravity, but body
#: acceleration and orientation changes bias its norm; g-vs-m/s^2 or missing-gravity errors are
#: still caught (they are off by ~9 m/s^2).
MOVING_TOL_MPS2 = 1.0
#: The phone's own attitude at rest agrees with the accelerometer's vertical to a few degrees
#: (measured worst 8.2 deg, during a walk); a sign error in either would give ~180 deg.
UP_TOL_DEG = 15.0
#: GPS fixes may start before the motion sensors (cached fixes) or outlast them; a wrong clock base
#: is off by hours or decades.
GPS_SLACK_S = 60.0
#: Reference events (landmarks, waypoints, step counts) are tagged within a second of the sensors.
REFERENCE_SLACK_S = 10.0


def _catalog():
    path = CORPUS / "catalog.csv"
    if not path.is_file():
        return ["catalog-missing"]
    with open(path, newline="") as fh:
        return [row["recording"] for row in csv.DictReader(fh)]


EXTRA = [
    "phyphox/adtngrha-android/My Experiment adit 2023-04-16 18-40-30.xls",
    "phyphox/adtngrha-android/Linear Acceleration.csv",
    "hyperimu/hyperimu-extdata/HIMU-new_without_timestamp.csv",
]


@pytest.fixture(scope="module")
def recordings():
    return {}


def _read(rel, cache):
    if rel not in cache:
        cache[rel] = pdrkit.read(corpus_path(rel))
    return cache[rel]


def _stillest_second(s):
    n = max(3, int(round(s.rate_hz)))
    v = s.values
    c1 = np.cumsum(np.vstack([np.zeros(3), v]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros(3), v * v]), axis=0)
    mean = (c1[n:] - c1[:-n]) / n
    var = ((c2[n:] - c2[:-n]) / n - mean**2).sum(axis=1)
    i = int(np.argmin(var))
    return i + n // 2, mean[i], float(np.sqrt(max(var[i], 0.0)))


@pytest.mark.parametrize("rel", _catalog() + EXTRA)
def test_reader_contract(rel, recordings):
    if rel == "catalog-missing":
        corpus_path("catalog.csv")
    rec = _read(rel, recordings)
    assert rec.streams, "a recording has at least one stream"
    firsts = []
    for name, s in rec.streams.items():
        assert name in STREAM_UNITS, f"unknown stream name {name!r}"
        assert s.unit == STREAM_UNITS[name]
        assert len(s) >= 2, f"{name}: fewer than two samples"
        assert np.all(np.diff(s.t_s) > 0), f"{name}: t_s not strictly increasing"
        assert np.all(np.isfinite(s.values)), f"{name}: non-finite samples"
        if name in VECTOR_STREAMS:
            assert s.values.shape == (len(s), 3)
        if name == "pressure":
            assert s.values.shape == (len(s), 1)
            assert np.all((80_000 < s.values) & (s.values < 110_000)), "pressure in Pa at ground level"
        if name == "orientation":
            assert np.all(np.abs(s.values[:, 0]) <= np.pi + 1e-9), "azimuth wrapped to (-pi, pi]"
        firsts.append(s.t_s[0])
    assert min(firsts) == pytest.approx(0.0, abs=1e-9), "the earliest stream starts at t_s = 0"
    duration = rec.duration_s

    acc = rec.accelerometer
    if acc is not None:
        k, mean, sd = _stillest_second(acc)
        tol = REST_TOL_MPS2 if sd < REST_SD_MPS2 else MOVING_TOL_MPS2
        assert abs(np.linalg.norm(mean) - G) < tol, f"|a| = {np.linalg.norm(mean):.2f} m/s^2 in the stillest second (sd {sd:.2f})"
        ori = rec.orientation
        if ori is not None and ori.t_s[0] <= acc.t_s[k] <= ori.t_s[-1]:
            pitch = np.interp(acc.t_s[k], ori.t_s, ori.values[:, 1])
            roll = np.interp(acc.t_s[k], ori.t_s, ori.values[:, 2])
            up = np.array([-np.cos(pitch) * np.sin(roll), -np.sin(pitch), np.cos(pitch) * np.cos(roll)])
            angle = np.degrees(np.arccos(np.clip(up @ mean / np.linalg.norm(mean), -1, 1)))
            assert angle < UP_TOL_DEG, f"orientation vertical {angle:.1f} deg from the accelerometer's"
        grav = rec.get("gravity")
        if grav is not None:
            gm = np.array([np.interp(acc.t_s[k], grav.t_s, grav.values[:, j]) for j in range(3)])
            assert gm @ mean > 0.9 * np.linalg.norm(gm) * np.linalg.norm(mean), "gravity and accelerometer agree in sign"

    if rec.gps is not None:
        assert len(rec.gps) > 0
        assert np.all(np.diff(rec.gps.t_s) >= 0)
        assert rec.gps.t_s[0] > -GPS_SLACK_S and rec.gps.t_s[-1] < duration + GPS_SLACK_S
        assert np.all(np.abs(rec.gps.lat_deg) <= 90) and np.all(np.abs(rec.gps.lon_deg) <= 180)
    for key, ref in rec.reference.items():
        assert "t_s" in ref.columns, f"reference {key!r} has a t_s column"
        t = ref["t_s"].to_numpy(float)
        assert np.all(t > -REFERENCE_SLACK_S) and np.all(t < duration + REFERENCE_SLACK_S), f"reference {key!r} off the recording's time base"
