"""The gyroscope: its bias while still, the yaw rate about the vertical integrated into a heading,
and where the phone is still, turning, or holding a steady heading.
"""

from __future__ import annotations

import math

import numpy as np

from .._dsp import cumulative_trapezoid
from ..angles import circular_mean
from ..arrays import long_true_runs, moving_mean_shrinking, row_blocks
from ..errors import PdrkitError

__all__ = ["steady_segments", "still_mask", "gyro_bias", "gyro_heading", "heading_rate", "turning"]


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
    stays below ``threshold`` rad/s."""
    below = np.empty(len(gyro), dtype=bool)
    for rows in row_blocks(len(gyro)):  # a block of rows at a time (memory of long recordings)
        below[rows] = np.linalg.norm(gyro[rows], axis=1) < threshold
    mask = np.zeros_like(below)
    for s, e in long_true_runs(t_s, below, min_duration_s):
        mask[s:e] = True
    return mask


def gyro_bias(gyro, settings, noise_obj, log) -> np.ndarray:
    """The gyroscope's bias, rad/s (3,): its mean while still (``settings.still_rate_radps`` for
    ``settings.still_min_duration_s``), else the still (noise) recording's, else zero; said in ``log``."""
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
    vals = gyro.values
    rate_h = np.empty(vals.shape[0])
    for rows in row_blocks(vals.shape[0]):  # a block of rows at a time: no (n, 3) temporary (the same numbers)
        rate_h[rows] = -np.einsum("ij,ij->i", vals[rows] - bias_radps, up[rows])
    g_t = cumulative_trapezoid(rate_h, gyro.t_s)
    return np.interp(t_s, gyro.t_s, g_t)


def heading_rate(t_s, heading_rad) -> np.ndarray:
    """Rate of a heading series over each grid interval, rad/s (n,); element 0 is 0."""
    rate = np.empty(t_s.shape[0])
    rate[0] = 0.0
    rate[1:] = np.diff(heading_rad) / np.diff(t_s)
    return rate


def turning(yaw_rate_radps, window_samples: float, max_rate_radps: float) -> np.ndarray:
    """Samples where the yaw rate, averaged over ``window_samples`` (so the sway of each step does not
    count), exceeds ``max_rate_radps`` in magnitude."""
    return np.abs(moving_mean_shrinking(yaw_rate_radps, window_samples)) > max_rate_radps
