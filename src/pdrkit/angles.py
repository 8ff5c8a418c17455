"""Angle arithmetic shared by every module: wraps (one per interval), unwrap, circular mean, heading
interpolation.  A leaf module: it imports nothing from pdrkit but :mod:`pdrkit.errors` and
:mod:`pdrkit.arrays`.

All angles in radians.  Headings are clockwise from north; the functions here do not care about the
direction, only about the 2 pi period.
"""

from __future__ import annotations

import math

import numpy as np

from .arrays import as_vector, row_blocks
from .errors import PdrkitError

__all__ = [
    "TWO_PI",
    "wrap_pi",
    "wrap_pi_modulo",
    "wrap_pi_lower",
    "unwrap",
    "circular_mean",
    "circular_mean_numpy",
    "circular_mean_std",
    "interp_heading",
    "degrees_0_360",
]

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad):
    """Angles wrapped to (-pi, pi]; scalar in, float out; array in, array out.

    The result is exactly inside the interval (the rounding of the floor division is corrected), so
    it is the wrap to use inside filters, where the innovation must never be off by 2 pi.

    Parameters
    ----------
    angle_rad : float or array_like
        Angles, radians.

    Returns
    -------
    float or ndarray
        A float for a scalar (0-d) input, else an ndarray of the input's shape; radians in (-pi, pi].
    """
    a = np.asarray(angle_rad, dtype=float)
    out = np.floor((math.pi - a) * (1.0 / TWO_PI))
    out *= TWO_PI
    out += a
    out = np.where(out > math.pi, out - TWO_PI, out) if out.ndim == 0 else _fix_top(out)
    return float(out) if out.ndim == 0 else out


def _fix_top(out: np.ndarray) -> np.ndarray:
    # floor((pi - a) / 2pi) can round so that the result lands a hair above pi or at -pi.
    over = out > math.pi
    if over.any():
        out[over] -= TWO_PI
    under = out <= -math.pi
    if under.any():
        out[under] += TWO_PI
    return out


def wrap_pi_modulo(angle_rad) -> np.ndarray:
    """Angles wrapped to (-pi, pi] by one modulo, ``-((pi - a) mod 2 pi - pi)``; array out.

    The readers' wrap of orientation azimuths.  It can differ from :func:`wrap_pi` in the last bit
    (the two round differently), so the two are kept apart: merging them would change the readers'
    output bits.

    Parameters
    ----------
    angle_rad : float or array_like
        Angles, radians.

    Returns
    -------
    ndarray
        The input's shape (a numpy float for a scalar), radians in (-pi, pi].
    """
    return -((-np.asarray(angle_rad, dtype=float) + np.pi) % (2 * np.pi) - np.pi)


def wrap_pi_lower(angle_rad) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (the lower end included), ``(a + pi) mod 2 pi - pi``; array out.

    Parameters
    ----------
    angle_rad : float or array_like
        Angles, radians.

    Returns
    -------
    ndarray
        The input's shape (a numpy float for a scalar), radians in [-pi, pi).
    """
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def unwrap(p) -> np.ndarray:
    """``np.unwrap(p)`` (1-D), with a one-pass shortcut for series that are already continuous.

    When every step is below pi, ``np.unwrap`` adds a zero correction to ``p[1:]``: the result is
    ``p`` with ``p[1:] + 0.0`` (the same values; -0.0 becomes 0.0), which is what this returns.
    Otherwise :func:`numpy.unwrap`'s operations run a block of samples at a time (its running sum
    of corrections carried from block to block, so the same bits): a block's temporaries instead
    of five series-long ones.

    Parameters
    ----------
    p : array_like, shape (n,)
        Angles, radians (e.g. a wrapped heading series).  Any other number of dimensions goes to
        ``np.unwrap`` as it is (along the last axis; a scalar is an error there).

    Returns
    -------
    ndarray, shape (n,)
        The unwrapped angles, radians: steps between neighbours are at most pi.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 1 or p.size < 2:
        return np.unwrap(p)
    blocks = row_blocks(p.size - 1)  # the steps p[i + 1] - p[i], i in each block
    if all(bool(np.all(np.abs(np.diff(p[b.start:b.stop + 1])) < np.pi)) for b in blocks):
        out = p.copy()
        out[1:] += 0.0
        return out
    period = 2 * np.pi  # np.unwrap's defaults, float input
    interval_high = period / 2
    interval_low = -interval_high
    discont = period / 2
    up = p.copy()
    carry = None
    for b in blocks:
        dd = np.diff(p[b.start:b.stop + 1])
        ddmod = np.mod(dd - interval_low, period) + interval_low
        np.copyto(ddmod, interval_high, where=(ddmod == interval_low) & (dd > 0))
        ph_correct = ddmod - dd
        np.copyto(ph_correct, 0, where=abs(dd) < discont)
        csum = ph_correct.cumsum() if carry is None else np.concatenate(([carry], ph_correct)).cumsum()[1:]
        carry = csum[-1]
        up[b.start + 1:b.stop + 1] = p[b.start + 1:b.stop + 1] + csum
    return up


def circular_mean(angles_rad) -> float:
    """Circular mean of the finite angles, rad in (-pi, pi] (nan for an empty input).

    Parameters
    ----------
    angles_rad : array_like, any shape
        Angles, radians; non-finite ones are left out.

    Returns
    -------
    float
        ``atan2(mean(sin), mean(cos))``, radians; nan when no angle is finite.
    """
    a = np.asarray(angles_rad, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan")
    return float(math.atan2(float(np.mean(np.sin(a))), float(np.mean(np.cos(a)))))


def circular_mean_numpy(angles_rad) -> float:
    """Circular mean of all the angles, ``np.arctan2(mean(sin), mean(cos))``, rad in (-pi, pi] (a
    nan gives nan; an empty input gives nan with numpy's empty-mean warning).

    Kept apart from :func:`circular_mean`: numpy's ``arctan2`` and ``math.atan2`` round differently
    in the last bit for a few percent of inputs, so merging the two would change output bits.

    Parameters
    ----------
    angles_rad : array_like, any shape
        Angles, radians.

    Returns
    -------
    float
        Radians.
    """
    a = np.asarray(angles_rad, dtype=float)
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a))))


def circular_mean_std(angles_rad) -> tuple[float, float]:
    """Circular mean (rad in (-pi, pi]) and circular standard deviation ``sqrt(-2 ln R)`` (rad; inf
    when the mean resultant length R is 0) of the angles (all of them: a nan gives nan).

    Parameters
    ----------
    angles_rad : array_like, any shape
        Angles, radians.

    Returns
    -------
    mean_rad : float
        Circular mean, radians.
    std_rad : float
        Circular standard deviation, radians (near 0 when the angles agree).
    """
    a = np.asarray(angles_rad, dtype=float)
    c, s = np.mean(np.cos(a)), np.mean(np.sin(a))
    r = min(float(np.hypot(c, s)), 1.0)
    std = float(np.sqrt(-2.0 * np.log(r))) if r > 0 else float("inf")
    return float(np.arctan2(s, c)), std


def interp_heading(t_s, heading_t_s, heading_rad) -> np.ndarray:
    """Heading at times ``t_s`` by circular interpolation of a heading series.

    The series is unwrapped (so a step from +179 to -179 degrees is +2 degrees, not -358), linearly
    interpolated, and wrapped back.  Non-finite samples are ignored; times outside the series hold the
    first or last value.

    Parameters
    ----------
    t_s : array_like, shape (m,)
        Query times, s.
    heading_t_s : array_like, shape (n,)
        Times of the heading series, s, non-decreasing.
    heading_rad : array_like, shape (n,)
        Heading, radians (any wrapping).

    Returns
    -------
    ndarray, shape (m,)
        Heading in [-pi, pi), radians.
    """
    t = np.asarray(t_s, dtype=float)
    ht = as_vector("heading_t_s", heading_t_s)
    h = as_vector("heading_rad", heading_rad)
    if ht.shape != h.shape:
        raise PdrkitError(
            f"'heading_t_s' and 'heading_rad' must have the same length; got {ht.size} and {h.size}"
        )
    ok = np.isfinite(ht) & np.isfinite(h)
    ht, h = ht[ok], h[ok]
    if ht.size == 0:
        raise PdrkitError("'heading_rad' has no finite samples")
    if np.any(np.diff(ht) < 0):
        raise PdrkitError("'heading_t_s' must be non-decreasing")
    return wrap_pi_lower(np.interp(t, ht, unwrap(h)))


def degrees_0_360(angle_rad) -> np.ndarray:
    """Angles in degrees in [0, 360) (a value that rounds to 360 becomes 0).

    Parameters
    ----------
    angle_rad : float or array_like
        Angles, radians (e.g. a heading clockwise from north).

    Returns
    -------
    ndarray
        The input's shape (0-d for a scalar), degrees.
    """
    d = np.mod(np.degrees(angle_rad), 360.0)
    return np.where(d >= 360.0, 0.0, d)
