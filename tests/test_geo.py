"""Geodetic <-> local conversion, GPS distance and course legs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import corpus_path
from pdrkit import read
from pdrkit.errors import PdrkitError
from pdrkit.geo import (
    geodetic2local,
    gps_course_legs,
    gps_distance_m,
    gps_local,
    gps_origin,
    local2geodetic,
)
from pdrkit.recording import GpsFixes

WGS84_A_M = 6378137.0
ATOL_ROUNDTRIP_M = 1e-6  # 1 micrometre: pymap3d's iterative ecef2geodetic converges far below this
ATOL_REF_M = 1e-6

FIELDWALK = "seed/fieldwalk3.mat"


def read_fieldwalk():
    """Read fieldwalk3; ``import matio`` itself emits a pandas deprecation warning (third-party,
    at import time, outside the reader's own warning filter), so import it quietly first."""
    import warnings

    path = corpus_path(FIELDWALK)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import matio  # noqa: F401
    return read(path)


def fixes_along(east, north, t, *, speed=None, origin=(-37.8, 144.9, 20.0)):
    lat, lon, alt = local2geodetic(np.asarray(east, float), np.asarray(north, float), None, *origin)
    return GpsFixes.from_columns(np.asarray(t, float), lat, lon, alt_m=alt,
                                 speed_mps=speed, accuracy_m=np.full(len(t), 3.0))


class TestConversion:
    @pytest.mark.parametrize("lat0", [-37.8, 0.0, 49.46, 89.9])
    def test_round_trip(self, lat0):
        rng = np.random.default_rng(1)
        e, n, u = rng.uniform(-2000, 2000, (3, 200))
        lat, lon, h = local2geodetic(e, n, u, lat0, 11.1, 300.0)
        e2, n2, u2 = geodetic2local(lat, lon, h, lat0, 11.1, 300.0)
        np.testing.assert_allclose(e2, e, atol=ATOL_ROUNDTRIP_M)
        np.testing.assert_allclose(n2, n, atol=ATOL_ROUNDTRIP_M)
        np.testing.assert_allclose(u2, u, atol=ATOL_ROUNDTRIP_M)

    def test_reference_values_on_equator(self):
        # On the equator a point dlon east lies a*sin(dlon) east of the origin in the tangent plane.
        e, n, u = geodetic2local(0.0, 0.001, 0.0, 0.0, 0.0, 0.0)
        assert float(e) == pytest.approx(WGS84_A_M * np.sin(np.radians(0.001)), abs=ATOL_REF_M)
        assert float(n) == pytest.approx(0.0, abs=ATOL_REF_M)
        # ... and a*(1 - cos(dlon)) below the tangent plane.
        assert float(u) == pytest.approx(-WGS84_A_M * (1 - np.cos(np.radians(0.001))), abs=ATOL_REF_M)

    def test_north_is_north(self):
        e, n, _ = geodetic2local([-37.79, -37.80], [144.9, 144.91], None, -37.80, 144.90, 0.0)
        assert n[0] > 1000 and abs(e[0]) < 1e-6  # 0.01 deg of latitude is about 1.1 km
        assert e[1] > 800 and abs(n[1]) < 1.0

    def test_missing_altitude_uses_origin_height(self):
        e, n, u = geodetic2local([-37.79], [144.9], [np.nan], -37.80, 144.90, 12.0)
        assert np.isfinite(e).all() and np.isfinite(n).all()
        e0, n0, _ = geodetic2local([-37.79], [144.9], [12.0], -37.80, 144.90, 12.0)
        assert e[0] == e0[0] and n[0] == n0[0]

    def test_bad_origin(self):
        with pytest.raises(PdrkitError, match="lat0"):
            geodetic2local([0.0], [0.0], None, 95.0, 0.0, 0.0)


class TestGpsDistance:
    def test_constant_speed_line(self):
        t = np.arange(10.0)
        g = fixes_along(np.zeros(10), 1.5 * t, t, speed=np.full(10, 1.5))
        assert gps_distance_m(g) == pytest.approx(13.5, abs=1e-12)
        # Window boundaries inside intervals are integrated exactly.
        assert gps_distance_m(g, t0_s=2.5, t1_s=5.75) == pytest.approx(1.5 * 3.25, abs=1e-12)
        assert gps_distance_m(g, t0_s=20.0) == 0.0

    def test_linear_speed_is_integrated_exactly(self):
        t = np.arange(5.0)
        v = 0.5 * t  # distance = 0.25 t^2
        g = fixes_along(np.zeros(5), 0.25 * t**2, t, speed=v)
        assert gps_distance_m(g, t0_s=0.5, t1_s=3.5) == pytest.approx(0.25 * (3.5**2 - 0.5**2), abs=1e-12)

    def test_invalid_speed_falls_back_to_fix_distance(self):
        t = np.arange(6.0)
        speed = np.array([1.0, 1.0, -1.0, np.nan, 1.0, 1.0])
        g = fixes_along(2.0 * t, np.zeros(6), t, speed=speed)
        # Intervals 0-1, 4-5 by speed (1 m each); 1-2, 2-3, 3-4 by fix distance (2 m each).
        assert gps_distance_m(g) == pytest.approx(2 * 1.0 + 3 * 2.0, abs=1e-6)

    def test_no_speed_at_all(self):
        t = np.arange(4.0)
        g = fixes_along(3.0 * t, 4.0 * t, t)
        assert gps_distance_m(g) == pytest.approx(15.0, abs=1e-6)

    def test_fieldwalk3(self):
        rec = read_fieldwalk()
        g = rec.gps
        d = gps_distance_m(g)
        # Every fix has a speed here, so the result is the trapezoid integral of the speeds.
        assert np.all(g.speed_mps >= 0)
        assert d == pytest.approx(float(np.trapezoid(g.speed_mps, g.t_s)), rel=1e-12)
        # The truth note says a rectangle of about 20 m x 42 m walked once: perimeter about 124 m.
        # "About" both ways: allow 10 %.
        assert d == pytest.approx(124.0, rel=0.10)


class TestGpsLocal:
    def test_fieldwalk3_local_frame(self):
        rec = read_fieldwalk()
        t, e, n, acc = gps_local(rec.gps)
        assert gps_origin(rec.gps)[:2] == (rec.gps.lat_deg[0], rec.gps.lon_deg[0])
        assert e[0] == pytest.approx(0.0, abs=1e-9) and n[0] == pytest.approx(0.0, abs=1e-9)
        assert np.array_equal(t, rec.gps.t_s) and np.array_equal(acc, rec.gps.accuracy_m, equal_nan=True)
        # A rectangle about 20 m (east-west) by 42 m (north-south), walked west of the start; GPS
        # noise (accuracy about 3.8 m) widens the extent by a few metres.
        assert 18.0 <= np.ptp(e) <= 30.0
        assert 38.0 <= np.ptp(n) <= 48.0
        assert np.median(e) < 0

    def test_explicit_origin(self):
        t = np.arange(3.0)
        g = fixes_along([0.0, 10.0, 20.0], [0.0, 0.0, 0.0], t)
        _, e, n, _ = gps_local(g, origin=gps_origin(g))
        np.testing.assert_allclose(e, [0, 10, 20], atol=ATOL_ROUNDTRIP_M)
        _, e2, _, _ = gps_local(g, origin=(g.lat_deg[1], g.lon_deg[1], g.alt_m[1]))
        np.testing.assert_allclose(e2, [-10, 0, 10], atol=1e-3)  # tangent planes 10 m apart: mm-level


class TestCourseLegs:
    def test_square_walk(self):
        t = np.arange(48.0)
        course = np.repeat([0.0, 90.0, 180.0, 270.0], 12)
        g = GpsFixes.from_columns(t, np.zeros(48), np.zeros(48), speed_mps=np.full(48, 1.4), course_deg=course)
        legs = gps_course_legs(g, min_leg_s=6.0, trim_s=1.0)
        assert len(legs) == 4
        np.testing.assert_allclose(np.degrees([leg.course_rad for leg in legs]) % 360, [0, 90, 180, 270], atol=1e-9)
        assert legs[0].t0_s == 1.0 and legs[0].t1_s == 10.0

    def test_slow_fixes_ignored(self):
        t = np.arange(20.0)
        g = GpsFixes.from_columns(t, np.zeros(20), np.zeros(20), speed_mps=np.full(20, 0.2),
                                  course_deg=np.zeros(20))
        assert gps_course_legs(g) == []

    def test_fieldwalk3_four_left_turns(self):
        rec = read_fieldwalk()
        legs = gps_course_legs(rec.gps)
        assert len(legs) == 4
        turns = np.degrees(np.diff(np.unwrap([leg.course_rad for leg in legs])))
        # Four left turns around a rectangle: each leg about 90 degrees anticlockwise of the last
        # (three changes between four legs); GPS course noise is a few degrees.
        assert np.all((turns > -110) & (turns < -70)), turns


def test_local_coordinates_of_impossible_latitudes_are_refused():
    # geodetic2local(lat=120) returned thousands of km (found by an API audit helper)
    from pdrkit.errors import PdrkitError
    from pdrkit.geo import geodetic2local

    with pytest.raises(PdrkitError, match=r"'lat_deg' must be in \[-90, 90\]"):
        geodetic2local([120.0], [10.0], None, 50.0, 10.0, 0.0)
    e, n, u = geodetic2local([50.0, np.nan], [10.0, np.nan], None, 50.0, 10.0, 0.0)  # nan: no fix, allowed
    assert e[0] == pytest.approx(0.0, abs=1e-6) and np.isnan(e[1])
