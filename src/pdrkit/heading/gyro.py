"""The gyroscope: its bias while still, the yaw rate about the vertical integrated into a heading
(and, while the phone is upright, the azimuth of the axis it swings about), and where the phone is
still, turning, or holding a steady heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._dsp import cumulative_trapezoid
from ..angles import circular_mean
from ..arrays import long_true_runs, moving_mean_shrinking, row_blocks
from ..attitude import axis_azimuth, tilt_from_gyro_and_gravity
from ..errors import PdrkitError

__all__ = ["steady_segments", "still_mask", "gyro_bias", "gyro_heading", "heading_rate", "turning",
           "gyro_heading_upright", "upright_stretches", "swing_axis", "swing_axis_of_moment", "UprightStretch", "UPRIGHT_MIN_DURATION_S", "UPRIGHT_GAP_INTERVALS", "UPRIGHT_MAX_STEP_S",
           "GAP_WINDOW", "GAP_RATE_WINDOW_S", "gyro_gaps"]

#: Upright stretches shorter than this are left to the rate about the vertical, s (a phone turned
#: upright for a moment in the hand, not carried so).
UPRIGHT_MIN_DURATION_S = 5.0
#: A gyroscope interval longer than this many times the mean of the intervals around it (or than
#: ``UPRIGHT_MAX_STEP_S``) is a gap: the swing axis' azimuth is not carried across it (one rate sample
#: times the gap would be a swing the phone did not make).  Judged locally (:func:`gyro_gaps`).
UPRIGHT_GAP_INTERVALS = 5.0
#: Intervals on each side of one that :func:`gyro_gaps` takes the mean of.
GAP_WINDOW = 5
#: The longest gyroscope interval the swing axis' azimuth is carried over, s.
UPRIGHT_MAX_STEP_S = 0.5


def steady_segments(t_s, heading_rad, *, max_rate_radps: float = math.radians(20.0), min_duration_s: float = 1.0, smoothing_s: float = 0.5):
    """Periods where the heading is steady (still phone, or a straight leg), and their mean headings.

    Parameters
    ----------
    t_s : array_like (n,)
        Times, s, increasing.
    heading_rad : array_like (n,)
        Continuous (unwrapped) heading, rad.
    max_rate_radps : float
        Steady where the heading rate, measured over ``smoothing_s``, stays below this, rad/s.
    min_duration_s : float
        Shorter steady periods are dropped, s.
    smoothing_s : float
        Window of the rate estimate (central difference), s.

    Returns
    -------
    list of (t_start_s, t_end_s, mean_heading_rad)
        Mean heading is circular, in (-pi, pi].
    """
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    if t.shape != h.shape or t.ndim != 1:
        raise PdrkitError(f"'t_s' and 'heading_rad' must be 1-D of equal length; got {t.shape} and {h.shape}")
    if t.size < 2:
        return []
    half = 0.5 * smoothing_s
    lo = np.clip(t - half, t[0], t[-1])
    hi = np.clip(t + half, t[0], t[-1])
    span = hi - lo
    span[span <= 0] = np.inf
    rate = (np.interp(hi, t, h) - np.interp(lo, t, h)) / span
    steady = np.abs(rate) < max_rate_radps
    return [(float(t[s]), float(t[e - 1]), circular_mean(h[s:e])) for s, e in long_true_runs(t, steady, min_duration_s)]


def still_mask(t_s: np.ndarray, gyro: np.ndarray, threshold: float, min_duration_s: float) -> np.ndarray:
    """Samples inside periods of at least ``min_duration_s`` seconds where the gyroscope's magnitude
    (rad/s, ``gyro`` of shape (n, 3) at times ``t_s``, or an :class:`pdrkit.arrays.InterpolatedColumns`)
    stays below ``threshold`` rad/s.

    A period lasts from its first to its last sample's time.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, non-decreasing.
    gyro : ndarray, shape (n, 3), or InterpolatedColumns
        Angular rate, device axes, rad/s (bias not removed: a still phone reads its bias).
    threshold : float
        Largest magnitude of a still sample, rad/s (``HeadingSettings.still_rate_radps``).
    min_duration_s : float
        Shortest still period, s (``HeadingSettings.still_min_duration_s``).

    Returns
    -------
    ndarray of bool, shape (n,)
        True for the samples inside still periods.
    """
    below = np.empty(len(gyro), dtype=bool)
    for rows in row_blocks(len(gyro)):  # a block of rows at a time (memory of long recordings)
        below[rows] = np.linalg.norm(gyro[rows], axis=1) < threshold
    mask = np.zeros_like(below)
    for s, e in long_true_runs(t_s, below, min_duration_s):
        mask[s:e] = True
    return mask


def gyro_bias(gyro, settings, noise_obj, log) -> np.ndarray:
    """The gyroscope's bias, rad/s (3,): its mean while still (``settings.still_rate_radps`` for
    ``settings.still_min_duration_s``), else the still (noise) recording's, else zero; said in ``log``.

    Parameters
    ----------
    gyro : Stream
        The gyroscope, rad/s, device axes, (n, 3).
    settings : HeadingSettings
        ``still_rate_radps`` (rad/s) and ``still_min_duration_s`` (s) define still (:func:`still_mask`).
    noise_obj : NoiseProfile or None
        Its ``gyro_bias_radps`` (rad/s, (3,), or None) is the fallback.
    log : HeadingLog
        Receives one note saying which bias was used (:meth:`HeadingLog.note`).

    Returns
    -------
    ndarray, shape (3,)
        The bias, rad/s, device axes.
    """
    still = still_mask(gyro.t_s, gyro.values, settings.still_rate_radps, settings.still_min_duration_s)
    if still.any():
        bias = gyro.values[still].mean(axis=0)
        log.note(
            f"gyroscope bias {np.round(bias, 4).tolist()} rad/s from {still.sum() / gyro.rate_hz:.1f} s still"
        )
        return bias
    if noise_obj is not None and noise_obj.gyro_bias_radps is not None:
        log.note("no still period: gyroscope bias taken from the still (noise) recording")
        return np.asarray(noise_obj.gyro_bias_radps, dtype=float)
    log.note(
        f"no still period of {settings.still_min_duration_s:g} s: gyroscope bias not removed"
    )
    return np.zeros(3)


def upright_stretches(t_s, up, max_upright_rad: float, *, min_duration_s: float = UPRIGHT_MIN_DURATION_S) -> list[tuple[int, int]]:
    """Stretches where the phone is upright: ``(start, end)`` index pairs, end exclusive.

    Runs of at least ``min_duration_s`` where the device y axis is more than ``max_upright_rad``
    above or below the horizontal (``|u_y| > sin(max_upright_rad)``): the samples the compass
    leaves out as upright (:func:`pdrkit.heading.compass.upright`).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times, s, increasing.
    up : array_like, shape (n, 3)
        Unit up vectors, device axes (the low-passed accelerometer direction).
    max_upright_rad : float
        The upright test's angle, rad.
    min_duration_s : float
        Shortest stretch kept, s.

    Returns
    -------
    list of (int, int)
        Index pairs into ``t_s``, in time order.
    """
    t = np.asarray(t_s, float).reshape(-1)
    u = np.asarray(up, float)
    if u.shape != (t.size, 3):
        raise PdrkitError(f"'up' must have shape ({t.size}, 3) for 't_s' of {t.size} samples; got {u.shape}")
    return long_true_runs(t, np.abs(u[:, 1]) > math.sin(max_upright_rad), min_duration_s)


def swing_axis(gyro_radps) -> np.ndarray:
    """The device axis in the x-z plane about which an upright phone turns most, unit (3,).

    The principal axis of the angular rate's (x, z) components (bias removed) over the stretch: a
    phone in a trouser pocket or a hand hanging by the side swings with the leg or the arm about the
    walker's lateral axis, and that axis' azimuth is the one device direction the swing does not
    move (so its heading is the walker's, plus a constant).  Without any rotation, the x axis.

    Parameters
    ----------
    gyro_radps : array_like, shape (n, 3)
        Angular rate, device axes, rad/s, bias removed.

    Returns
    -------
    ndarray, shape (3,)
        ``(a, 0, c)`` with ``a^2 + c^2 = 1``, ``a >= 0`` (the sign is arbitrary: the azimuth is relative).
    """
    w = np.asarray(gyro_radps, float)
    if w.ndim != 2 or w.shape[1] != 3:
        raise PdrkitError(f"'gyro_radps' must have shape (n, 3); got {w.shape}")
    m = w[:, [0, 2]]
    return swing_axis_of_moment(m.T @ m)


def swing_axis_of_moment(moment) -> np.ndarray:
    """:func:`swing_axis` from the second moment of the rate's (x, z) components.

    Parameters
    ----------
    moment : array_like, shape (2, 2)
        ``sum over samples of [w_x, w_z]^T [w_x, w_z]``, (rad/s)^2 (``pdrkit live`` keeps it as the
        samples come).

    Returns
    -------
    ndarray, shape (3,)
        As :func:`swing_axis`.
    """
    M = np.asarray(moment, float)
    if M.shape != (2, 2):
        raise PdrkitError(f"'moment' must have shape (2, 2); got {M.shape}")
    if not np.all(np.isfinite(M)) or np.trace(M) <= 0:
        return np.array([1.0, 0.0, 0.0])
    v = np.linalg.eigh(M)[1][:, 1]
    if v[0] < 0 or (v[0] == 0 and v[1] < 0):  # a fixed sign: the azimuth is relative anyway
        v = -v
    return np.array([v[0], 0.0, v[1]])


@dataclass(frozen=True)
class UprightStretch:
    """One stretch where the gyroscope heading follows a swing axis' azimuth.

    Attributes
    ----------
    t_start_s, t_end_s : float
        First and last sample's time, s.
    axis : tuple of float
        The device axis (x, y, z), unit (:func:`swing_axis`).
    swing_radps : float
        Root mean square angular rate about that axis, rad/s (how much the phone swings).
    gaps : int
        Gaps in the gyroscope inside the stretch (:func:`gyro_gaps`), each stepped over by the rate
        about the vertical.
    """

    t_start_s: float
    t_end_s: float
    axis: tuple
    swing_radps: float
    gaps: int = 0


def gyro_gaps(t_s, max_step_s: float = UPRIGHT_MAX_STEP_S) -> np.ndarray:
    """Intervals of ``t_s`` (n,) that are gaps, a boolean mask of shape (n - 1,): longer than
    ``UPRIGHT_GAP_INTERVALS`` times the mean of the ``GAP_WINDOW`` intervals on each side (so a
    gyroscope that slows down is not all gaps, nor one that delivers its samples in bursts), or than
    ``max_step_s`` (the swing axis' azimuth: ``UPRIGHT_MAX_STEP_S``; ``inf`` for the local test alone).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s, non-decreasing.  Near the ends the window is padded with the end intervals.
    max_step_s : float
        Any interval longer than this is a gap, s.

    Returns
    -------
    ndarray of bool, shape (n - 1,)
        True where the interval ``t_s[i + 1] - t_s[i]`` is a gap; empty for fewer than two times.
    """
    dt = np.diff(np.asarray(t_s, float))
    if dt.size == 0:
        return np.zeros(0, dtype=bool)
    c = np.concatenate([[0.0], np.cumsum(np.pad(dt, GAP_WINDOW, mode="edge"))])
    w = 2 * GAP_WINDOW + 1
    around = (c[w:] - c[:-w] - dt) / (w - 1)  # the window's mean without the interval itself
    return (dt > UPRIGHT_GAP_INTERVALS * around) | (dt > max_step_s)


#: Across a gap in the gyroscope (:func:`gyro_gaps`) the heading turns at the mean rate about the
#: vertical over this long on each side of it, s (about two strides: a walking phone's swing
#: averages out over it, a turn in progress does not), the smaller of the two when they agree in
#: sign, else not at all.
GAP_RATE_WINDOW_S = 2.0


def _rate_about_vertical_integrated(gyro, bias_radps, up) -> np.ndarray:
    """``-(omega - bias) . up`` integrated at the gyroscope's own samples (trapezoid), rad; across
    a gap, :func:`_across_gaps`."""
    vals = gyro.values
    rate_h = np.empty(vals.shape[0])
    for rows in row_blocks(vals.shape[0]):  # a block of rows at a time: no (n, 3) temporary (the same numbers)
        rate_h[rows] = -np.einsum("ij,ij->i", vals[rows] - bias_radps, up[rows])
    return _across_gaps(cumulative_trapezoid(rate_h, gyro.t_s), gyro.t_s)


def _across_gaps(heading: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """The integrated heading ``heading`` (n,) at the gyroscope's times ``t_s``, its step across
    each gap (:func:`gyro_gaps`) replaced by the gap times the rate of ``GAP_RATE_WINDOW_S``.

    The trapezoid steps over a gap by the mean of the two samples at its ends times the gap; in a
    walk those are the phone's swing (10-40 deg/s), so a 1-3 s gap on a straight leg added 12-32 deg
    for good.  A turn inside a gap is lost by every rule that sees only the two sides.  Chosen over 1452
    gaps of 0.5-3 s cut from 7 walks of 6 sources (``benchmarks/gyro_gaps.py``: the heading change
    across each gap against the gap-free walk's, mean absolute error): this rule 22.7 deg (straight
    stretches 4.5, gaps holding a turn over 15 deg 62.7), the trapezoid 30.3 (13.8, 66.4), the mean of
    the two sides 23.8 (9.4, 55.5), no turn at all 25.1 (3.0, 73.6).  ``heading`` itself is returned
    where there is no gap.
    """
    # the local test alone: a gyroscope sampled at 1 Hz (every interval over 0.5 s) is not all gaps
    i = np.flatnonzero(gyro_gaps(t_s, max_step_s=np.inf))
    if not i.size:
        return heading
    w = GAP_RATE_WINDOW_S
    lo = np.searchsorted(t_s, t_s[i] - w, side="left")
    hi = np.searchsorted(t_s, t_s[i + 1] + w, side="right") - 1
    with np.errstate(invalid="ignore", divide="ignore"):
        before = np.where(lo < i, (heading[i] - heading[lo]) / (t_s[i] - t_s[lo]), 0.0)
        after = np.where(hi > i + 1, (heading[hi] - heading[i + 1]) / (t_s[hi] - t_s[i + 1]), 0.0)
    rate = np.where(np.sign(before) == np.sign(after), np.sign(before) * np.minimum(np.abs(before), np.abs(after)), 0.0)
    change = np.zeros(heading.size)
    change[i + 1] = rate * (t_s[i + 1] - t_s[i]) - (heading[i + 1] - heading[i])
    return heading + np.cumsum(change)


def gyro_heading(gyro, bias_radps, up, t_s) -> np.ndarray:
    """The integrated gyroscope heading on the grid ``t_s``, rad clockwise, starting at 0.

    Parameters
    ----------
    gyro : Stream
        Angular rate, rad/s, device frame (n, 3).
    bias_radps : ndarray (3,)
        Removed before integrating.
    up : ndarray (n, 3)
        Upward unit vectors at the gyroscope's samples: the rate about the vertical is
        ``-(omega - bias) . up`` (clockwise positive), integrated by time (trapezoid).
    t_s : ndarray (m,)
        Grid, s.

    Returns
    -------
    ndarray (m,)
    """
    return np.interp(t_s, gyro.t_s, _rate_about_vertical_integrated(gyro, bias_radps, up))


def gyro_heading_upright(gyro, bias_radps, up, t_s, acc, max_upright_rad: float) -> tuple[np.ndarray, list[UprightStretch]]:
    """:func:`gyro_heading`, with the swing axis' azimuth wherever the phone is upright.

    Inside each stretch where the phone is upright (:func:`upright_stretches`), the heading changes
    are those of the azimuth of the axis it swings about (:func:`swing_axis`), from the 3-D attitude
    (:func:`pdrkit.attitude.axis_azimuth` over the tilt of
    :func:`pdrkit.attitude.tilt_from_gyro_and_gravity` at its default 2 s); elsewhere, and without
    an upright stretch (then bit for bit), the rate about the vertical as :func:`gyro_heading`; so
    is the step across a gap in the gyroscope inside a stretch (:func:`gyro_gaps`).  A
    phone swinging in a pocket or a hanging hand turns about the vertical by more than the rate
    about the low-passed ``up`` says: on the ipin2019 rectangle that rate reads 63-67 deg for each
    90 deg corner and drifts 0.3-0.6 deg/s against the turns; the swing axis' azimuth reads 97-99 deg
    a corner, with 0.15 deg/s of drift the other way (the leg means are 45 s apart).

    Parameters
    ----------
    gyro, bias_radps, up, t_s
        As :func:`gyro_heading`.
    acc : Stream
        Accelerometer, specific force, m/s^2, device frame (k, 3).
    max_upright_rad : float
        The upright test's angle, rad (``HeadingSettings.max_upright_rad``).

    Returns
    -------
    heading : ndarray (m,)
        Integrated gyroscope heading on ``t_s``, rad clockwise, 0 at the first gyroscope sample.
    stretches : list of UprightStretch
        Where the swing axis' azimuth was used.
    """
    g_t = _rate_about_vertical_integrated(gyro, bias_radps, up)
    found: list[UprightStretch] = []
    spans = upright_stretches(gyro.t_s, up, max_upright_rad)
    if spans:
        inc = np.diff(g_t)
        gaps = gyro_gaps(gyro.t_s)
        for s, e in spans:
            w = np.asarray(gyro.values[s:e], float) - bias_radps
            axis = swing_axis(w)
            # a gap in the gyroscope splits the stretch: across it the rate about the vertical (the
            # sample after a gap, times the gap, is a swing the phone did not make in one piece)
            cuts = s + 1 + np.flatnonzero(gaps[s:e - 1])
            used = 0
            for p, q in zip(np.r_[s, cuts], np.r_[cuts, e]):
                if q - p < 2:
                    continue
                used += q - p
                t = gyro.t_s[p:q]
                wp = w[p - s:q - s]
                a = np.column_stack([np.interp(t, acc.t_s, acc.values[:, j]) for j in range(3)])
                az = axis_azimuth(t, wp, tilt_from_gyro_and_gravity(t, wp, a), axis)
                inc[p:q - 1] = np.diff(az)
            if not used:  # nothing but gaps: the rate about the vertical throughout, so not said
                continue
            found.append(UprightStretch(float(gyro.t_s[s]), float(gyro.t_s[e - 1]), tuple(float(x) for x in axis),
                                        float(np.sqrt(np.mean((w @ axis) ** 2))), int(cuts.size)))
        g_t = np.concatenate([[0.0], np.cumsum(inc)])
    return np.interp(t_s, gyro.t_s, g_t), found


def heading_rate(t_s, heading_rad) -> np.ndarray:
    """Rate of a heading series over each grid interval, rad/s (n,); element 0 is 0.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Times, s, strictly increasing (a uniform grid), n >= 1.
    heading_rad : array_like, shape (n,)
        Continuous (unwrapped) heading, rad.

    Returns
    -------
    ndarray, shape (n,)
        ``rate[i] = (heading[i] - heading[i - 1]) / (t[i] - t[i - 1])``, rad/s, ``rate[0] = 0``.
    """
    rate = np.empty(t_s.shape[0])
    rate[0] = 0.0
    rate[1:] = np.diff(heading_rad) / np.diff(t_s)
    return rate


def turning(yaw_rate_radps, window_samples: float, max_rate_radps: float) -> np.ndarray:
    """Samples where the yaw rate, averaged over ``window_samples`` (so the sway of each step does not
    count), exceeds ``max_rate_radps`` in magnitude.

    The average is a centred moving mean that shrinks near the ends
    (:func:`pdrkit.arrays.moving_mean_shrinking`).

    Parameters
    ----------
    yaw_rate_radps : ndarray, shape (n,)
        Yaw rate on a uniform grid, rad/s (:func:`heading_rate`).
    window_samples : float
        Averaging window, samples (rounded; 1 or less: no averaging).
    max_rate_radps : float
        Threshold on the averaged rate's magnitude, rad/s.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    m = moving_mean_shrinking(yaw_rate_radps, window_samples)
    m = np.abs(m, out=m) if m is not yaw_rate_radps else np.abs(m)  # (in place when it is a fresh array)
    return m > max_rate_radps
