"""pdrkit._dsp (numpy-only) against scipy.signal, its reference.

Tolerances: the Butterworth design, the Hann window and the peak finder reproduce scipy's operations
in the same order, so they are compared exactly (peaks, bases) or to 1e-13 (coefficients, a few
ulps).  The IIR filters use an exact reformulation (block solutions of first-order recurrences)
instead of scipy's sample-by-sample recursion, so the two differ by rounding only; the target is
``1e-9 * max|x|`` (measured: about 1e-12 on 360,000-sample signals).  resample_poly_up sums the same
products in another order: 1e-12 * max|x|.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from conftest import REPO, corpus_path
from pdrkit import _dsp
from pdrkit.errors import PdrkitError

#: Butterworth coefficients: same operations as scipy, a few ulps at most.
COEF_ATOL = 1e-13
#: IIR filter outputs, relative to max|x|: rounding of two different exact algorithms.
FILTER_RTOL = 1e-9
#: Polyphase resampling vs scipy's upfirdn, relative to max|x|.
RESAMPLE_RTOL = 1e-12


def walk_signal(n, rate_hz, seed):
    """Real-data-like: a step-rate sinusoid with drifting amplitude and offset, plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    drift = np.cumsum(rng.normal(size=n)) * 0.01
    amp = 1.0 + 0.5 * np.sin(2 * np.pi * t / 37.0)
    return 9.81 + drift + amp * np.sin(2 * np.pi * 1.8 * t) + 0.3 * rng.normal(size=n)


def assert_filter_close(mine, ref, x):
    scale = max(float(np.max(np.abs(x))), 1.0)
    assert mine.shape == ref.shape
    err = float(np.max(np.abs(mine - ref))) if ref.size else 0.0
    assert err <= FILTER_RTOL * scale, f"max |diff| = {err:.3g} > {FILTER_RTOL:g} * {scale:.3g}"


def assert_peaks_equal(x, **kw):
    ref, ref_props = signal.find_peaks(x, **kw)
    got, props = _dsp.find_peaks(x, **kw)
    np.testing.assert_array_equal(got, ref)
    assert got.dtype == ref.dtype
    assert set(props) == set(ref_props)
    for key in ref_props:
        np.testing.assert_array_equal(props[key], ref_props[key], err_msg=key)
        assert props[key].dtype == ref_props[key].dtype, key


# ----------------------------------------------------------------------------------------------
# Butterworth design
# ----------------------------------------------------------------------------------------------


class TestButterSos:
    @pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
    @pytest.mark.parametrize("wn", [0.003, 0.01, 0.1, 0.5, 0.9, 0.99])
    def test_lowpass_matches_scipy(self, order, wn):
        ref = signal.butter(order, wn, output="sos")
        np.testing.assert_allclose(_dsp.butter_sos_wn(order, wn), ref, rtol=0, atol=COEF_ATOL)

    @pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
    @pytest.mark.parametrize(
        "band", [(0.003, 0.04), (0.003, 0.9), (0.1, 0.2), (0.3, 0.315), (0.01, 0.5), (0.5, 0.95), (0.05, 0.3)]
    )
    def test_bandpass_matches_scipy(self, order, band):
        ref = signal.butter(order, list(band), btype="bandpass", output="sos")
        np.testing.assert_allclose(_dsp.butter_sos_wn(order, band, "bandpass"), ref, rtol=0, atol=COEF_ATOL)

    @pytest.mark.parametrize(
        "order, cutoff, rate, btype",
        [(2, 0.5, 100.0, "lowpass"), (2, (1.2, 4.0), 100.0, "bandpass"), (3, 0.3, 200.0, "low"),
         (2, (0.3, 90.0), 200.0, "band"), (4, 45.0, 100.0, "lowpass")],
    )
    def test_hz_interface_matches_scipy_fs(self, order, cutoff, rate, btype):
        ref = signal.butter(order, cutoff, btype=btype, fs=rate, output="sos")
        np.testing.assert_allclose(_dsp.butter_sos(order, cutoff, rate, btype), ref, rtol=0, atol=COEF_ATOL)

    @pytest.mark.parametrize(
        "args, match",
        [((0, 1.0, 100.0), "order"), ((2.5, 1.0, 100.0), "order"), ((2, 1.0, -1.0), "rate_hz"),
         ((2, 1.0, float("nan")), "rate_hz"), ((2, 50.0, 100.0), "cutoff_hz"), ((2, 0.0, 100.0), "cutoff_hz"),
         ((2, (1.0, 2.0), 100.0), "one cutoff"), ((2, 1.0, 100.0, "highpass"), "btype"),
         ((2, (4.0, 1.0), 100.0, "bandpass"), "low edge"), ((2, 1.0, 100.0, "bandpass"), "pair"),
         ((2, "x", 100.0), "cutoff_hz")],
    )
    def test_bad_arguments_name_the_parameter(self, args, match):
        with pytest.raises(PdrkitError, match=match):
            _dsp.butter_sos(*args)


# ----------------------------------------------------------------------------------------------
# IIR filtering
# ----------------------------------------------------------------------------------------------

#: Sections not produced by butter, for the other recurrence paths: two distinct real poles,
#: a repeated real pole, negative poles, a conjugate pair too close to the real axis for partial
#: fractions (cascade), a single real pole, an FIR-only section.
ODD_SOS = {
    "real_distinct": [[0.2, 0.1, -0.05, 1.0, -1.4, 0.45]],
    "real_repeated": [[0.3, -0.2, 0.1, 1.0, -1.9, 0.9025]],
    "negative_poles": [[1.0, 0.5, 0.25, 1.0, 1.1, 0.28]],
    "near_real_pair": [[0.01, 0.0, -0.01, 1.0, -1.998, 0.998001 + 1e-9]],
    "single_pole": [[0.5, -0.3, 0.0, 1.0, -0.8, 0.0]],
    "fir": [[0.25, 0.5, 0.25, 1.0, 0.0, 0.0]],
    "mixed": [[0.1, 0.2, 0.1, 1.0, -1.2, 0.5], [1.0, -1.0, 0.0, 1.0, -0.5, 0.0], [1.0, 0.0, -1.0, 1.0, 0.3, 0.2]],
}


class TestSosfiltfilt:
    N = 360_000

    @pytest.mark.parametrize(
        "order, wn, btype",
        [(2, [0.3 / 100, 4 / 100], "bandpass"), (2, [1.2 / 50, 4 / 50], "bandpass"), (2, 0.3 / 100, "lowpass"),
         (4, 0.9, "lowpass"), (2, [0.3 / 100, 0.9], "bandpass"), (3, [0.3 / 100, 0.315 / 100], "bandpass"),
         (1, 0.01, "lowpass"), (1, [0.01, 0.2], "bandpass"), (3, 0.2, "lowpass"), (4, [0.3 / 100, 0.9], "bandpass")],
    )
    def test_long_signals_match_scipy(self, order, wn, btype):
        # 0.3 Hz at 200 Hz up to 0.9 x Nyquist, one hour at 100 Hz
        x = walk_signal(self.N, 100.0, seed=order)
        sos = signal.butter(order, wn, btype=btype, output="sos")
        for padlen in (None, 600):
            assert_filter_close(_dsp.sosfiltfilt(sos, x, padlen=padlen), signal.sosfiltfilt(sos, x, padlen=padlen), x)

    def test_2d_along_axis_0_and_last(self):
        x = np.column_stack([walk_signal(50_000, 100.0, s) for s in range(3)])
        sos = signal.butter(2, 0.5 / 50, output="sos")
        ref = signal.sosfiltfilt(sos, x, axis=0, padlen=600)
        assert_filter_close(_dsp.sosfiltfilt(sos, x, axis=0, padlen=600), ref, x)
        assert_filter_close(_dsp.sosfiltfilt(sos, x.T, axis=-1, padlen=600), ref.T, x)
        assert_filter_close(_dsp.sosfiltfilt(sos, x.T, padlen=600), ref.T, x)

    @pytest.mark.parametrize("seed", range(40))
    def test_short_signals_and_padlen_near_length(self, seed):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 60))
        x = rng.normal(size=n) * 10 ** rng.uniform(-2, 3)
        order = int(rng.integers(1, 5))
        if seed % 2:
            sos = signal.butter(order, float(rng.uniform(0.01, 0.95)), output="sos")
        else:
            lo = float(rng.uniform(0.005, 0.5))
            sos = signal.butter(order, [lo, float(rng.uniform(lo * 1.05, 0.97))], btype="bandpass", output="sos")
        for padlen in {0, n - 1, max(n - 2, 0), n // 2}:
            assert_filter_close(_dsp.sosfiltfilt(sos, x, padlen=padlen), signal.sosfiltfilt(sos, x, padlen=padlen), x)
        if n > 3 * (2 * sos.shape[0] + 1):
            assert_filter_close(_dsp.sosfiltfilt(sos, x), signal.sosfiltfilt(sos, x), x)

    @pytest.mark.parametrize("name", sorted(ODD_SOS))
    def test_other_section_kinds(self, name):
        sos = np.array(ODD_SOS[name])
        x = walk_signal(40_000, 100.0, seed=7)
        assert_filter_close(_dsp.sosfiltfilt(sos, x), signal.sosfiltfilt(sos, x), x)
        x2 = np.column_stack([x, -x[::-1]])
        assert_filter_close(_dsp.sosfiltfilt(sos, x2, axis=0, padlen=50), signal.sosfiltfilt(sos, x2, axis=0, padlen=50), x2)

    def test_too_short_signal_and_bad_padlen(self):
        sos = signal.butter(2, 0.1, output="sos")
        with pytest.raises(PdrkitError, match="padlen"):
            _dsp.sosfiltfilt(sos, np.ones(9))  # default padlen 9
        with pytest.raises(PdrkitError, match="padlen"):
            _dsp.sosfiltfilt(sos, np.ones(10), padlen=-1)
        with pytest.raises(PdrkitError, match="sos"):
            _dsp.sosfiltfilt(np.ones((2, 5)), np.ones(100))
        with pytest.raises(PdrkitError, match="axis"):
            _dsp.sosfiltfilt(sos, np.ones((100, 3)), axis=2)

    @settings(max_examples=60, deadline=None)
    @given(
        order=st.integers(1, 4),
        lo=st.floats(0.002, 0.6),
        width=st.floats(1.05, 20.0),
        n=st.integers(30, 3000),
        seed=st.integers(0, 2**32 - 1),
        band=st.booleans(),
    )
    def test_property_random_butterworth(self, order, lo, width, n, seed, band):
        hi = min(lo * width, 0.98)
        if band and hi <= lo * 1.01:
            return
        sos = signal.butter(order, [lo, hi] if band else lo, btype="bandpass" if band else "lowpass", output="sos")
        x = np.random.default_rng(seed).normal(size=n).cumsum()
        padlen = min(3 * int(2 / lo), n - 1)
        assert_filter_close(_dsp.sosfiltfilt(sos, x, padlen=padlen), signal.sosfiltfilt(sos, x, padlen=padlen), x)


class TestSosfilt:
    @pytest.mark.parametrize("name", sorted(ODD_SOS) + ["butter_band", "butter_low3"])
    @pytest.mark.parametrize("n", [1, 2, 3, 17, 5000, 70_000])
    def test_with_and_without_initial_state(self, name, n):
        if name == "butter_band":
            sos = signal.butter(2, [0.01, 0.08], btype="bandpass", output="sos")
        elif name == "butter_low3":
            sos = signal.butter(3, 0.02, output="sos")
        else:
            sos = np.array(ODD_SOS[name])
        rng = np.random.default_rng(n)
        x = rng.normal(size=(2, n)).cumsum(axis=1)
        assert_filter_close(_dsp.sosfilt(sos, x), signal.sosfilt(sos, x), x)
        zi = rng.normal(size=(sos.shape[0], 2, 2)) * 5
        y_ref, zf_ref = signal.sosfilt(sos, x, zi=zi)
        y, zf = _dsp.sosfilt(sos, x, zi=zi)
        assert_filter_close(y, y_ref, x)
        assert_filter_close(zf, zf_ref, x)
        # along axis 0
        y_ref, zf_ref = signal.sosfilt(sos, x.T, axis=0, zi=zi.transpose(0, 2, 1))
        y, zf = _dsp.sosfilt(sos, x.T, axis=0, zi=zi.transpose(0, 2, 1))
        assert_filter_close(y, y_ref, x)
        assert_filter_close(zf, zf_ref, x)

    def test_zi_matches_scipy(self):
        for sos in [signal.butter(4, [0.01, 0.3], btype="bandpass", output="sos"),
                    signal.butter(3, 0.05, output="sos"), *map(np.array, ODD_SOS.values())]:
            np.testing.assert_allclose(_dsp.sosfilt_zi(sos), signal.sosfilt_zi(sos), rtol=1e-13, atol=1e-13)

    @pytest.mark.parametrize("radius, angle", [(0.99995, 0.0), (0.99995, 0.01), (0.9999, 2.5)])
    def test_impulse_response_is_exact_far_out(self, radius, angle):
        # no truncation: a slow pole's response is right after 2 x 10^5 samples (several blocks);
        # compared relative to the envelope radius^k, since an oscillating response crosses zero
        p = radius * np.exp(1j * angle)
        sos = np.array([[1.0, 0.0, 0.0, 1.0, -2 * p.real, abs(p) ** 2]]) if angle else \
            np.array([[1.0, 0.0, 0.0, 1.0, -radius, 0.0]])
        x = np.zeros(200_000)
        x[0] = 1.0
        ref = signal.sosfilt(sos, x)
        got = _dsp.sosfilt(sos, x)
        envelope = radius ** np.arange(x.size) / max(np.sin(angle), 1.0 if angle == 0 else np.sin(angle))
        assert np.all(np.abs(got - ref) <= 1e-9 * envelope)
        assert abs(ref[-1]) > 1e-6 * envelope[-1] or angle  # the tail is not zero


# ----------------------------------------------------------------------------------------------
# Peaks
# ----------------------------------------------------------------------------------------------

PEAK_KWARGS = [
    {}, {"distance": 1}, {"distance": 3}, {"distance": 7.5}, {"prominence": 0.5}, {"prominence": 0.0},
    {"distance": 5, "prominence": 0.2}, {"height": 0.1}, {"height": (None, 0.5)},
    {"height": 0.0, "distance": 2.5, "prominence": (0.1, 2.0)}, {"prominence": (None, 1.0)},
]


def quantised_signal(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 300))
    kind = seed % 5
    if kind == 0:
        return rng.normal(size=n)
    if kind == 1:
        return np.round(rng.normal(size=n), 1)
    if kind == 2:
        return rng.integers(0, 4, size=n).astype(float)
    if kind == 3:
        return np.round(np.sin(np.arange(n) * 0.3) + 0.3 * rng.normal(size=n), 1)
    return np.repeat(rng.integers(0, 3, size=n // 3 + 1), rng.integers(1, 5, size=n // 3 + 1)).astype(float)


class TestFindPeaks:
    @pytest.mark.parametrize("seed", range(150))
    def test_random_and_quantised_signals(self, seed):
        x = quantised_signal(seed)
        for kw in PEAK_KWARGS:
            assert_peaks_equal(x, **kw)

    @pytest.mark.parametrize(
        "x",
        [[], [1.0], [1.0, 2.0], [2.0, 1.0], [0, 1, 0], [1, 1, 1], [0, 1, 1], [1, 1, 0], [0, 1, 1, 0],
         [0, 1, 1, 1, 0], [0, 2, 0, 2, 0], [0, 2, 2, 0, 2, 2, 0], [3, 0, 1, 0, 3], [0, 1, 0, 1, 2, 1, 0, 5],
         [5, 0, 1, 0, 1, 0], [0, 1, 2, 2, 1, 2, 2, 1, 0], [1, 3, 3, 3, 1, 3, 1], [2, 0, 2, 0, 2]],
    )
    def test_edge_cases(self, x):
        x = np.asarray(x, dtype=float)
        for kw in PEAK_KWARGS:
            assert_peaks_equal(x, **kw)

    def test_long_band_passed_walk(self):
        x = signal.sosfiltfilt(signal.butter(2, [1.2 / 50, 4 / 50], "bandpass", output="sos"), walk_signal(360_000, 100.0, 3))
        assert_peaks_equal(x, distance=25, prominence=0.3)
        assert_peaks_equal(x, height=0.5)
        assert_peaks_equal(-x, height=0.5)
        assert_peaks_equal(np.round(x, 2), distance=30, prominence=0.1)
        noisy = np.random.default_rng(1).normal(size=100_000)  # ~1/3 of samples are maxima
        assert_peaks_equal(noisy, distance=4, prominence=1.0)
        assert_peaks_equal(noisy, prominence=0.0)

    @settings(max_examples=200, deadline=None)
    @given(
        x=st.lists(st.integers(-3, 3), min_size=0, max_size=80),
        distance=st.one_of(st.none(), st.floats(1.0, 12.0)),
        prominence=st.one_of(st.none(), st.sampled_from([0.0, 0.5, 1.0, 2.5])),
        height=st.one_of(st.none(), st.sampled_from([-1.0, 0.0, 1.0])),
    )
    def test_property_ties_everywhere(self, x, distance, prominence, height):
        assert_peaks_equal(np.asarray(x, dtype=float), distance=distance, prominence=prominence, height=height)

    def test_bad_arguments(self):
        with pytest.raises(PdrkitError, match="distance"):
            _dsp.find_peaks(np.arange(10.0), distance=0.5)
        with pytest.raises(PdrkitError, match="1-D"):
            _dsp.find_peaks(np.ones((3, 3)))
        with pytest.raises(PdrkitError, match="finite"):
            _dsp.find_peaks(np.array([0.0, np.nan, 0.0]))


# ----------------------------------------------------------------------------------------------
# Window and resampling
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [*range(1, 40), 64, 255, 256, 1000, 4096])
def test_hann_periodic_matches_get_window(n):
    np.testing.assert_allclose(_dsp.hann_periodic(n), signal.get_window("hann", n), rtol=0, atol=1e-15)


def test_hann_periodic_rejects_bad_length():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(PdrkitError, match="'n'"):
            _dsp.hann_periodic(bad)


@pytest.mark.parametrize("up", [1, 2, 3, 4, 5, 7, 10])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 21, 100, 1001, 50_000])
def test_resample_poly_up_matches_scipy(up, n):
    x = walk_signal(n, 100.0, seed=up)
    ref = signal.resample_poly(x, up, 1)
    got = _dsp.resample_poly_up(x, up)
    assert got.shape == ref.shape
    assert float(np.max(np.abs(got - ref))) <= RESAMPLE_RTOL * float(np.max(np.abs(x)))


def test_resample_poly_up_rejects_bad_factor():
    for bad in (0, 1.5, -2):
        with pytest.raises(PdrkitError, match="'up'"):
            _dsp.resample_poly_up(np.ones(10), bad)


# ----------------------------------------------------------------------------------------------
# Real recordings and the import itself
# ----------------------------------------------------------------------------------------------

CORPUS_FILES = [
    "oxford-step/validation/user1_hand_1506421989895.csv",
    "oxford-step/validation/user2_bag_1506422838474.csv",
    "hcu-hamburg/EightExperiment",
    "seed/uni47steps_run2.mat",
]


@pytest.mark.parametrize("rel", CORPUS_FILES)
def test_corpus_step_band_and_peaks_match_scipy(rel):
    from pdrkit.io import read

    acc = read(corpus_path(rel)).accelerometer
    t = acc.t_s
    rate = min(1.0 / float(np.median(np.diff(t))), 100.0)
    grid = t[0] + np.arange(int((t[-1] - t[0]) * rate) + 1) / rate
    mag = np.interp(grid, t, np.linalg.norm(acc.values, axis=1))
    nyq = 0.5 * rate
    sos = _dsp.butter_sos(2, (1.2, 4.0), rate, "bandpass")
    np.testing.assert_allclose(sos, signal.butter(2, [1.2 / nyq, 4.0 / nyq], btype="bandpass", output="sos"),
                               rtol=0, atol=COEF_ATOL)
    pad = min(3 * int(rate / 1.2), mag.size - 1)
    ref = signal.sosfiltfilt(sos, mag, padlen=pad)
    got = _dsp.sosfiltfilt(sos, mag, padlen=pad)
    assert_filter_close(got, ref, mag)
    dist = int(0.6 * rate / 2.0)
    ref_peaks, ref_props = signal.find_peaks(ref, distance=dist, prominence=0.3)
    assert ref_peaks.size > 10  # a walk: the test is not vacuous
    assert_peaks_equal(ref, distance=dist, prominence=0.3)
    # end to end (our filter, then our peaks) gives scipy's steps
    peaks, props = _dsp.find_peaks(got, distance=dist, prominence=0.3)
    np.testing.assert_array_equal(peaks, ref_peaks)
    np.testing.assert_array_equal(props["left_bases"], ref_props["left_bases"])
    np.testing.assert_array_equal(props["right_bases"], ref_props["right_bases"])


def test_import_pulls_in_no_scipy():
    code = "import sys, pdrkit._dsp; print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(REPO / "src"), "PATH": ""})
    assert out.stdout.strip() == "[]"
