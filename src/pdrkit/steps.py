"""Pedometer: steps from the accelerometer magnitude.

The seed's method, done at the recording's real rate: the magnitude of the specific force is resampled
onto a uniform grid (by time, never by assumed rate), band-passed around the dominant walking
frequency, and each step is a peak of the filtered signal (the toe strike, push-off) preceded by a
trough (the heel strike).  Peaks must be prominent relative to the walking amplitude, spaced by a
plausible step period, and part of a sequence of rhythmic steps, so a still phone or a single jolt
gives no steps.  Steps count only while the phone's tilt is steady; a bout that is both much weaker
than the recording's walking and irregular (handling the phone or a bag before and after a walk) is
dropped; a run of a few steps too short to count alone is kept when it goes on from a bout after
a pause, at its rhythm and strength; each bout may gain one gentler first and last step, no quicker
than the gait.

:func:`detect_steps_linear` applies the same rules to linear acceleration (no gravity), along the
gait's principal axis.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ._dsp import butter_sos_wn, find_peaks, hann_periodic, sosfiltfilt
from .arrays import finite_rows, interp_columns, is_finite_real, moving_mean_zero_padded
from .errors import PdrkitError
from .bounds import grid_length

__all__ = ["StepSettings", "StepDetection", "detect_steps", "detect_steps_linear", "dominant_step_frequency"]

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class StepSettings:
    """Tuning of the pedometer, in physical units.

    Parameters
    ----------
    min_step_hz, max_step_hz : float
        Range of step frequencies considered, Hz (0.6 Hz: very slow walk; 3.6 Hz: sprint).
    band_low_factor, band_high_factor : float
        The band-pass keeps ``[f0 * low, f0 * high]`` around the dominant step frequency ``f0``.
    min_period_factor : float
        Two steps are at least ``min_period_factor / f0`` seconds apart.
    min_prominence_mps2 : float
        A step's peak must rise at least this much above its neighbouring troughs, m/s^2.  A phone at
        rest shows ~0.02 m/s^2 of noise; the gentlest walk in hand ~0.5 m/s^2.
    relative_prominence : float
        ... and at least this fraction of the typical (median) prominence of the recording's peaks.
    activity_threshold_mps2 : float
        Standard deviation of the raw magnitude over ``activity_window_s`` below which the phone is
        taken as not walking.
    activity_window_s : float
        Window of that standard deviation, s.
    max_gap_factor : float
        Peaks further apart than ``max_gap_factor`` times the typical step period break a sequence.
    min_sequence : int
        Fewest consecutive steps that count as walking.
    max_interval_cv : float
        A bout's step intervals must have a coefficient of variation at most this (walking is
        rhythmic; handling a phone is not) ...
    max_interval_robust_cv : float
        ... or a robust one (1.4826 MAD / median) at most this: a walk where a few intervals are
        doubled (a weak step missed, a brief hesitation) is still rhythmic.
    reference_neighbours : int
        A candidate's prominence is compared with the 80th percentile over this many candidates on
        each side (so a gentle stretch of a walk is judged against itself).
    edge_prominence : float
        A bout's first/last step may be this weak relative to its neighbours (see ``_extend_bouts``).
    edge_gap_range : tuple of float
        ... and must lie this many step periods from the bout (a step from rest, or coming to a
        stop, is no quicker than the gait: a peak closer than 0.85 periods is a jolt of the phone).
    max_tilt_rate_degps : float
        Steps count only where the phone's tilt changes slower than this on average over 2 s, deg/s
        (walking keeps the phone's mean attitude; waving it to calibrate the magnetometer does not).
    tilt_rhythm_tolerance, tilt_min_run : float, int
        Where the tilt test fails next to a bout, strong peaks still count while they keep the
        bout's rhythm (each within this fraction of its median step interval of the last), if at
        least ``tilt_min_run`` of them follow on: walking on while putting the phone away.
    weak_bout_fraction, weak_bout_max_cv : float
        A bout whose typical prominence is under ``weak_bout_fraction`` of the recording's typical
        step must be steadier than the general rule: step-interval coefficient of variation at most
        ``weak_bout_max_cv`` (handling a phone or a bag before and after a walk is weak and
        irregular, ~0.3; gentle walks in hand and pocket stay under 0.2).
    max_rate_hz : float
        The magnitude is resampled to at most this rate (higher rates carry no gait information).
    short_bout_min, short_bout_max_pause_s, short_bout_prominence : int, float, float
        A run of ``short_bout_min`` to ``min_sequence - 1`` strong peaks counts when it follows or
        precedes a bout of at least 3 steps across a pause of at most ``short_bout_max_pause_s``
        (s), each of its step intervals within ``tilt_rhythm_tolerance`` of the bout's median one,
        its median prominence at least ``short_bout_prominence`` of the bout's, and the phone's
        tilt steady through the pause: a few steps on after stopping at a door or a crossing
        (alone, such a run is not told from handling).  Not applied by
        :func:`detect_steps_linear`, which has no tilt to check.
    """

    min_step_hz: float = 0.6
    max_step_hz: float = 3.6
    band_low_factor: float = 0.5
    band_high_factor: float = 2.0
    min_period_factor: float = 0.55
    min_prominence_mps2: float = 0.25
    relative_prominence: float = 0.25
    activity_threshold_mps2: float = 0.15
    activity_window_s: float = 1.0
    max_gap_factor: float = 2.5
    min_sequence: int = 5
    max_interval_cv: float = 0.35
    max_interval_robust_cv: float = 0.15
    reference_neighbours: int = 8
    edge_prominence: float = 0.2
    max_tilt_rate_degps: float = 35.0
    edge_gap_range: tuple = (0.85, 1.6)
    tilt_rhythm_tolerance: float = 0.25
    tilt_min_run: int = 2
    weak_bout_fraction: float = 0.3
    weak_bout_max_cv: float = 0.2
    max_rate_hz: float = 100.0
    short_bout_min: int = 3
    short_bout_max_pause_s: float = 10.0
    short_bout_prominence: float = 0.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "edge_gap_range":
                ok = isinstance(v, (tuple, list)) and len(v) == 2 and all(np.isfinite(x) for x in v) and 0 < v[0] < v[1]
                if not ok:
                    raise PdrkitError(f"StepSettings: 'edge_gap_range' must be (low, high) with 0 < low < high; got {v!r}")
                continue
            if not (is_finite_real(v) and v >= 0):
                raise PdrkitError(f"StepSettings: {f.name!r} must be a finite number >= 0; got {v!r}")
        if not 0 < self.min_step_hz < self.max_step_hz:
            raise PdrkitError(f"StepSettings: 'min_step_hz' must be positive and under 'max_step_hz'; got "
                              f"{self.min_step_hz!r} and {self.max_step_hz!r}")


@dataclass(frozen=True)
class StepDetection:
    """Result of :func:`detect_steps`.

    Attributes
    ----------
    t_s : ndarray, shape (n_steps,)
        Time of each step (its toe strike, the peak), s.
    toe_t_s, heel_t_s : ndarray, shape (n_steps,)
        Toe strike (peak) and heel strike (the trough before it) times, s.
    duration_s : ndarray, shape (n_steps,)
        Each step's duration: time since the previous step's toe strike (the first step gets the
        median duration of its sequence), s.
    peak_mps2 : ndarray, shape (n_steps,)
        Filtered magnitude at the toe strike, m/s^2.
    amplitude_mps2 : ndarray, shape (n_steps,)
        Peak minus the heel-strike trough, m/s^2.
    step_frequency_hz : float
        Dominant step frequency used for the band-pass, Hz (nan when no activity was found to
        estimate it; it is kept when no peak then passed the step tests, and ``pdrkit run`` reports
        it only when there are steps).
    signal_t_s, signal_mps2 : ndarray, shape (m,)
        The band-passed magnitude on its uniform grid (for figures; empty in a
        :func:`pdrkit.pipeline.run` result computed with ``keep_step_signals=False``, as are
        ``raw_mps2``'s).
    raw_mps2 : ndarray, shape (m,)
        The resampled magnitude minus gravity, same grid.
    toe_idx, heel_idx : ndarray of int, shape (n_steps,)
        Indices of the strikes into ``signal_t_s``.
    rate_hz : float
        Rate of the uniform grid, Hz.
    """

    t_s: np.ndarray
    toe_t_s: np.ndarray
    heel_t_s: np.ndarray
    duration_s: np.ndarray
    peak_mps2: np.ndarray
    amplitude_mps2: np.ndarray
    step_frequency_hz: float
    signal_t_s: np.ndarray
    signal_mps2: np.ndarray
    raw_mps2: np.ndarray
    toe_idx: np.ndarray
    heel_idx: np.ndarray
    rate_hz: float

    @property
    def count(self) -> int:
        return int(self.t_s.shape[0])

    def __len__(self) -> int:
        return self.count


def _validate(t_s, acc_mps2, name: str = "acc_mps2"):
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(acc_mps2, dtype=float)
    if t.ndim != 1:
        raise PdrkitError(f"'t_s' must be a 1-D array of times in seconds; got shape {t.shape}")
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] != t.shape[0]:
        raise PdrkitError(f"'{name}' must have shape (n, 3) with n = len(t_s) = {t.shape[0]}; got {a.shape}")
    ok = np.isfinite(t) & finite_rows(a)
    if not ok.all():  # a stream from a reader is finite: no copies then
        t, a = t[ok], a[ok]
    if t.shape[0] < 4 or not np.all(np.diff(t) >= 0):
        raise PdrkitError("'t_s' must hold at least 4 finite, non-decreasing times")
    return t, a


def dominant_step_frequency(x, rate_hz: float, *, settings: StepSettings = StepSettings()) -> float:
    """Dominant step frequency of a gait signal, Hz, or nan when none stands out.

    The strongest peak of Welch's spectrum within ``[min_step_hz, max_step_hz]`` (and under 0.45
    of the rate), refined by a parabola through the log-power of its neighbouring bins.  The caller
    passes the envelope-normalised magnitude over its active part, so a loud stretch of handling
    does not outweigh a long gentle walk.

    Parameters
    ----------
    x : array_like, shape (n,)
        The signal, uniformly sampled at ``rate_hz``, any unit (its mean is removed); finite.
    rate_hz : float
        Sampling rate of ``x``, Hz.
    settings : StepSettings
        Only ``min_step_hz`` and ``max_step_hz`` are used.

    Returns
    -------
    float
        The frequency, Hz; nan when ``x`` is shorter than 2 s (``2 * rate_hz`` samples) or no
        spectral bin lies in the band.
    """
    x = np.asarray(x, float)
    if x.size < int(2 * rate_hz):
        return float("nan")
    nper = int(min(x.size, max(8 * rate_hz, 64)))
    f, p = _welch(x - x.mean(), rate_hz, nper)
    band = (f >= settings.min_step_hz) & (f <= min(settings.max_step_hz, 0.45 * rate_hz))
    if not np.any(band):
        return float("nan")
    fb, pb = f[band], p[band]
    i = int(np.argmax(pb))
    f0 = float(fb[i])
    # Parabolic refinement of the peak position.
    k = int(np.argmin(np.abs(f - f0)))
    if 0 < k < len(p) - 1:
        y0, y1, y2 = np.log(p[k - 1 : k + 2] + 1e-300)
        den = y0 - 2 * y1 + y2
        if den < 0:
            f0 = float(f[k] + 0.5 * (y0 - y2) / den * (f[1] - f[0]))
    return f0


def _moving_std(x, w: int):
    w = max(int(w), 3)
    x = np.asarray(x, float)
    shift = np.median(x) if x.size else 0.0  # centring keeps the cumulative sums well conditioned
    xc = x - shift
    m = moving_mean_zero_padded(xc, w)
    m2 = moving_mean_zero_padded(xc * xc, w)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def _welch(x, rate_hz: float, nperseg: int):
    """Welch's power spectral density as ``scipy.signal.welch(x, fs=rate_hz, nperseg=nperseg,
    detrend="linear")`` (Hann window, half overlap, density scaling), with the per-segment linear
    detrend done for all segments at once."""
    from numpy.lib.stride_tricks import sliding_window_view

    step = nperseg - nperseg // 2
    seg = sliding_window_view(x, nperseg)[::step]
    tc = np.arange(nperseg) - 0.5 * (nperseg - 1)
    slope = seg @ tc / np.dot(tc, tc)
    seg = seg - seg.mean(axis=1, keepdims=True) - slope[:, None] * tc
    win = hann_periodic(nperseg)
    spec = np.abs(np.fft.rfft(seg * win, axis=1)) ** 2
    p = spec.mean(axis=0) / (rate_hz * np.dot(win, win))
    if nperseg % 2 == 0:
        p[1:-1] *= 2.0
    else:
        p[1:] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / rate_hz), p


def detect_steps(t_s, acc_mps2, *, settings: StepSettings | None = None) -> StepDetection:
    """Detect steps in a gravity-inclusive accelerometer recording.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s (any rate, jitter allowed).
    acc_mps2 : array_like, shape (n, 3)
        Specific force including gravity, m/s^2, device axes.
    settings : StepSettings, optional
        Tuning; defaults suit hand, pocket and bag at 10-200 Hz.

    Returns
    -------
    StepDetection

    Examples
    --------
    >>> import pdrkit
    >>> rec = pdrkit.read("capstonewalk_12steps_8.2m.mat")  # doctest: +SKIP
    >>> pdrkit.detect_steps(rec.accelerometer.t_s, rec.accelerometer.values).count  # doctest: +SKIP
    12
    """
    s = settings or StepSettings()
    t, a = _validate(t_s, acc_mps2)
    grid, rate = _uniform_grid(t, s.max_rate_hz)
    mag = np.interp(grid, t, np.sqrt(np.einsum("ij,ij->i", a, a)))
    raw = mag - np.median(mag)
    return _detect(grid, raw, rate, s, lambda: _steady_attitude(grid, t, a, rate, s.max_tilt_rate_degps))


def detect_steps_linear(t_s, lin_mps2, *, settings: StepSettings | None = None,
                        axis_window_s: float = 4.0) -> StepDetection:
    """Detect steps in linear acceleration (gravity removed), for recordings that hold no
    gravity-inclusive accelerometer (phyphox "Linear Acceleration", "Acceleration without g").

    Without gravity the vertical is unknown, and the magnitude of a zero-mean oscillation peaks
    twice per cycle; instead the signal is the acceleration along the gait's principal axis (the
    direction of largest variance of the jerk over ``axis_window_s``, followed as the phone turns),
    signed so that its sharp peaks (heel strikes) are positive, then counted by the same rules as
    :func:`detect_steps`.  The tilt test of :func:`detect_steps` needs gravity and is not applied,
    so handling the phone next to a walk is more easily counted (Sensor Logger's own linear
    acceleration of a pocket walk: 35 steps of 27, against 28 from the accelerometer).

    Examples
    --------
    >>> import pdrkit
    >>> rec = pdrkit.read("phyphox/sannatikk-walk")  # doctest: +SKIP
    >>> lin = rec.get("linear_acceleration")  # doctest: +SKIP
    >>> pdrkit.steps.detect_steps_linear(lin.t_s, lin.values).count  # doctest: +SKIP
    544

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s.
    lin_mps2 : array_like, shape (n, 3)
        Linear acceleration (specific force minus gravity), m/s^2, device axes.
    settings : StepSettings, optional
    axis_window_s : float
        Window over which the principal axis is estimated, s.

    Returns
    -------
    StepDetection
        ``raw_mps2`` is the acceleration along the principal axis.
    """
    if not (np.isfinite(axis_window_s) and axis_window_s > 0):
        raise PdrkitError(f"'axis_window_s' must be a positive number of seconds; got {axis_window_s!r}")
    s = settings or StepSettings()
    t, a = _validate(t_s, lin_mps2, name="lin_mps2")
    grid, rate = _uniform_grid(t, s.max_rate_hz)
    g = interp_columns(grid, t, a)
    # The axis of the jerk, not of the acceleration: differencing weights each frequency by f, so the
    # step-frequency bounce wins over a pocketed thigh's stride-frequency swing.
    u = _principal_axis(np.gradient(g, axis=0), max(int(axis_window_s * rate), 3), max(int(0.25 * rate), 1))
    x = np.einsum("ij,ij->i", g, u)
    x = x - np.median(x)
    if np.mean(x ** 3) < 0:
        x = -x
    return _detect(grid, x, rate, s, None)


def _principal_axis(g, w: int, hop: int):
    """Unit direction of largest variance of ``g`` (n, 3) over a moving window of ``w`` samples,
    evaluated every ``hop`` samples, kept sign-continuous, interpolated to every sample."""
    n = g.shape[0]
    at = np.r_[np.arange(0, n, hop), n - 1] if (n - 1) % hop else np.arange(0, n, hop)
    m = np.column_stack([moving_mean_zero_padded(g[:, i], w)[at] for i in range(3)])
    cov = np.empty((at.size, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            c = moving_mean_zero_padded(g[:, i] * g[:, j], w)[at] - m[:, i] * m[:, j]
            cov[:, i, j] = cov[:, j, i] = c
    v = np.linalg.eigh(cov)[1][:, :, -1]
    flips = np.sign(np.einsum("ij,ij->i", v[1:], v[:-1]))
    flips[flips == 0] = 1
    v[1:] *= np.cumprod(flips)[:, None]
    u = interp_columns(np.arange(n), at, v)
    return u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)


def _uniform_grid(t, max_rate_hz: float):
    dt = np.diff(t)
    dt = dt[dt > 0]
    if dt.size == 0:
        raise PdrkitError("'t_s' spans no time")
    rate = min(1.0 / float(np.median(dt)), max_rate_hz)
    n = int(np.floor((t[-1] - t[0]) * rate)) + 1
    grid_length(t[-1] - t[0], rate, len(t))  # issue 16: bounded by the samples, not the span
    return t[0] + np.arange(n) / rate, rate


def _detect(grid, raw, rate, s: StepSettings, steady_fn) -> StepDetection:
    """Steps in ``raw`` (gait signal on the uniform ``grid``, m/s^2); ``steady_fn()`` gives the
    steady-attitude mask, or None to skip that test."""
    active = _moving_std(raw, s.activity_window_s * rate) > s.activity_threshold_mps2
    empty = np.array([], dtype=float)
    none_idx = np.array([], dtype=int)

    def nothing(f0=float("nan"), filt=None):
        return StepDetection(empty, empty, empty, empty, empty, empty, f0, grid,
                             raw * 0 if filt is None else filt, raw, none_idx, none_idx, rate)

    if active.sum() < 2 * rate:
        return nothing()
    moving = active.copy()
    steady = None
    if steady_fn is not None:
        steady = steady_fn()
        active &= steady
    if active.sum() < 2 * rate:
        return nothing()
    envelope = np.maximum(_moving_std(raw, 2.0 * rate), s.activity_threshold_mps2)
    f0 = dominant_step_frequency((raw / envelope)[active], rate, settings=s)
    if not np.isfinite(f0):
        return nothing()
    nyq = 0.5 * rate
    lo = max(f0 * s.band_low_factor, 0.3)
    hi = min(f0 * s.band_high_factor, 0.9 * nyq)
    if hi <= lo * 1.05:
        return nothing(f0)
    sos = butter_sos_wn(2, [lo / nyq, hi / nyq], btype="bandpass")
    pad = min(3 * int(rate / lo), len(raw) - 1)
    filt = sosfiltfilt(sos, raw, padlen=pad)

    min_dist = max(int(s.min_period_factor * rate / f0), 1)
    cand, props = find_peaks(filt, distance=min_dist, prominence=s.min_prominence_mps2)
    prom = props["prominences"]
    keep = active[cand]
    tilting = moving[cand] & ~keep
    if np.any(tilting):
        ref_all = _local_reference(prom[moving[cand]], s.reference_neighbours)
        strong_all = np.zeros(cand.size, bool)
        strong_all[moving[cand]] = prom[moving[cand]] >= s.relative_prominence * ref_all
        tilting_strong = cand[tilting & strong_all]
    else:
        tilting_strong = cand[:0]
    cand, prom = cand[keep], prom[keep]
    if cand.size == 0:
        return nothing(f0, filt)
    strong = prom >= s.relative_prominence * _local_reference(prom, s.reference_neighbours)
    period = rate / f0
    peaks = _rhythmic(cand[strong], period * s.max_gap_factor, s.min_sequence, s.max_interval_cv,
                      s.max_interval_robust_cv)
    if peaks.size == 0:
        return nothing(f0, filt)
    peaks = _drop_weak_irregular_bouts(peaks, cand, prom, period * s.max_gap_factor,
                                       s.weak_bout_fraction, s.weak_bout_max_cv)
    if steady is not None:
        peaks = _rejoin_short_bouts(peaks, cand[strong], prom[strong], steady, period, rate, s)
    peaks = _extend_bouts(peaks, cand, prom, period, s)
    peaks = _extend_through_tilt(peaks, tilting_strong, period, s)

    heel, dur = _heel_strikes(filt, grid, peaks, rate, f0, s)
    return StepDetection(
        t_s=grid[peaks],
        toe_t_s=grid[peaks],
        heel_t_s=grid[heel],
        duration_s=dur,
        peak_mps2=filt[peaks],
        amplitude_mps2=filt[peaks] - filt[heel],
        step_frequency_hz=f0,
        signal_t_s=grid,
        signal_mps2=filt,
        raw_mps2=raw,
        toe_idx=peaks,
        heel_idx=heel,
        rate_hz=rate,
    )


def _heel_strikes(filt, grid, peaks, rate, f0, s: StepSettings):
    """Heel strikes (indices: the lowest point between the previous toe strike, or one period back,
    and this one) and step durations (s; the typical one for the first step of each bout)."""
    starts = np.empty_like(peaks)
    starts[1:] = peaks[:-1]
    starts[0] = max(peaks[0] - int(rate / f0), 0)
    gap = peaks - starts > rate / f0 * s.max_gap_factor
    starts[gap] = np.maximum(peaks[gap] - int(rate / f0), 0)
    heel = _segment_argmin(filt, starts, peaks)

    toe_t = grid[peaks]
    dur = np.empty_like(toe_t)
    dur[1:] = np.diff(toe_t)
    dur[0] = np.nan
    dur[np.r_[True, gap[1:]]] = np.nan
    typical_dur = np.nanmedian(dur) if np.any(np.isfinite(dur)) else 1.0 / f0
    dur = np.where(np.isfinite(dur), dur, typical_dur)
    return heel, dur


def _segment_argmin(x, starts, stops):
    """Index of the (first) minimum of ``x[a : b + 1]`` for each pair of ``starts``, ``stops``."""
    lengths = stops - starts + 1
    first = np.zeros(lengths.size, dtype=int)
    np.cumsum(lengths[:-1], out=first[1:])
    idx = np.repeat(starts - first, lengths) + np.arange(int(lengths.sum()))
    vals = x[idx]
    seg_min = np.minimum.reduceat(vals, first)
    at_min = np.flatnonzero(vals == np.repeat(seg_min, lengths))
    return idx[at_min[np.searchsorted(at_min, first)]]


def _local_reference(prom: np.ndarray, k: int) -> np.ndarray:
    """80th percentile of the prominences of each candidate's ``k`` neighbours on each side."""
    from numpy.lib.stride_tricks import sliding_window_view

    if prom.size <= 2 * k + 1:
        return np.full(prom.shape, np.percentile(prom, 80))
    padded = np.pad(prom, k, mode="reflect")
    return np.percentile(sliding_window_view(padded, 2 * k + 1), 80, axis=1)


def _bouts(peaks: np.ndarray, max_gap: float) -> list[np.ndarray]:
    return np.split(peaks, np.flatnonzero(np.diff(peaks) > max_gap) + 1)


def _rhythmic(peaks: np.ndarray, max_gap: float, min_sequence: int, max_cv: float,
              max_robust_cv: float = 0.0) -> np.ndarray:
    """Keep peaks in bouts of at least ``min_sequence`` steps, gaps under ``max_gap`` samples, and
    step intervals regular enough: coefficient of variation at most ``max_cv``, or robust
    coefficient of variation (1.4826 MAD / median) at most ``max_robust_cv``."""
    if peaks.size == 0:
        return peaks
    kept = []
    for r in _bouts(peaks, max_gap):
        if r.size < min_sequence:
            continue
        d = np.diff(r)
        if d.size >= 2 and np.std(d) > max_cv * np.mean(d):
            med = np.median(d)
            if 1.4826 * np.median(np.abs(d - med)) > max_robust_cv * med:
                continue
        kept.append(r)
    return np.concatenate(kept) if kept else peaks[:0]


def _steady_attitude(grid, t, a, rate, max_rate_degps):
    """True where the phone's tilt (direction of the low-passed specific force) turns slower than
    ``max_rate_degps`` on average over 2 s.  Walking with a phone in hand, pocket or bag keeps its
    mean attitude; waving it about (a magnetometer calibration figure-eight) does not."""
    g = interp_columns(grid, t, a)
    wn = min(0.5 / (0.5 * rate), 0.99)
    sos = butter_sos_wn(2, wn)
    g = sosfiltfilt(sos, g, axis=0, padlen=min(3 * int(2 * rate), len(grid) - 1))
    u = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
    cosang = np.clip(np.einsum("ij,ij->i", u[1:], u[:-1]), -1.0, 1.0)
    rate_degps = np.rad2deg(np.arccos(cosang)) * rate
    w = max(int(2 * rate), 1)
    mean_rate = moving_mean_zero_padded(np.r_[rate_degps, rate_degps[-1:]], w)
    return mean_rate <= max_rate_degps


def _drop_weak_irregular_bouts(peaks, cand, prom, max_gap, fraction, max_cv):
    """Drop bouts that are both weak (typical prominence under ``fraction`` of the recording's
    typical step, the median over all bouts' steps, so a short strong bout, a magnetometer
    calibration say, does not set the scale) and irregular (step-interval coefficient of variation over ``max_cv``): handling the phone, or
    lifting a bag, before and after a walk.  A weak but steady bout (a gentle walk next to a brisk
    one) is kept."""
    if peaks.size == 0:
        return peaks
    bouts = _bouts(peaks, max_gap)
    if len(bouts) < 2:
        return peaks
    level = np.array([np.median(prom[np.searchsorted(cand, b)]) for b in bouts])
    top = np.median(prom[np.searchsorted(cand, peaks)])
    kept = []
    for b, lv in zip(bouts, level):
        d = np.diff(b)
        cv = np.std(d) / np.mean(d) if d.size >= 2 else 0.0
        if lv < fraction * top and cv > max_cv:
            continue
        kept.append(b)
    return np.concatenate(kept) if kept else peaks[:0]


def _extend_through_tilt(peaks, tilting, period, s: "StepSettings") -> np.ndarray:
    """Continue each bout into a stretch where the phone's tilt was changing (put into a pocket while
    setting off, taken out while stopping) while the bout's rhythm goes on.

    ``tilting`` are the strong candidates where the tilt test failed.  Walking outward from each
    end of a bout, consecutive candidates count while each lies within ``tilt_rhythm_tolerance`` of
    the bout's median step interval from the last, and only when at least ``tilt_min_run`` follow
    on (one alone may be a jolt).
    """
    if tilting.size == 0 or peaks.size == 0:
        return peaks
    bouts = _bouts(peaks, period * s.max_gap_factor)
    added = []
    for k, r in enumerate(bouts):
        step = float(np.median(np.diff(r))) if r.size >= 3 else period
        lo, hi = (1 - s.tilt_rhythm_tolerance) * step, (1 + s.tilt_rhythm_tolerance) * step
        before = bouts[k - 1][-1] if k > 0 else -1
        after = bouts[k + 1][0] if k + 1 < len(bouts) else np.iinfo(np.int64).max
        for pool, edge in ((tilting[(tilting > before) & (tilting < r[0])][::-1], r[0]),
                           (tilting[(tilting > r[-1]) & (tilting < after)], r[-1])):
            run = []
            for c in pool:
                if not lo <= abs(int(c) - int(edge)) <= hi:
                    break
                run.append(c)
                edge = c
            if len(run) >= s.tilt_min_run:
                added.extend(run)
    if not added:
        return peaks
    return np.unique(np.r_[peaks, np.asarray(added, dtype=peaks.dtype)])


def _extend_bouts(peaks, cand, prom, period, s: "StepSettings") -> np.ndarray:
    """Add the gentler first and last step of each walking bout.

    Starting from rest and coming to a stop, the first and last steps are weaker than the steady
    gait; a candidate peak just outside a bout, one plausible step period away and at least
    ``edge_prominence`` of the bout's edge steps, is counted (one per end).
    """
    out = [peaks]
    for r in _bouts(peaks, period * s.max_gap_factor):
        i0, i1 = np.searchsorted(cand, (r[0], r[-1]))
        ref_first, ref_last = prom[i0], prom[i1]
        for j, edge, ref in ((i0 - 1, r[0], ref_first), (i1 + 1, r[-1], ref_last)):
            if 0 <= j < cand.size:
                gap = abs(int(cand[j]) - int(edge)) / period
                if s.edge_gap_range[0] <= gap <= s.edge_gap_range[1] and prom[j] >= s.edge_prominence * ref:
                    out.append(cand[j : j + 1])
    return np.unique(np.concatenate(out))


def _rejoin_short_bouts(peaks, strong, strong_prom, steady, period, rate, s: "StepSettings") -> np.ndarray:
    """Keep a run of strong peaks too short to count on its own (``short_bout_min`` to
    ``min_sequence - 1`` steps) when it continues a walking bout after a pause: within
    ``short_bout_max_pause_s`` of the bout, the phone's tilt steady (``steady``, per sample of the
    grid) all through the pause, every step interval within ``tilt_rhythm_tolerance`` of the
    bout's median interval, and its typical prominence at least ``short_bout_prominence`` of the
    bout's (walking on for a few steps after stopping at a door or a crossing; a phone being waved
    to calibrate its magnetometer turns between its rhythmic stretches)."""
    if peaks.size == 0 or strong.size == 0:
        return peaks
    max_gap = period * s.max_gap_factor
    bouts = _bouts(peaks, max_gap)
    if not any(b.size >= 3 for b in bouts):
        return peaks
    starts = np.array([b[0] for b in bouts])
    ends = np.array([b[-1] for b in bouts])
    added = []
    for run in _bouts(strong, max_gap):
        if not (s.short_bout_min <= run.size < s.min_sequence) or np.any(np.isin(run, peaks)):
            continue
        run_prom = float(np.median(strong_prom[np.searchsorted(strong, run)]))
        d = np.diff(run)
        for k in (int(np.searchsorted(ends, run[0])) - 1, int(np.searchsorted(starts, run[-1]))):
            if not 0 <= k < len(bouts) or bouts[k].size < 3:
                continue
            b = bouts[k]
            pause = (run[0] - b[-1]) if b[-1] < run[0] else (b[0] - run[-1])
            if not 0 < pause <= s.short_bout_max_pause_s * rate:
                continue
            g0, g1 = (b[-1], run[0]) if b[-1] < run[0] else (run[-1], b[0])
            if not np.all(steady[g0 : g1 + 1]):
                continue
            step = float(np.median(np.diff(b)))
            if np.any(np.abs(d - step) > s.tilt_rhythm_tolerance * step):
                continue
            ref = float(np.median(strong_prom[np.searchsorted(strong, b)]))  # bouts so far are strong peaks
            if run_prom >= s.short_bout_prominence * ref:
                added.append(run)
                break
    if not added:
        return peaks
    return np.unique(np.concatenate([peaks] + added))
