"""Magnetometer calibration: magcal semantics on synthetic data with exact truth, the ring fallback, real files."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import corpus_path
from pdrkit.errors import PdrkitError
from pdrkit.magnetometer import MagneticCalibration, calibrate_magnetometer

FIELD_UT = 50.0
NOISE_UT = 0.3  # per-axis sensor noise, typical of phone magnetometers (0.3-0.6 uT)


def _unit_sphere(n, rng):
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _soft_iron():
    # Symmetric, mild (+-10 %) distortion as seen in phones, with cross-axis terms.
    return np.array([[1.08, 0.03, -0.02], [0.03, 0.93, 0.04], [-0.02, 0.04, 1.01]])


class TestSyntheticSphere:
    b_true = np.array([12.0, -30.0, 45.0])

    def raw(self, n=2000, seed=0, A=None):
        rng = np.random.default_rng(seed)
        A = _soft_iron() if A is None else A
        # magcal model: (raw - b) @ A lies on the sphere, so raw = sphere @ inv(A) + b.
        return FIELD_UT * _unit_sphere(n, rng) @ np.linalg.inv(A) + self.b_true + rng.normal(0, NOISE_UT, (n, 3))

    def test_auto_recovers_hard_iron_within_half_uT(self):
        cal = calibrate_magnetometer(self.raw())
        assert cal.fit == "sym"
        np.testing.assert_allclose(cal.b, self.b_true, atol=0.5)  # the 0.5 uT

    def test_corrected_radii_spread_below_one_percent(self):
        raw = self.raw()
        cal = calibrate_magnetometer(raw)
        r = np.linalg.norm(cal.apply(raw), axis=1)
        # Spread = std of the corrected radii over the fitted radius; noise alone gives 0.3/50 = 0.6 %.
        assert np.std(r) / cal.field_strength_uT < 0.01
        # Uncorrected, the same samples spread by the soft iron's ~10 %.
        r0 = np.linalg.norm(raw - raw.mean(axis=0), axis=1)
        assert np.std(r0) / np.mean(r0) > 0.03

    def test_soft_iron_matrix_matches_up_to_magcal_normalisation(self):
        cal = calibrate_magnetometer(self.raw(n=4000), fit="sym")
        A = _soft_iron()
        A_norm = A / np.cbrt(np.linalg.det(A))  # magcal returns det(A) = 1
        np.testing.assert_allclose(cal.A, A_norm, atol=0.01)
        assert np.linalg.det(cal.A) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(cal.A, cal.A.T, atol=1e-12)
        assert cal.field_strength_uT == pytest.approx(FIELD_UT * np.cbrt(np.linalg.det(A)), rel=0.01)

    def test_eye_fit_is_offset_only(self):
        raw = FIELD_UT * _unit_sphere(1000, np.random.default_rng(3)) + self.b_true
        cal = calibrate_magnetometer(raw, fit="eye")
        assert cal.fit == "eye"
        np.testing.assert_array_equal(cal.A, np.eye(3))
        np.testing.assert_allclose(cal.b, self.b_true, atol=1e-9)
        assert cal.field_strength_uT == pytest.approx(FIELD_UT, abs=1e-9)

    def test_auto_prefers_eye_on_a_sphere(self):
        # No soft iron: diag/sym cannot improve the residual by 10 %, so auto keeps the simpler fit.
        raw = self.raw(A=np.eye(3))
        cal = calibrate_magnetometer(raw)
        assert cal.fit == "eye"
        np.testing.assert_allclose(cal.b, self.b_true, atol=0.5)

    def test_diag_fit(self):
        A = np.diag([1.1, 0.9, 1.0])
        cal = calibrate_magnetometer(self.raw(A=A), fit="diag")
        assert cal.fit == "diag"
        np.testing.assert_allclose(cal.A, A / np.cbrt(np.linalg.det(A)), atol=0.01)
        assert abs(cal.A[0, 1]) + abs(cal.A[0, 2]) + abs(cal.A[1, 2]) == 0.0

    def test_matlab_documentation_example(self):
        # MATLAB magcal doc: ellipsoid centre (-50, 20, 100), semi-axes (30, 20, 50), grid of 21 x 21
        # points; magcal reports expmfs = 31.0723 (the geometric mean of the semi-axes).
        th, ph = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 21), np.linspace(-np.pi, np.pi, 21))
        D = np.column_stack([
            -50 + 30 * (np.cos(th) * np.cos(ph)).ravel(),
            20 + 20 * (np.cos(th) * np.sin(ph)).ravel(),
            100 + 50 * np.sin(th).ravel(),
        ])
        cal = calibrate_magnetometer(D)
        assert cal.field_strength_uT == pytest.approx(31.0723, abs=1e-3)
        np.testing.assert_allclose(cal.b, [-50, 20, 100], atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(cal.apply(D), axis=1), 31.0723, atol=1e-3)


def _ring(n=600, b=(10.0, -5.0, 20.0), tilt_deg=2.0, seed=1, turns=1.0):
    """A phone lying nearly level, turned about the vertical: the samples lie on a ring."""
    rng = np.random.default_rng(seed)
    psi = np.linspace(0, 2 * np.pi * turns, n)
    H, V = 21.7, 55.9  # Melbourne: horizontal 21.7 uT, vertical 55.9 uT upward
    tilt = np.radians(tilt_deg) * np.sin(np.linspace(0, 7, n))
    # device frame: field rotates in x-y; small tilt about x mixes in the vertical part
    bx = -H * np.sin(psi)
    by = H * np.cos(psi) * np.cos(tilt) + V * np.sin(tilt)
    bz = V * np.cos(tilt) - H * np.cos(psi) * np.sin(tilt)
    raw = np.column_stack([bx, by, bz]) + np.asarray(b) + rng.normal(0, NOISE_UT, (n, 3))
    up = np.column_stack([np.zeros(n), np.sin(tilt), np.cos(tilt)])
    return raw, up, psi


class TestRing:
    def test_level_phone_falls_back_to_plane_fit(self):
        raw, _, psi = _ring()
        cal = calibrate_magnetometer(raw)
        assert cal.fit == "plane"
        assert any("ring" in n for n in cal.notes)
        # In-plane offset recovered; the offset along the normal is undetermined and left at 0.
        np.testing.assert_allclose(cal.b[:2], [10.0, -5.0], atol=0.5)
        assert abs(cal.b[2]) < 1.0
        assert np.isfinite(cal.field_strength_uT)

    def test_ring_heading_is_right_after_calibration(self):
        from pdrkit.heading import compass_heading

        raw, up, psi = _ring()
        cal = calibrate_magnetometer(raw, up=up, expected_field_uT=float(np.hypot(21.7, 55.9)))
        heading = compass_heading(cal.apply(raw), up)
        err = np.degrees(np.angle(np.exp(1j * (heading - psi))))
        raw_err = np.degrees(np.angle(np.exp(1j * (compass_heading(raw, up) - psi))))
        # 0.3 uT noise on a 21.7 uT horizontal field: 0.8 deg rms, so 3 deg is about 4 sigma.
        assert np.max(np.abs(err)) < 3.0
        assert np.max(np.abs(raw_err)) > 20.0  # what the uncorrected 11 uT offset does

    def test_expected_field_sets_the_normal_offset(self):
        raw, up, _ = _ring(tilt_deg=0.0)
        cal = calibrate_magnetometer(raw, expected_field_uT=float(np.hypot(21.7, 55.9)), up=up)
        np.testing.assert_allclose(cal.b, [10.0, -5.0, 20.0], atol=0.5)
        assert cal.field_strength_uT == pytest.approx(np.hypot(21.7, 55.9), rel=1e-6)

    def test_half_ring_still_fits_a_short_arc_does_not(self):
        half, _, _ = _ring(turns=0.55)
        assert calibrate_magnetometer(half).fit == "plane"
        arc, _, _ = _ring(turns=0.2)
        cal = calibrate_magnetometer(arc)
        assert cal.fit == "none"
        np.testing.assert_array_equal(cal.b, 0.0)

    def test_a_large_hard_iron_offset_does_not_refuse_a_covered_ring(self):
        # Uncalibrated phone magnetometers carry offsets of 100-300 uT.  The ring's radius was judged
        # against the raw magnitude, offset included: a full ring with a 120 uT offset was "not enough
        # directions" (found by a simulator sweep helper), while the same ring with 100 uT calibrated.
        F = float(np.hypot(21.7, 55.9))
        for b in ((60.0, 80.0, 0.0), (72.0, 96.0, 0.0), (150.0, -200.0, 90.0)):
            raw, up, psi = _ring(b=b)
            cal = calibrate_magnetometer(raw, up=up, expected_field_uT=F)
            assert cal.fit == "plane", cal.notes
            np.testing.assert_allclose(cal.b, b, atol=0.5)

    def test_a_phone_that_hardly_turned_is_still_refused_and_says_why(self):
        arc, up, _ = _ring(turns=0.2, b=(150.0, -200.0, 90.0))
        cal = calibrate_magnetometer(arc, up=up, expected_field_uT=float(np.hypot(21.7, 55.9)))
        assert cal.fit == "none" and any("in-plane coverage" in n for n in cal.notes)

    def test_the_model_vertical_field_picks_the_offset_along_the_vertical(self):
        # An offset along the vertical larger than (and opposite to) the vertical field: of the two
        # offsets that give the expected magnitude the smaller is the wrong one (the dip came out
        # flipped, +68.7 for Melbourne's -68.7 deg); the model's upward component (+55.9 uT) decides.
        F = float(np.hypot(21.7, 55.9))
        raw, up, _ = _ring(b=(12.0, -7.0, -80.0), tilt_deg=0.0)
        cal = calibrate_magnetometer(raw, up=up, expected_field_uT=F, expected_up_uT=55.9)
        np.testing.assert_allclose(cal.b, [12.0, -7.0, -80.0], atol=0.5)
        flipped = calibrate_magnetometer(raw, up=up, expected_field_uT=F)  # without it: the smaller root
        assert flipped.b[2] == pytest.approx(-80.0 + 2 * 55.9, abs=0.5)
        south = calibrate_magnetometer(raw, up=up, expected_field_uT=F, expected_up_uT=-55.9)  # a field pointing down
        assert south.b[2] == pytest.approx(-80.0 + 2 * 55.9, abs=0.5)

    def test_explicit_sym_on_a_ring_says_it_fell_back(self):
        raw, _, _ = _ring()
        cal = calibrate_magnetometer(raw, fit="sym")
        assert cal.fit == "plane"
        assert any("'sym'" in n for n in cal.notes)

    def test_still_phone_gives_no_correction(self):
        rng = np.random.default_rng(5)
        raw = np.array([-0.3, -15.3, 47.3]) + rng.normal(0, 0.5, (500, 3))
        cal = calibrate_magnetometer(raw)
        assert cal.fit == "none" and cal.is_identity
        np.testing.assert_array_equal(cal.apply(raw), raw)


class TestValidation:
    def test_shape(self):
        with pytest.raises(PdrkitError, match="'mag_uT' must have shape"):
            calibrate_magnetometer(np.zeros((100, 2)))

    def test_non_finite(self):
        raw = np.ones((100, 3))
        raw[3, 1] = np.nan
        with pytest.raises(PdrkitError, match="'mag_uT' has 1 rows with non-finite"):
            calibrate_magnetometer(raw)

    def test_too_few(self):
        with pytest.raises(PdrkitError, match="at least 20 samples"):
            calibrate_magnetometer(np.ones((5, 3)))

    def test_fit_name(self):
        with pytest.raises(PdrkitError, match="'fit' must be one of"):
            calibrate_magnetometer(np.random.default_rng(0).normal(size=(50, 3)), fit="full")

    def test_expected_up(self):
        with pytest.raises(PdrkitError, match="'expected_up_uT'"):
            calibrate_magnetometer(np.random.default_rng(0).normal(size=(50, 3)), expected_field_uT=50.0,
                                   expected_up_uT=float("nan"))

    def test_expected_field(self):
        with pytest.raises(PdrkitError, match="'expected_field_uT'"):
            calibrate_magnetometer(np.random.default_rng(0).normal(size=(50, 3)), expected_field_uT=-1)

    def test_up_shape(self):
        with pytest.raises(PdrkitError, match="'up' must be"):
            calibrate_magnetometer(np.random.default_rng(0).normal(size=(50, 3)), up=np.ones((10, 3)))

    def test_apply_shape(self):
        with pytest.raises(PdrkitError, match="'mag_uT' must have shape"):
            MagneticCalibration.identity().apply(np.ones((4, 2)))


def test_dict_round_trip():
    raw = TestSyntheticSphere().raw(n=500)
    cal = calibrate_magnetometer(raw)
    back = MagneticCalibration.from_dict(cal.to_dict())
    np.testing.assert_allclose(back.apply(raw), cal.apply(raw), atol=1e-5)
    assert back.fit == cal.fit


class TestCorpus:
    """Real recordings: Neva-Y's calibration rotations, rings on a table, a still phone."""

    def _mag(self, rel):
        from pdrkit.io import read

        return read(corpus_path(rel)).magnetometer.values

    def test_figure_eight_calibration_recording_gets_a_3d_fit(self):
        cal = calibrate_magnetometer(self._mag("matlab-mobile/neva-y/magcal.mat"))
        assert cal.fit in ("eye", "diag", "sym")
        assert cal.residual < 0.05  # the rotations explain the field to 5 %; uncorrected it is 0.3
        assert 35.0 < cal.field_strength_uT < 65.0  # Earth's field: 25-65 uT

    def test_calibrate_mag_recording_is_a_ring(self):
        # Despite its name, this recording turns the phone in one plane only.
        cal = calibrate_magnetometer(self._mag("matlab-mobile/neva-y/calibrate-mag.mat"))
        assert cal.fit == "plane"

    def test_turns_on_a_table_are_a_ring(self):
        cal = calibrate_magnetometer(self._mag("matlab-mobile/neva-y/heading_north.mat"))
        assert cal.fit == "plane"

    def test_still_phone_is_not_calibrated(self):
        cal = calibrate_magnetometer(self._mag("matlab-mobile/neva-y/mag-cov.mat"))
        assert cal.fit == "none"

    def test_indoor_walk_with_distorted_field_does_not_get_a_3d_fit(self):
        # kitchenwalk spreads in 3-D (coverage 0.37) but a sphere explains it to only 15 %.
        cal = calibrate_magnetometer(self._mag("matlab-mobile/neva-y/kitchenwalk.mat"))
        assert cal.fit in ("plane", "none")
        assert any("distorted" in n for n in cal.notes)


def test_docstring_examples():
    import doctest

    import pdrkit.geomag
    import pdrkit.magnetometer

    for mod in (pdrkit.magnetometer, pdrkit.geomag):
        res = doctest.testmod(mod, extraglobs={"np": np})
        assert res.attempted > 0 and res.failed == 0


# ---------------------------------------------------------------------------------------------
# The gyroscope-aided offset (found by a simulator sweep helper: an out-and-back walk's field lies in
# two clusters on the ring, no circle is fitted through them, and the raw field, 14 uT off, was
# taken for north: 40 deg off, labelled true)
# ---------------------------------------------------------------------------------------------
def _legs(headings_deg, b=(12.0, -7.0, 4.0), per_leg=400, rate=50.0, seed=2, disturbance_uT=0.0):
    """A level phone walked along legs of the given headings (clockwise), Melbourne's field; the
    gyroscope's heading is the truth plus a constant (it starts anywhere)."""
    rng = np.random.default_rng(seed)
    H, V = 21.7, 55.9
    psi = np.radians(np.repeat(np.asarray(headings_deg, float), per_leg)) + rng.normal(0, 0.01, per_leg * len(headings_deg))
    # a level phone turned clockwise by psi sees north rotated anticlockwise: device x, y
    raw = np.column_stack([-H * np.sin(psi), H * np.cos(psi), np.full(psi.size, V)]) + np.asarray(b)
    raw += rng.normal(0, NOISE_UT, raw.shape)
    if disturbance_uT:
        raw[:, :2] += disturbance_uT * np.sin(np.arange(psi.size)[:, None] / np.array([37.0, 53.0]))
    up = np.tile([0.0, 0.0, 1.0], (psi.size, 1))
    return raw, up, psi + 0.7, np.arange(psi.size) / rate


class TestGyroscopeAided:
    F, UP = float(np.hypot(21.7, 55.9)), 55.9

    @pytest.mark.parametrize("headings", [(0, 180), (30, 210, 30), (0, 60, 120, 60), (90, 180, 270)])
    def test_recovers_the_offset_where_the_ring_fit_cannot(self, headings):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, t = _legs(headings)
        ring = calibrate_magnetometer(raw, up=up, expected_field_uT=self.F)
        assert ring.fit == "none" or len(headings) > 2  # two or four legs: no ring
        cal = calibrate_with_gyroscope(raw, up, psi, t_s=t, expected_field_uT=self.F, expected_up_uT=self.UP)
        assert cal.fit == "gyro", cal.notes
        np.testing.assert_allclose(cal.b, [12.0, -7.0, 4.0], atol=0.6)
        assert cal.field_strength_uT == pytest.approx(self.F, rel=1e-6)

    def test_one_heading_is_refused(self):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, t = _legs((45,))
        cal = calibrate_with_gyroscope(raw, up, psi, t_s=t, expected_field_uT=self.F, expected_up_uT=self.UP)
        assert cal.fit == "none" and "narrow range" in cal.notes[0]

    def test_a_field_that_does_not_follow_the_turns_is_refused(self):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, t = _legs((0, 180), disturbance_uT=8.0)  # a building's field: it changes as the phone moves
        cal = calibrate_with_gyroscope(raw, up, psi, t_s=t, expected_field_uT=self.F, expected_up_uT=self.UP)
        assert cal.fit == "none" and cal.notes[0].startswith("gyroscope-aided offset not fitted")

    def test_a_phone_whose_tilt_changes_is_refused(self):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, t = _legs((0, 180))
        tilt = np.radians(np.linspace(0.0, 80.0, psi.size))  # pocketed as it goes: up swings towards device y
        up = np.column_stack([np.zeros(psi.size), np.sin(tilt), np.cos(tilt)])
        cal = calibrate_with_gyroscope(raw, up, psi, t_s=t, expected_field_uT=self.F, expected_up_uT=self.UP)
        assert cal.fit == "none" and "tilt changes too much" in cal.notes[0]

    def test_a_wrong_sign_of_turn_is_not_fitted(self):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, t = _legs((0, 90, 180, 270, 90))
        cal = calibrate_with_gyroscope(raw, up, -psi, t_s=t, expected_field_uT=self.F, expected_up_uT=self.UP)
        assert cal.fit == "none"  # headings turning the other way do not explain the field

    def test_shapes(self):
        from pdrkit.magnetometer import calibrate_with_gyroscope

        raw, up, psi, _ = _legs((0, 180))
        with pytest.raises(PdrkitError, match="'heading_rad'"):
            calibrate_with_gyroscope(raw, up, psi[:-1])


@pytest.mark.parametrize("turn_deg", [180.0, 20.0])
def test_an_out_and_back_walk_gets_north_from_the_gyroscope_aided_offset(tmp_path, turn_deg):
    import pdrkit
    from pdrkit import simulate as sim

    walk = sim.simulate_walk(sim.WalkSettings(duration_s=120.0, rate_hz=50.0, turn_deg=turn_deg, seed=1))
    res = pdrkit.run(pdrkit.read(sim.write_simulation(walk, tmp_path / "walk")))
    assert res.heading.mag_calibration.fit == "gyro"
    # (the offset along the vertical follows the model's 59.9 uT where the simulator's field is 58 uT)
    np.testing.assert_allclose(res.heading.mag_calibration.b, [12.0, -7.0, 4.0], atol=2.5)
    truth = np.interp(res.heading.t_s, walk.t_s, np.unwrap(walk.heading_rad))
    err = np.degrees(np.angle(np.exp(1j * (res.heading.fused_rad - truth))))
    # the simulator's declination (11.5 deg) is the model's within about 0.5 deg
    assert np.median(np.abs(err)) < 3.0  # was about 40 deg: the raw field, 14 uT off, taken for north


def test_a_straight_walk_says_its_north_is_the_raw_field(tmp_path):
    import pdrkit
    from pdrkit import simulate as sim

    walk = sim.simulate_walk(sim.WalkSettings(duration_s=60.0, rate_hz=50.0, leg_s=1000.0, seed=1))
    res = pdrkit.run(pdrkit.read(sim.write_simulation(walk, tmp_path / "walk")))
    assert res.heading.mag_calibration.fit == "none"  # a constant offset is not observable on one heading
    assert any("north is the raw field's" in n for n in res.heading.notes)
