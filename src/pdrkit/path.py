"""Dead reckoning: a walked track from step times, step lengths and headings.

Frame: local east/north in metres, heading in radians **clockwise from north** (compass convention),
so a step of length ``L`` along heading ``h`` moves ``east += L sin(h)``, ``north += L cos(h)``.
The track has one row at the start time ``t0_s`` (the origin), then one row per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._dsp import cumulative_trapezoid
from .angles import interp_heading, unwrap, wrap_pi_lower
from .arrays import as_vector
from .errors import PdrkitError

__all__ = [
    "Track",
    "dead_reckon",
    "track_from_heading",
    "source_tracks",
    "anchor_tracks",
]


@dataclass(frozen=True)
class Track:
    """A walked track in local east/north metres.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Times, seconds since the recording's first sample; non-decreasing.  Row 0 is the start.
    east_m, north_m : ndarray, shape (n,)
        Positions, metres east and north of the local origin.
    """

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t_s, dtype=float).reshape(-1)
        e = np.ascontiguousarray(self.east_m, dtype=float).reshape(-1)
        n = np.ascontiguousarray(self.north_m, dtype=float).reshape(-1)
        if not (t.shape == e.shape == n.shape):
            raise PdrkitError(
                f"Track: 't_s', 'east_m' and 'north_m' must have the same length; got {t.size}, {e.size}, {n.size}"
            )
        if t.size == 0:
            raise PdrkitError("Track: needs at least the start row, got 0 rows")
        if np.any(np.diff(t) < 0):
            raise PdrkitError("Track: 't_s' must be non-decreasing")
        for a in (t, e, n):
            a.flags.writeable = False
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "east_m", e)
        object.__setattr__(self, "north_m", n)

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def en_m(self) -> np.ndarray:
        """Positions as an (n, 2) array of (east, north) metres."""
        return np.column_stack([self.east_m, self.north_m])

    @property
    def cumulative_distance_m(self) -> np.ndarray:
        """Distance walked along the track up to each row, metres, shape (n,); 0 at the start."""
        seg = np.hypot(np.diff(self.east_m), np.diff(self.north_m))
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def path_length_m(self) -> float:
        """Total length of the track polyline, metres."""
        return float(self.cumulative_distance_m[-1])

    def position_at(self, t_s) -> np.ndarray:
        """Positions at times ``t_s`` (shape (m,)) by linear interpolation, (m, 2) metres.

        Times before the start hold the start position, times after the last step hold the end.

        Parameters
        ----------
        t_s : array_like, shape (m,) or scalar
            Query times, s, on the track's clock (flattened to 1-D).

        Returns
        -------
        ndarray, shape (m, 2)
            (east, north) positions, metres; a one-row track gives its start position at every time.
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        if len(self) == 1:
            return np.tile(self.en_m[0], (t.size, 1))
        return np.column_stack(
            [np.interp(t, self.t_s, self.east_m), np.interp(t, self.t_s, self.north_m)]
        )


def _interval_mean_heading(step_t, t0, ht, hu, max_interval_s):
    """Mean of the unwrapped heading over each step's interval (exact integral of the linear interpolant)."""
    # Cumulative trapezoid integral of the unwrapped heading, evaluated at arbitrary times by
    # integrating the piecewise-linear interpolant exactly.
    cum = cumulative_trapezoid(hu, ht)

    def integral(x):
        x = np.clip(x, ht[0], ht[-1])
        i = np.clip(np.searchsorted(ht, x, side="right") - 1, 0, max(ht.size - 2, 0))
        if ht.size == 1:
            return hu[0] * (x - ht[0])
        dt = x - ht[i]
        span = ht[i + 1] - ht[i]
        slope = np.divide(hu[i + 1] - hu[i], span, out=np.zeros_like(dt), where=span > 0)
        return cum[i] + hu[i] * dt + 0.5 * slope * dt * dt

    prev = np.concatenate([[t0], step_t[:-1]])
    start = np.maximum(prev, step_t - max_interval_s)
    width = step_t - start
    out = np.interp(step_t, ht, hu)
    # Outside the heading series the integral clips, so fall back to the instantaneous value there.
    inside = (width > 0) & (start >= ht[0]) & (step_t <= ht[-1])
    out[inside] = (integral(step_t[inside]) - integral(start[inside])) / width[inside]
    return out


def dead_reckon(
    step_t_s,
    step_length_m,
    step_heading_rad,
    *,
    t0_s: float = 0.0,
    origin_en_m=(0.0, 0.0),
) -> Track:
    """Integrate steps into a track: each step moves its length along its heading.

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s, non-decreasing.
    step_length_m : array_like, shape (n,) or scalar
        Step lengths, metres, >= 0 (a scalar is used for every step).
    step_heading_rad : array_like, shape (n,)
        Heading of each step, radians clockwise from north.
    t0_s : float
        Time of the start row, s; must not be after the first step.
    origin_en_m : (float, float)
        Start position (east, north), metres.

    Returns
    -------
    Track
        n + 1 rows: the start at ``t0_s`` and ``origin_en_m``, then the position after each step.

    Examples
    --------
    >>> import numpy as np
    >>> tr = dead_reckon([1.0, 2.0], 0.7, [0.0, np.pi / 2])
    >>> np.round(tr.en_m, 6).tolist()
    [[0.0, 0.0], [0.0, 0.7], [0.7, 0.7]]
    """
    t = as_vector("step_t_s", step_t_s)
    n = t.size
    length = as_vector("step_length_m", step_length_m, allow_scalar_for=n)
    heading = as_vector("step_heading_rad", step_heading_rad)
    if not (length.size == heading.size == n):
        raise PdrkitError(
            "'step_t_s', 'step_length_m' and 'step_heading_rad' must have the same length; "
            f"got {n}, {length.size}, {heading.size}"
        )
    for name, a in (("step_t_s", t), ("step_length_m", length), ("step_heading_rad", heading)):
        if not np.all(np.isfinite(a)):
            raise PdrkitError(f"'{name}' has {int(np.sum(~np.isfinite(a)))} non-finite values")
    if np.any(length < 0):
        raise PdrkitError(f"'step_length_m' must be >= 0, got minimum {length.min():g}")
    if np.any(np.diff(t) < 0):
        raise PdrkitError("'step_t_s' must be non-decreasing")
    t0 = float(t0_s)
    if not np.isfinite(t0):
        raise PdrkitError(f"'t0_s' must be finite, got {t0_s!r}")
    if n and t0 > t[0]:
        raise PdrkitError(f"'t0_s' ({t0:g} s) is after the first step ({t[0]:g} s)")
    origin = np.asarray(origin_en_m, dtype=float).reshape(-1)
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise PdrkitError(f"'origin_en_m' must be two finite numbers (east, north), got {origin_en_m!r}")
    east = origin[0] + np.concatenate([[0.0], np.cumsum(length * np.sin(heading))])
    north = origin[1] + np.concatenate([[0.0], np.cumsum(length * np.cos(heading))])
    return Track(np.concatenate([[t0], t]), east, north)


def track_from_heading(
    step_t_s,
    step_length_m,
    heading_t_s,
    heading_rad,
    *,
    t0_s: float = 0.0,
    origin_en_m=(0.0, 0.0),
    sampling: str = "instant",
    max_interval_s: float = 1.5,
) -> Track:
    """Dead-reckon steps along a heading time series.

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s.
    step_length_m : array_like, shape (n,) or scalar
        Step lengths, metres.
    heading_t_s, heading_rad : array_like, shape (m,)
        Heading series: times (s) and heading (radians clockwise from north, any wrapping).
    t0_s, origin_en_m
        Start row time (s) and position (east, north; m), as in :func:`dead_reckon`.
    sampling : {"instant", "interval_mean"}
        ``"instant"``: the heading at each step time (circular interpolation, see
        :func:`pdrkit.angles.interp_heading`).  ``"interval_mean"``: the mean heading over the interval since the
        previous step (at most ``max_interval_s`` long; for the first step, since ``t0_s``), which
        averages out the sway of a hand-held phone within a step.
    max_interval_s : float
        Longest averaging interval for ``"interval_mean"``, s (> 0); a pause before a step does not
        stretch its window.

    Returns
    -------
    Track
    """
    t = as_vector("step_t_s", step_t_s)
    ht = as_vector("heading_t_s", heading_t_s)
    h = as_vector("heading_rad", heading_rad)
    if sampling not in ("instant", "interval_mean"):
        raise PdrkitError(f"'sampling' must be 'instant' or 'interval_mean', got {sampling!r}")
    if not (max_interval_s > 0):
        raise PdrkitError(f"'max_interval_s' must be > 0 s, got {max_interval_s!r}")
    if t.size == 0:
        step_heading = np.zeros(0)
    elif sampling == "instant":
        step_heading = interp_heading(t, ht, h)
    else:
        if ht.shape != h.shape:
            raise PdrkitError(
                f"'heading_t_s' and 'heading_rad' must have the same length; got {ht.size} and {h.size}"
            )
        ok = np.isfinite(ht) & np.isfinite(h)
        if not np.any(ok):
            raise PdrkitError("'heading_rad' has no finite samples")
        if np.any(np.diff(ht[ok]) < 0):
            raise PdrkitError("'heading_t_s' must be non-decreasing")
        step_heading = wrap_pi_lower(
            _interval_mean_heading(t, float(t0_s), ht[ok], unwrap(h[ok]), float(max_interval_s))
        )
    return dead_reckon(t, step_length_m, step_heading, t0_s=t0_s, origin_en_m=origin_en_m)


# --------------------------------------------------------------------------------------------------
# Tracks of every heading source, and their anchoring at the first GPS fix


def source_tracks(step_t_s, step_length_m, heading, sources, *,
                  sampling: str = "interval_mean") -> tuple[dict[str, Track], list[str]]:
    """One track per available heading source, all with the same steps, starting at ``t_s = 0``
    (or at the first step when that comes earlier) at (0, 0).

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s.
    step_length_m : array_like, shape (n,)
        Step lengths, metres.
    heading : HeadingEstimate
        Headings on the grid ``heading.t_s`` (s); the series of source ``name`` is the attribute
        ``<name>_rad`` (radians clockwise from north; None when unavailable).
    sources : sequence of str
        Source names in track order (:data:`pdrkit.heading.HEADING_SOURCES`).
    sampling : {"instant", "interval_mean"}
        As in :func:`track_from_heading`.

    Returns
    -------
    tracks : dict of str to Track
        In ``sources`` order, only the sources whose series exists and has a finite value.
    skipped : list of str
        ``"track <name>: why"`` for each source with a series but no finite value.
    """
    t = np.asarray(step_t_s)
    lengths = np.asarray(step_length_m, dtype=float)
    t0 = min(0.0, float(t[0])) if t.size else 0.0
    tracks: dict[str, Track] = {}
    skipped: list[str] = []
    for name in sources:
        series = getattr(heading, f"{name}_rad", None)
        if series is None:
            continue
        series = np.asarray(series, dtype=float)
        if not np.any(np.isfinite(series)):
            skipped.append(f"track {name}: heading has no finite values")
            continue
        tracks[name] = track_from_heading(t, lengths, heading.t_s, series, t0_s=t0, sampling=sampling)
    return tracks, skipped


def anchor_tracks(tracks, t_fix_s: float) -> dict[str, Track]:
    """The tracks shifted so that each passes through (0, 0) at time ``t_fix_s`` (s).

    Used to put the local origin on the first GPS fix *at the fix's time*: when the fix arrives
    after the first steps, the start row sits where the walker was before them, not on the fix.
    A track already through (0, 0) then is returned as it is.

    Parameters
    ----------
    tracks : dict of str to Track
    t_fix_s : float
        Anchor time, s.

    Returns
    -------
    dict of str to Track
        A new dict, same keys and order.
    """
    out = {}
    for name, tr in tracks.items():
        shift = tr.position_at([t_fix_s])[0]
        out[name] = Track(tr.t_s, tr.east_m - shift[0], tr.north_m - shift[1]) if np.any(shift != 0) else tr
    return out
