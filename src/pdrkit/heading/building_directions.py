"""Building directions from the walk itself, and a soft prior toward them (heuristic drift elimination).

Corridors and halls run along a few dominant directions, in most buildings four at right angles.
The straight stretches of a walk (the heading rate, averaged over ``smoothing_s``, below
``max_rate_radps`` for at least ``min_duration_s``) give one heading each; the building's grid is
the duration-weighted circular mean of four times those headings (so 0, 90, 180 and 270 degrees
count as one direction), and its **clarity** is the length of that mean resultant (1: every
straight stretch on the grid, about 0 for headings spread evenly: outdoors, round rooms).
Where the grid is clear, each straight stretch within ``capture_rad`` of a grid direction gets that
direction as a pseudo-measurement of variance ``sigma_rad ** 2`` (per ``correlation_s``), a soft pull
that removes the slow gyroscope drift along corridors (Borenstein et al. 2009, "Heuristic drift
elimination for personnel tracking systems").  Where it is not clear, nothing is done, and the
caller says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PdrkitError

__all__ = ["BuildingDirectionSettings", "BuildingDirections", "straight_segments", "building_directions", "direction_prior"]


@dataclass(frozen=True)
class BuildingDirectionSettings:
    """Settings of :func:`building_directions` and :func:`direction_prior`.

    Parameters
    ----------
    max_rate_radps : float
        A stretch is straight while the heading rate, averaged over ``smoothing_s``, stays below this, rad/s.
    smoothing_s : float
        Averaging window of that rate, s (longer than a step, so the sway of each step averages out).
    min_duration_s : float
        Shortest straight stretch, s.
    min_clarity : float
        Clarity (0-1) from which the directions count as clear.
    min_segments : int
        Fewest straight stretches for a clear grid (one corridor says nothing about a building).
    capture_rad : float
        A straight stretch within this of a grid direction is pulled toward it, rad; others are left.
    sigma_rad : float
        Standard deviation of the prior, rad (per ``correlation_s`` of stretch).
    correlation_s : float
        One independent prior heading per this many seconds of straight walking, s.
    """

    max_rate_radps: float = math.radians(8.0)
    smoothing_s: float = 2.0
    min_duration_s: float = 4.0
    min_clarity: float = 0.8
    min_segments: int = 3
    capture_rad: float = math.radians(15.0)
    sigma_rad: float = math.radians(5.0)
    correlation_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_rate_radps", "smoothing_s", "min_duration_s", "capture_rad", "sigma_rad", "correlation_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
        if not (isinstance(self.min_clarity, (int, float)) and 0 <= self.min_clarity <= 1):
            raise PdrkitError(f"'min_clarity' must be in [0, 1]; got {self.min_clarity!r}")
        if not (isinstance(self.min_segments, int) and self.min_segments >= 1):
            raise PdrkitError(f"'min_segments' must be an integer >= 1; got {self.min_segments!r}")


@dataclass(frozen=True, eq=False)
class BuildingDirections:
    """Result of :func:`building_directions`.

    Attributes
    ----------
    grid_rad : float
        The grid direction in [0, pi/2): directions are ``grid_rad + k pi/2``, rad clockwise from the
        heading's north (NaN without straight stretches).
    clarity : float
        Mean resultant length of four times the stretch headings, 0-1.
    clear : bool
        Clarity and number of stretches reach the settings' minimum.
    segments : ndarray (m, 2) of int
        [start, stop) sample indices of the straight stretches.
    segment_heading_rad : ndarray (m,)
        Circular mean heading of each stretch, rad.
    """

    grid_rad: float
    clarity: float
    clear: bool
    segments: np.ndarray
    segment_heading_rad: np.ndarray

    def describe(self) -> str:
        """One line for ``notes``."""
        if self.segments.shape[0] == 0:
            return "building directions: no straight stretch, no direction prior"
        head = (f"building directions from {self.segments.shape[0]} straight stretches: grid "
                f"{math.degrees(self.grid_rad):.1f} deg + k x 90, clarity {self.clarity:.2f}")
        return head + ("" if self.clear else ": not clear, no direction prior")


def _moving_mean(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo = np.clip(i - w // 2, 0, x.size)
    hi = np.clip(i - w // 2 + w, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def straight_segments(t_s, heading_rad, *, settings: BuildingDirectionSettings | None = None) -> np.ndarray:
    """[start, stop) index pairs (m, 2) of the straight stretches of an unwrapped heading.

    A sample is straight while the heading rate (``np.gradient``), averaged over
    ``settings.smoothing_s``, stays below ``settings.max_rate_radps``; runs lasting at least
    ``settings.min_duration_s`` (first to last sample) are kept.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times, s, increasing, about uniformly spaced (the window is in samples of the median spacing).
    heading_rad : array_like, shape (n,)
        Heading, rad clockwise from north, unwrapped.
    settings : BuildingDirectionSettings, optional

    Returns
    -------
    ndarray of int, shape (m, 2)
        Index pairs into ``t_s``, in time order; empty (0, 2) with fewer than 3 samples.
    """
    s = settings if settings is not None else BuildingDirectionSettings()
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    if t.size < 3:
        return np.zeros((0, 2), dtype=int)
    dt = float(np.median(np.diff(t)))
    rate = np.gradient(h, t)
    straight = np.abs(_moving_mean(rate, int(round(s.smoothing_s / dt)))) < s.max_rate_radps
    edges = np.diff(np.concatenate([[0], straight.view(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = t[stops - 1] - t[starts] >= s.min_duration_s
    return np.column_stack([starts[keep], stops[keep]]).astype(int)


def building_directions(t_s, heading_rad, *, settings: BuildingDirectionSettings | None = None) -> BuildingDirections:
    """The walk's dominant (grid) direction and how clear it is (see the module docstring).

    Parameters
    ----------
    t_s : array (n,)
    heading_rad : array (n,)
        Heading, rad clockwise from north (unwrapped), e.g. the smoothed heading without the prior.
    """
    s = settings if settings is not None else BuildingDirectionSettings()
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    if h.shape != t.shape:
        raise PdrkitError(f"'heading_rad' must have the shape of 't_s' {t.shape}; got {h.shape}")
    seg = straight_segments(t, h, settings=s)
    if seg.shape[0] == 0:
        return BuildingDirections(math.nan, 0.0, False, seg, np.zeros(0))
    heads = np.array([math.atan2(np.sin(h[a:b]).mean(), np.cos(h[a:b]).mean()) for a, b in seg])
    dur = t[seg[:, 1] - 1] - t[seg[:, 0]]
    z = np.sum(dur * np.exp(4j * heads)) / np.sum(dur)
    clarity = float(abs(z))
    grid = float(np.mod(np.angle(z) / 4.0, math.pi / 2))
    clear = clarity >= s.min_clarity and seg.shape[0] >= s.min_segments
    return BuildingDirections(grid, clarity, bool(clear), seg, heads)


def direction_prior(t_s, heading_rad, directions: BuildingDirections, *, settings: BuildingDirectionSettings | None = None):
    """Pseudo-measurements pulling straight stretches toward the nearest grid direction.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times, s, increasing: those :func:`building_directions` was given.
    heading_rad : array_like, shape (n,)
        The heading :func:`building_directions` was given (unwrapped, rad clockwise from north).
    directions : BuildingDirections
        Its result; its ``segments`` index ``t_s``.  A stretch whose mean heading is more than
        ``settings.capture_rad`` from the nearest grid direction is left out.
    settings : BuildingDirectionSettings, optional

    Returns
    -------
    z_rad, var_rad2 : arrays (n,)
        The grid direction on the branch of ``heading_rad`` (NaN) and its variance (inf) per sample;
        NaN / inf off the captured stretches, and everywhere when the directions are not clear.
        Per-sample variance is ``sigma_rad**2 * max(correlation_s / dt, 1)`` (one independent
        heading per ``correlation_s``, and never less than one sample's).
    """
    s = settings if settings is not None else BuildingDirectionSettings()
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    z = np.full(t.size, np.nan)
    var = np.full(t.size, np.inf)
    if not directions.clear or t.size < 2:
        return z, var
    quarter = math.pi / 2
    dt = float(np.median(np.diff(t)))
    per_sample = s.sigma_rad ** 2 * max(s.correlation_s / dt, 1.0)
    for (a, b), head in zip(directions.segments, directions.segment_heading_rad):
        k = round((head - directions.grid_rad) / quarter)
        target = directions.grid_rad + k * quarter
        off = math.remainder(head - target, 2 * math.pi)
        if abs(off) > s.capture_rad:
            continue
        seg_h = h[a:b]
        z[a:b] = seg_h - np.remainder(seg_h - target + math.pi, 2 * math.pi) + math.pi
        var[a:b] = per_sample
    return z, var
