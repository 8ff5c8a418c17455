"""Figures: each plotting function writes a non-empty PNG, and rejects bad input by name."""

from __future__ import annotations

import numpy as np
import pytest

from pdrkit.errors import PdrkitError
from pdrkit.path import dead_reckon
from pdrkit.plots.distance import plot_distance
from pdrkit.plots.paths import plot_paths
from pdrkit.plots.pedometer import plot_pedometer

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 15_000  # a figure with axes, lines and a legend; an empty canvas is a few kB


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return len(data), width, height


def test_pedometer(tmp_path):
    t = np.arange(0.0, 20.0, 0.01)
    x = 4.0 * np.sin(2 * np.pi * 1.8 * t)
    toe = (0.25 + np.arange(36)) / 1.8
    heel = toe + 0.5 / 1.8
    p = plot_pedometer(t, x, toe, heel, tmp_path / "pedometer.png")
    n, w, h = png_size(p)
    assert n > MIN_PNG_BYTES and w > h


def test_pedometer_bad_input(tmp_path):
    with pytest.raises(PdrkitError, match="signal_mps2"):
        plot_pedometer([0.0, 1.0], [0.0], [], [], tmp_path / "x.png")


def test_distance_with_drifting_estimator(tmp_path):
    t = np.linspace(0.0, 60.0, 100)
    p = plot_distance(
        {"fixed": t, "adaptive": t, "integrated": t},
        {"fixed": 0.7 * t, "adaptive": 0.72 * t, "integrated": 0.05 * t**3},
        tmp_path / "distance.png",
        reference_m=42.0,
    )
    n, w, h = png_size(p)
    assert n > MIN_PNG_BYTES
    assert h > 0.7 * w  # the log panel is added under the linear one


def test_distance_without_drift_is_one_panel(tmp_path):
    t = np.linspace(0.0, 60.0, 100)
    p = plot_distance({"fixed": t, "adaptive": t}, {"fixed": 0.7 * t, "adaptive": 0.72 * t}, tmp_path / "d.png")
    n, w, h = png_size(p)
    assert n > MIN_PNG_BYTES and h < 0.7 * w


def test_distance_bad_keys(tmp_path):
    with pytest.raises(PdrkitError, match="same non-empty set"):
        plot_distance({"fixed": [0.0]}, {"adaptive": [0.0]}, tmp_path / "d.png")


def test_paths(tmp_path):
    h = np.repeat(np.radians([0.0, 270.0, 180.0, 90.0]), 20)
    t = 1.0 + 0.55 * np.arange(80)
    fused = dead_reckon(t, 0.7, h)
    mag = dead_reckon(t, 0.7, h + np.radians(8.0))
    gps = fused.position_at(np.arange(0.0, 45.0)) + np.random.default_rng(0).normal(0, 2.0, (45, 2))
    p = plot_paths({"fused": fused, "magnetometer": mag}, tmp_path / "paths.png", gps_en=gps,
                   gps_accuracy=np.full(45, 3.8), landmarks_en=fused.en_m[::20])
    n, w, h = png_size(p)
    assert n > MIN_PNG_BYTES


def test_paths_bad_accuracy(tmp_path):
    fused = dead_reckon([1.0], 0.7, [0.0])
    with pytest.raises(PdrkitError, match="gps_accuracy"):
        plot_paths({"fused": fused}, tmp_path / "p.png", gps_accuracy=[3.0])


def test_envelope_keeps_every_bucket_extreme_and_gaps():
    from pdrkit.plots._common import envelope

    rng = np.random.default_rng(0)
    n = 360_000
    t = np.arange(n) / 100.0
    y = rng.normal(size=n)
    y[1000:3000] = np.nan  # a gap of 20 s
    spike = 123_457
    y[spike] = 50.0
    x2, y2 = envelope(t, y, max_points=4000)
    assert x2.size <= 4002
    assert np.all(np.diff(x2) >= 0)  # time order
    assert np.nanmax(y2) == 50.0 and x2[np.nanargmax(y2)] == t[spike]  # the spike survives exactly
    assert np.nanmin(y2) == np.nanmin(y)
    assert np.isnan(y2).any()  # the gap is still a gap
    short = np.arange(10.0)
    assert envelope(short, short)[1] is not None and envelope(short, short)[1].size == 10


def test_mask_runs_merges_close_runs():
    from pdrkit.plots._common import mask_runs

    t = np.arange(20.0)
    m = np.zeros(20, bool)
    m[[2, 3, 5, 12, 13]] = True
    np.testing.assert_array_equal(mask_runs(t, m), [[2, 3], [5, 5], [12, 13]])
    np.testing.assert_array_equal(mask_runs(t, m, min_gap=2.0), [[2, 5], [12, 13]])
    assert mask_runs(t, np.zeros(20, bool)).shape == (0, 2)
