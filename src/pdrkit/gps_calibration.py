"""Step-length self-calibration from the recording's own GPS fixes.

A walker's step length differs from the cross-person default by up to a fifth (long strides); a
recording made outdoors often carries its own reference: the phone's GPS.  This module fits the
walker's **gain** on the default step model, ``L_i = gain * model_i``, from the GPS displacement over
**walking stretches** (runs of steps without a pause, cut into pieces of about ``stretch_s``):

1. **Screen the fixes** (:func:`screen_fixes`): coordinates that are not finite or not latitudes and
   longitudes (``nan``, ``+-1e308``, ``(0, 0)``), fixes reporting a horizontal accuracy worse than
   ``max_accuracy_m``, and fixes that jump away from their neighbours (more than
   ``jump_sigma * accuracy`` plus ``jump_floor_m`` from the median position of the fixes within
   ``smoothing_s``) are dropped.
2. **GPS path** (:func:`gps_path_length`): the screened fixes are smoothed by an accuracy-weighted
   (``1 / accuracy^2``) moving mean over ``smoothing_s``, sampled every ``smoothing_s`` from a
   stretch's start to its end, and the polyline through those points is the stretch's GPS distance.
   Positions, not the receiver's speed: the Doppler speed is smoothed by the receiver and cuts
   corners; differenced raw fixes add their noise.
3. **Fit** (:func:`fit_gps_gain`): a stretch's ratio GPS distance / model distance; stretches
   whose implied GPS speed is not a walk's (over ``max_speed_mps``) or whose ratio is more than
   ``outlier_mads`` scaled MADs from the median are dropped (what remains of a jump or a teleport).
   The rest are fitted together, ``G_k = gain * M_k + error``, by generalised least squares with the
   errors **propagated from the fixes' stated accuracy** (:func:`stretch_covariance`): a stretch's
   GPS distance is in error by the position errors of its two end vertices along its direction,
   each of per-axis standard deviation ``accuracy / 1.51`` (Android's accuracy is the 68 %
   radius; for a circular normal error that radius is ``sqrt(-2 ln 0.32) = 1.51`` sigma), taken
   independent between vertices a stretch apart (conservative: GPS errors are correlated in time, which makes a
   displacement more accurate, not less); two consecutive stretches of a bout share a vertex, so
   their errors are anti-correlated and the sum over a bout has only its two ends' errors.  The
   gain's standard error follows; when the stretches scatter more than the stated accuracy
   allows (``chi^2 / dof > 1``) it is inflated by ``sqrt(chi^2 / dof)``.
4. **Trust**: the default model's own uncertainty for a walker it has not seen is ``prior_sd``
   (its leave-one-source-out RMS error); the GPS gain is used (``trusted``) only when it says more
   than the default does (``sd <= prior_sd``), at least ``min_stretches`` stretches and
   ``min_distance_m`` of GPS distance back it, it lies within ``gain_range`` (a step 0.6-1.6
   times the model's), the stretches scatter no more than the stated accuracy allows
   (``min_chi2_p``), and the receiver's own (Doppler) speed says the phone moved at the steps'
   pace.  Indoors the phone still reports 4-6 m "accuracy" while its positions wander and stall
   and its speed stays near 0 (the IPIN 2023 museum logs), so it is not trusted and
   :attr:`GpsCalibration.reason` says why.  (A minimum-variance combination of the GPS gain with
   the default's, ``1 +- prior_sd``, was tried: on the half-walk test it helped little, 7.2 to
   6.5 % median, and it pulled the outdoor walkers, whose GPS gains average 1.1, towards a default
   fitted on indoor waypoint distances, the whole-walk worst 3.7 to 9.7 %; the GPS gain is used as
   it is.)

Units: metres, seconds; the gain is dimensionless.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from .arrays import solve_symmetric_banded
from .errors import PdrkitError
from .geo import geodetic2local, valid_coordinates
from .recording import GpsFixes

__all__ = [
    "GpsCalibrationSettings",
    "GpsCalibration",
    "ScreenedFixes",
    "screen_fixes",
    "walking_stretches",
    "gps_path_length",
    "gps_displacement",
    "SIGMA_PER_ACCURACY",
    "stretch_covariance",
    "chi2_survival",
    "window_medians",
    "fit_gps_gain",
    "fit_walker_gain",
    "LengthChoice",
    "choose_lengths",
]


@dataclass(frozen=True)
class GpsCalibrationSettings:
    """Parameters of the GPS self-calibration (units in the names).

    Parameters
    ----------
    max_accuracy_m : float
        Fixes whose reported horizontal accuracy is worse (larger) are not used, m.  Default 15.
    assumed_accuracy_m : float
        Accuracy given to fixes that report none, m.  Default 10.
    jump_sigma, jump_floor_m : float
        A fix more than ``jump_sigma * accuracy + jump_floor_m`` from the median position of the
        fixes within ``smoothing_s`` of it is a jump and dropped.  Default 3 and 5 m.
    smoothing_s : float
        Width of the accuracy-weighted moving mean and spacing of the path's vertices, s.  Default 5.
    stretch_s : float
        Length of a walking stretch, s; a bout of steps is cut into pieces of about this length
        (at least ``stretch_s / 2``).  Default 20: about 28 m at a walk, so that a vertex error of
        a few metres is a tenth of a stretch (with 10 s stretches the per-stretch ratios of the
        outdoor dev walks scatter twice as much).
    max_step_gap_s : float
        Steps further apart than this end a bout (a pause), s.  Default 2.
    max_speed_mps : float
        A stretch whose GPS distance implies a faster speed is not a walk (or a jump), m/s.
        Default 3.5.
    outlier_mads : float
        Stretches whose ratio lies further from the median ratio than this many scaled MADs
        (``1.4826 * MAD``, at least ``0.05 * median``) are dropped.  Default 3.
    min_stretches : int
        Stretches needed for a trusted gain.  Default 2: the least with a degree of freedom to
        test their scatter against the stated accuracy (the standard error comes from the accuracy,
        not from the scatter, so more are not needed for it to mean something).
    min_distance_m, min_distance_accuracies : float
        GPS distance over the stretches used needed for a trusted gain: at least ``min_distance_m``
        and at least ``min_distance_accuracies`` times the median reported accuracy (a distance
        of ten accuracies has its two end errors at about a tenth of it).  Default 40 m and 10.
    min_chi2_p : float
        The stretches' scatter about the gain must be at least this probable under the stated
        accuracy (chi-square survival with ``k - 1`` degrees of freedom); below it the fixes are
        worse than they say (a stale fix repeated, positions wandering) and the gain is not
        trusted.  Default 0.01.
    prior_sd : float
        Relative uncertainty of the default model for a walker it was not fitted on: 0.13, the RMS
        of its leave-one-source-out errors on the dev corpus (30 walks, 6 sources, 13.1 %;
        ``benchmarks/step_length_models.py``).  The GPS gain is used only when its standard error
        is at most this.
    gain_range : tuple of float
        Plausible gains (the walker's steps relative to the default model's); a gain outside is
        not trusted.  Default (0.6, 1.6).
    """

    max_accuracy_m: float = 15.0
    assumed_accuracy_m: float = 10.0
    jump_sigma: float = 3.0
    jump_floor_m: float = 5.0
    smoothing_s: float = 5.0
    stretch_s: float = 20.0
    max_step_gap_s: float = 2.0
    max_speed_mps: float = 3.5
    outlier_mads: float = 3.0
    min_stretches: int = 2
    min_distance_m: float = 40.0
    min_distance_accuracies: float = 10.0
    min_chi2_p: float = 0.01
    prior_sd: float = 0.13
    gain_range: tuple = (0.6, 1.6)

    def __post_init__(self):
        for name in ("max_accuracy_m", "assumed_accuracy_m", "jump_sigma", "smoothing_s", "stretch_s",
                     "max_step_gap_s", "max_speed_mps", "outlier_mads", "min_chi2_p", "prior_sd"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
        if not (np.isfinite(self.jump_floor_m) and self.jump_floor_m >= 0):
            raise PdrkitError(f"'jump_floor_m' must be a length >= 0 m; got {self.jump_floor_m!r}")
        if not (isinstance(self.min_stretches, int) and self.min_stretches >= 2):
            raise PdrkitError(f"'min_stretches' must be an integer >= 2; got {self.min_stretches!r}")
        lo, hi = self.gain_range
        if not (0 < lo < 1 < hi):
            raise PdrkitError(f"'gain_range' must be (low, high) with 0 < low < 1 < high; got {self.gain_range!r}")


@dataclass(frozen=True)
class ScreenedFixes:
    """GPS fixes that passed :func:`screen_fixes`, in local metres.

    Attributes
    ----------
    t_s, east_m, north_m, accuracy_m : ndarray, shape (k,)
        Time (s), position east and north of ``origin`` (m), horizontal accuracy (m).
    origin : tuple of float
        (lat_deg, lon_deg) of the local frame: the median of the valid fixes.
    n_input : int
        Fixes given.
    dropped : dict of str to int
        Fixes dropped by reason: ``invalid`` (not a finite latitude/longitude, or (0, 0)),
        ``accuracy`` (worse than ``max_accuracy_m``), ``jump``.
    """

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    accuracy_m: np.ndarray
    origin: tuple
    n_input: int
    dropped: dict

    def __len__(self) -> int:
        return int(self.t_s.size)

    @functools.cached_property
    def cumulative_sums(self) -> tuple:
        """Cumulative sums (each with a leading 0) of the weights ``1 / accuracy^2``, of weight x
        east, weight x north and of the accuracy: every moving mean over the fixes is a difference
        of two entries.  Computed once per set of fixes, not once per stretch."""
        w = 1.0 / self.accuracy_m ** 2
        return tuple(np.concatenate([[0.0], np.cumsum(x)])
                     for x in (w, w * self.east_m, w * self.north_m, self.accuracy_m))


@dataclass(frozen=True)
class GpsCalibration:
    """What :func:`fit_gps_gain` found.

    Attributes
    ----------
    gain : float
        The walker's factor on the model's step lengths (dimensionless): the generalised-least-
        squares gain over the stretches; nan when no stretch was usable.
    gain_sd : float
        Its standard error (1 sigma, dimensionless), propagated from the fixes' stated accuracy and
        inflated by ``sqrt(chi2_dof)`` when that exceeds 1; nan when no stretch was usable.
    trusted : bool
        Whether the gain passed every check of :class:`GpsCalibrationSettings` (then the pipeline
        uses it).
    reason : str
        Why it is not trusted (empty when trusted).
    stretches_t_s : ndarray, shape (k, 2)
        Start and end time of every stretch used, s.
    gps_m, model_m : ndarray, shape (k,)
        GPS and model distance of those stretches, m: path lengths, or displacements (chords) when
        the fit had the steps' headings (``measure``).
    n_stretches_rejected : int
        Stretches left out (too fast for a walk, outliers, or too few fixes).
    median_accuracy_m : float
        Median reported accuracy of the fixes used, m (nan without any).
    fixes : ScreenedFixes or None
        The screened fixes (None when the recording had none).
    measure : {"displacement", "track-path", "path"}
        What was compared per stretch (:data:`MEASURES`): the GPS displacement with the
        dead-reckoned displacement, the smoothed GPS path with the dead-reckoned track's path smoothed
        alike (both with the steps' headings: a corner cuts both sides alike), or the GPS path with
        the summed step lengths (no heading; the smoothed GPS path cuts corners, the steps do not).
    chi2_dof : float
        The stretches' scatter about ``gain`` against the stated accuracy (chi-square per
        degree of freedom; about 1 or less when the accuracy is honest); nan with one stretch.
    """

    gain: float
    gain_sd: float
    trusted: bool
    reason: str
    stretches_t_s: np.ndarray
    gps_m: np.ndarray
    model_m: np.ndarray
    n_stretches_rejected: int
    median_accuracy_m: float
    fixes: ScreenedFixes | None = None
    measure: str = "path"
    chi2_dof: float = float("nan")

    @property
    def n_stretches(self) -> int:
        return int(self.gps_m.size)

    @property
    def gps_distance_m(self) -> float:
        """GPS distance over the stretches used, m."""
        return float(np.sum(self.gps_m))

    def note(self) -> str:
        """One line for ``notes``: the gain, its uncertainty and the stretches, or why it was not used."""
        if self.trusted:
            return (f"distance: GPS-calibrated, gain {self.gain:.3f} +- {self.gain_sd:.3f} on the default model "
                    f"from {self.n_stretches} walking stretches ({self.gps_distance_m:.0f} m of GPS {_MEASURE_WORDS[self.measure]}, "
                    f"median accuracy {self.median_accuracy_m:.1f} m; {self.n_stretches_rejected} stretches left out)")
        return f"distance: not GPS-calibrated: {self.reason}"


def _window_index(t: np.ndarray, half_s: float):
    """For each sample, the [lo, hi) range of samples within ``half_s`` of it (t sorted)."""
    return np.searchsorted(t, t - half_s, side="left"), np.searchsorted(t, t + half_s, side="right")


#: Rows of the padded window table :func:`window_medians` sorts at once (bounds its memory).
_MEDIAN_CHUNK = 20_000


def window_medians(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``np.median(x[lo[i]:hi[i]])`` for every ``i`` (each window non-empty), without a Python loop.

    The windows are laid out as rows padded with ``inf``, sorted, and the middle element (odd
    counts) or the mean of the two middle ones (even counts) is taken: the values ``np.median``
    gives, bit for bit.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Values (finite: an ``inf`` would be taken for padding).
    lo, hi : ndarray of int, shape (n,)
        Window bounds into ``x``, ``0 <= lo[i] < hi[i] <= n`` (e.g. samples within a time of each
        sample); one window per element of ``x``.

    Returns
    -------
    ndarray, shape (n,)
        The median of each window.
    """
    out = np.empty(x.size)
    for s0 in range(0, x.size, _MEDIAN_CHUNK):
        sl = slice(s0, min(s0 + _MEDIAN_CHUNK, x.size))
        k = hi[sl] - lo[sl]
        cols = np.arange(int(k.max()))
        vals = np.where(cols < k[:, None], x[np.minimum(lo[sl, None] + cols, x.size - 1)], np.inf)
        vals.sort(axis=1)
        rows, mid = np.arange(k.size), k // 2
        even = (vals[rows, np.maximum(mid - 1, 0)] + vals[rows, mid]) / 2
        out[sl] = np.where(k % 2 == 1, vals[rows, mid], even)
    return out


def screen_fixes(gps: GpsFixes, settings: GpsCalibrationSettings | None = None) -> ScreenedFixes:
    """Drop invalid, inaccurate and jumping fixes; the rest in local metres.

    Parameters
    ----------
    gps : GpsFixes
        The recording's fixes (any values: non-finite, out-of-range and ``+-1e308`` coordinates are
        dropped, not an error).
    settings : GpsCalibrationSettings, optional

    Returns
    -------
    ScreenedFixes
    """
    s = settings or GpsCalibrationSettings()
    t = np.asarray(gps.t_s, float)
    lat, lon = np.asarray(gps.lat_deg, float), np.asarray(gps.lon_deg, float)
    acc = np.asarray(gps.accuracy_m, float).copy()
    with np.errstate(invalid="ignore"):
        acc[~(np.isfinite(acc) & (acc > 0))] = s.assumed_accuracy_m
    valid = valid_coordinates(lat, lon) & np.isfinite(t)
    good_acc = acc <= s.max_accuracy_m
    dropped = {"invalid": int(np.count_nonzero(~valid)), "accuracy": int(np.count_nonzero(valid & ~good_acc))}
    keep = valid & good_acc
    empty = np.zeros(0)
    if not np.any(keep):
        dropped["jump"] = 0
        return ScreenedFixes(empty, empty, empty, empty, (np.nan, np.nan), int(t.size), dropped)
    order = np.argsort(t[keep], kind="stable")
    t, lat, lon, acc = (x[keep][order] for x in (t, lat, lon, acc))
    origin = (float(np.median(lat)), _median_longitude(lon))
    e, n, _ = geodetic2local(lat, lon, None, origin[0], origin[1], 0.0)
    lo, hi = _window_index(t, s.smoothing_s)
    med_e, med_n = window_medians(e, lo, hi), window_medians(n, lo, hi)
    ok = np.hypot(e - med_e, n - med_n) <= s.jump_sigma * acc + s.jump_floor_m
    dropped["jump"] = int(np.count_nonzero(~ok))
    return ScreenedFixes(t[ok], e[ok], n[ok], acc[ok], origin, int(np.asarray(gps.t_s).size), dropped)


def _smoothed(fixes: ScreenedFixes, at_t_s: np.ndarray, half_s: float):
    """Accuracy-weighted moving mean of the positions at times ``at_t_s``; (east, north, mean
    accuracy, fixes in window), nan where no fix lies within ``half_s``."""
    t = fixes.t_s
    lo = np.searchsorted(t, at_t_s - half_s, side="left")
    hi = np.searchsorted(t, at_t_s + half_s, side="right")
    cw, ce, cn, ca = fixes.cumulative_sums
    count = hi - lo
    sw = cw[hi] - cw[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(count > 0, (ce[hi] - ce[lo]) / sw, np.nan)
        n = np.where(count > 0, (cn[hi] - cn[lo]) / sw, np.nan)
        a = np.where(count > 0, (ca[hi] - ca[lo]) / np.maximum(count, 1), np.nan)
    return e, n, a, count


def _vertex_times(t0_s: float, t1_s: float, spacing_s: float) -> np.ndarray:
    k = max(1, int(round((t1_s - t0_s) / spacing_s)))
    return np.linspace(t0_s, t1_s, k + 1)


def _gps_polyline(fixes: ScreenedFixes, vertex_t_s: np.ndarray, smoothing_s: float):
    """The smoothed GPS polyline through ``vertex_t_s``: ``(length m, its segments' east and north
    steps m, each vertex's mean accuracy m)``, or None when a vertex has no fix within
    ``smoothing_s / 2``.  The one definition of a GPS distance: path lengths, chords (two vertices)
    and the calibration's stretches."""
    e, n, a, count = _smoothed(fixes, vertex_t_s, smoothing_s / 2)
    if np.any(count == 0):
        return None
    de, dn = np.diff(e), np.diff(n)
    return float(np.sum(np.hypot(de, dn))), de, dn, a


def gps_path_length(fixes: ScreenedFixes, t0_s: float, t1_s: float, *, smoothing_s: float = 5.0) -> tuple[float, float]:
    """GPS path length between two times: the reference distance of ``docs/metrics.md``.

    The screened fixes are smoothed by an accuracy-weighted (``1 / accuracy^2``) moving mean of
    width ``smoothing_s`` centred on each vertex; the vertices are spaced evenly, as close to
    ``smoothing_s`` apart as fits, from ``t0_s`` to ``t1_s`` (both included); the length is that of
    the polyline through them.

    Parameters
    ----------
    fixes : ScreenedFixes
    t0_s, t1_s : float
        Start and end, s on the recording's clock, ``t1_s > t0_s``.
    smoothing_s : float
        Window width and vertex spacing, s.

    Returns
    -------
    length_m : float
        Path length, m; nan when a vertex has no fix within ``smoothing_s / 2``.
    accuracy_m : float
        Mean reported accuracy of the fixes around the vertices, m.
    """
    if not (np.isfinite(t0_s) and np.isfinite(t1_s) and t1_s > t0_s):
        raise PdrkitError(f"'t1_s' must be after 't0_s'; got {t0_s!r} and {t1_s!r}")
    line = _gps_polyline(fixes, _vertex_times(t0_s, t1_s, smoothing_s), smoothing_s)
    return (float("nan"), float("nan")) if line is None else (line[0], float(np.mean(line[3])))


def walking_stretches(step_t_s, *, stretch_s: float = 20.0, max_step_gap_s: float = 2.0) -> np.ndarray:
    """Walking stretches: bouts of steps (no gap over ``max_step_gap_s``) cut into pieces of about
    ``stretch_s``.

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s, increasing.
    stretch_s, max_step_gap_s : float
        Target stretch length and the longest gap inside a bout, s.

    Returns
    -------
    ndarray of int, shape (k, 2)
        ``[first, last]`` step index of each stretch; a stretch spans from step ``first`` to step
        ``last`` and its distance is that of steps ``first + 1 .. last`` (a step ends at its time).
        Bouts shorter than ``stretch_s / 2`` give none.
    """
    t = np.asarray(step_t_s, float)
    if t.size < 2:
        return np.zeros((0, 2), int)
    breaks = np.flatnonzero(np.diff(t) > max_step_gap_s)
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, t.size - 1]
    out = []
    for a, b in zip(starts, ends):
        span = t[b] - t[a]
        if span < stretch_s / 2:
            continue
        k = max(1, int(round(span / stretch_s)))
        edges = np.searchsorted(t[a : b + 1], t[a] + span * np.arange(k + 1) / k) + a
        edges[-1] = b
        edges = np.unique(np.minimum(edges, b))
        out.extend(zip(edges[:-1], edges[1:]))
    return np.array(out, int).reshape(-1, 2)


def gps_displacement(fixes: ScreenedFixes, t0_s: float, t1_s: float, *, smoothing_s: float = 5.0) -> tuple[float, float]:
    """GPS displacement between two times: the distance between the smoothed positions (the
    accuracy-weighted moving mean of :func:`gps_path_length`) at ``t0_s`` and at ``t1_s``.

    Parameters
    ----------
    fixes : ScreenedFixes
        Screened fixes (:func:`screen_fixes`), local metres.
    t0_s, t1_s : float
        Start and end, s on the recording's clock, ``t1_s > t0_s``.
    smoothing_s : float
        Width of the moving mean centred on each end, s.

    Returns
    -------
    length_m : float
        Straight-line distance, m; nan when either end has no fix within ``smoothing_s / 2``.
    accuracy_m : float
        Mean reported accuracy of the fixes around the two ends, m (nan with ``length_m``).

    Raises
    ------
    PdrkitError
        ``t0_s`` or ``t1_s`` not finite, or ``t1_s <= t0_s``.
    """
    if not (np.isfinite(t0_s) and np.isfinite(t1_s) and t1_s > t0_s):
        raise PdrkitError(f"'t1_s' must be after 't0_s'; got {t0_s!r} and {t1_s!r}")
    line = _gps_polyline(fixes, np.array([t0_s, t1_s]), smoothing_s)
    return (float("nan"), float("nan")) if line is None else (line[0], float(np.mean(line[3])))


#: Per-axis standard deviation of a position error whose 68 % radius (Android's ``accuracy``) is 1:
#: for a circular normal error ``P(r < R) = 1 - exp(-R^2 / 2 sigma^2) = 0.68``.
SIGMA_PER_ACCURACY = 1.0 / np.sqrt(-2.0 * np.log(0.32))

#: Columns of the per-stretch table of :func:`_stretch_rows`.
_T0, _T1, _GPS, _MODEL, _ACC, _ACC0, _ACC1, _U0E, _U0N, _U1E, _U1N, _FIRST, _LAST = range(13)


#: What a stretch's GPS distance is compared with (``GpsCalibration.measure``): ``"displacement"``,
#: the GPS chord with the dead-reckoned chord (needs the steps' headings); ``"track-path"``, the
#: smoothed GPS path with the dead-reckoned track's path smoothed exactly alike (needs the headings;
#: both cut a corner alike, where the summed step lengths do not: on a simulated walk turning every
#: 4 s the plain path's gain was 22-29 % low; the fixes' noise still lengthens the GPS path and not the
#: track's, +4 % at 2 m of white noise); ``"path"``, the smoothed GPS path with the summed step
#: lengths (no heading).
MEASURES = ("displacement", "track-path", "path")
_MEASURE_WORDS = {"displacement": "displacement", "path": "path",
                  "track-path": "path, against the dead-reckoned track's smoothed alike"}

#: A step's motion takes at most this long before its time, s: after a pause the dead-reckoned
#: position holds still until then (:func:`_track_at_fixes`).
_STEP_MOTION_S = 1.0


def _track_at_fixes(t, ce, cn, fixes: ScreenedFixes) -> ScreenedFixes:
    """The dead-reckoned positions (``ce``, ``cn``: cumulative east and north, a leading 0, after each
    step at times ``t``) at the fixes' times, as fixes with the fixes' own accuracies: smoothed by
    :func:`_gps_polyline`, the track's path cuts each corner as the GPS path does.  Between steps the
    position moves linearly; before a step that follows a pause (or the first) it holds still until
    ``_STEP_MOTION_S`` before the step."""
    gap = np.diff(t, prepend=-np.inf)
    hold = gap > _STEP_MOTION_S  # these steps start moving _STEP_MOTION_S before their time
    kt = np.concatenate([t[hold] - _STEP_MOTION_S, t])
    ke = np.concatenate([ce[:-1][hold], ce[1:]])
    kn = np.concatenate([cn[:-1][hold], cn[1:]])
    order = np.argsort(kt, kind="stable")
    kt, ke, kn = kt[order], ke[order], kn[order]
    return dataclasses.replace(fixes, east_m=np.interp(fixes.t_s, kt, ke), north_m=np.interp(fixes.t_s, kt, kn))


def _stretch_rows(t, L, heading, fixes, stretches, s: GpsCalibrationSettings, measure: str) -> np.ndarray:
    """Per stretch: start, end (s), GPS distance, model distance (m), mean accuracy, accuracy at the
    start and end vertex (m), unit direction of the GPS path leaving the start and reaching the end
    (east, north), first and last step index.  ``measure`` (:data:`MEASURES`): chords, or path lengths:
    the model's the summed step lengths (``"path"``, no headings), or the dead-reckoned track's path
    smoothed exactly as the GPS path is (``"track-path"``: the same fixes' times, weights and vertices)."""
    rows = []
    cum = np.concatenate([[0.0], np.cumsum(L)])
    if heading is not None:
        ce = np.concatenate([[0.0], np.cumsum(L * np.sin(heading))])
        cn = np.concatenate([[0.0], np.cumsum(L * np.cos(heading))])
        track = _track_at_fixes(t, ce, cn, fixes) if measure == "track-path" else None
    for a, b in stretches:
        if measure != "displacement":
            vt = _vertex_times(t[a], t[b], s.smoothing_s)
            if measure == "path":
                d_model = cum[b + 1] - cum[a + 1]
            else:
                line = _gps_polyline(track, vt, s.smoothing_s)
                d_model = np.nan if line is None else line[0]
        else:
            vt = np.array([t[a], t[b]])
            d_model = float(np.hypot(ce[b + 1] - ce[a + 1], cn[b + 1] - cn[a + 1]))
        line = _gps_polyline(fixes, vt, s.smoothing_s)
        if line is None:
            rows.append((t[a], t[b], np.nan, d_model, np.nan, np.nan, np.nan, 0, 0, 0, 0, a, b))
            continue
        d_gps, de, dn, acc = line
        seg = np.maximum(np.hypot(de, dn), 1e-9)
        rows.append((t[a], t[b], d_gps, d_model, float(np.mean(acc)), acc[0], acc[-1],
                     de[0] / seg[0], dn[0] / seg[0], de[-1] / seg[-1], dn[-1] / seg[-1], a, b))
    return np.array(rows, float).reshape(-1, 13)


def stretch_covariance(rows: np.ndarray) -> np.ndarray:
    """Covariance of the stretches' GPS distances propagated from the fixes' stated accuracy, m^2.

    Stretch ``k`` runs from vertex ``v0`` to ``v1``; to first order its GPS distance is in error by
    ``u1 . e(v1) - u0 . e(v0)``, with ``u0``, ``u1`` the directions of its path at the two vertices
    and ``e`` a vertex's position error, per-axis standard deviation ``SIGMA_PER_ACCURACY *
    accuracy``, independent between vertices.  So the variance is ``sigma0^2 + sigma1^2`` and two
    consecutive stretches of a bout (the end of one is the start of the next) covary by
    ``-(u1_k . u0_(k+1)) sigma^2`` of their shared vertex.

    Left out, for path lengths: each interior vertex moves the length by ``(u_in - u_out) . e``, which
    adds ``|u_in - u_out|^2 sigma^2`` (0 on a straight stretch, ``2 sigma^2`` at a sharp right angle).
    The true path's bends are unknown and the smoothed fixes' bends are mostly their noise (a straight
    walk's noisy vertices bend at every vertex, a stalled fix's staircase at every step of it), so
    taking them from the fixes would make the scatter test blind to stale fixes; the path-length
    standard error is therefore an underestimate on stretches that turn (chords, the measure used
    with a heading, have no interior vertex).

    Parameters
    ----------
    rows : ndarray, shape (k, 13)
        The per-stretch table of the fit (times, distances, end accuracies, end directions, step
        indices).

    Returns
    -------
    ndarray, shape (k, k)
        Symmetric, tridiagonal.
    """
    diag, off = _stretch_bands(rows)
    cov = np.diag(diag)
    i = np.arange(off.size)
    cov[i, i + 1] = off
    cov[i + 1, i] = off
    return cov


def _stretch_bands(rows: np.ndarray):
    """The diagonal (k,) and the first off-diagonal (k - 1,) of :func:`stretch_covariance`."""
    s0 = SIGMA_PER_ACCURACY * rows[:, _ACC0]
    s1 = SIGMA_PER_ACCURACY * rows[:, _ACC1]
    shared = rows[:-1, _LAST] == rows[1:, _FIRST]
    cos = rows[:-1, _U1E] * rows[1:, _U0E] + rows[:-1, _U1N] * rows[1:, _U0N]
    sv2 = (0.5 * (s1[:-1] + s0[1:])) ** 2
    return s0 ** 2 + s1 ** 2, np.where(shared, -cos * sv2, 0.0)


#: Up to this many stretches the covariance is solved dense; above it (a long recording: 20 s
#: stretches, about 5.5 h of walking), as the tridiagonal matrix it is.  Two dense solves cost
#: 2 k^3 / 3 flops (1800 stretches: 0.7 s); the banded ones O(k), but they import scipy.linalg
#: (0.4 s, once), so they pay from about 1000 stretches.
_DENSE_MAX_STRETCHES = 1000


def _cov_solve(rows: np.ndarray):
    """``x -> cov^-1 x`` for the stretches' covariance (:func:`stretch_covariance`)."""
    k = rows.shape[0]
    if k <= _DENSE_MAX_STRETCHES:
        cov = stretch_covariance(rows)
        return lambda x: np.linalg.solve(cov, x)
    bands = _stretch_bands(rows)
    return lambda x: solve_symmetric_banded(bands, x)


def chi2_survival(x: float, dof: int) -> float:
    """``P(X >= x)`` for ``X`` chi-square distributed with ``dof`` degrees of freedom.

    The closed form of the regularised upper incomplete gamma function at half-integer order:
    ``exp(-x/2) sum_(i < dof/2) (x/2)^i / i!`` for even ``dof``; for odd ``dof``,
    ``erfc(sqrt(x/2))`` plus ``exp(-x/2) sum_(i < (dof-1)/2) (x/2)^(i+1/2) / Gamma(i + 3/2)``.
    (``scipy.special.chdtrc`` computes the same, and the tests pin it to that; it is written out
    here because ``pdrkit run`` does not import scipy on recordings under about 3 h, `tests/test_cli.py`.)

    Parameters
    ----------
    x : float
        Chi-square value, >= 0.
    dof : int
        Degrees of freedom, >= 1.
    """
    if not (isinstance(dof, (int, np.integer)) and dof >= 1):
        raise PdrkitError(f"'dof' must be an integer >= 1; got {dof!r}")
    if math.isnan(x):
        return math.nan
    if math.isinf(x) and x > 0:
        return 0.0
    h = max(float(x), 0.0) / 2.0
    if dof % 2 == 0:
        if h == 0:
            return 1.0
        # each term is a Poisson probability (<= 1): summed in that form, no overflow at any dof
        return float(min(1.0, sum(math.exp(i * math.log(h) - math.lgamma(i + 1) - h) for i in range(dof // 2))))
    if h == 0:
        return 1.0
    terms = (math.exp((i + 0.5) * math.log(h) - math.lgamma(i + 1.5) - h) for i in range((dof - 1) // 2))
    return float(min(1.0, math.erfc(math.sqrt(h)) + sum(terms)))


def _outliers(gps_m, model_m, s: GpsCalibrationSettings) -> np.ndarray:
    """Inliers of the per-stretch ratios (within ``outlier_mads`` scaled MADs of their median)."""
    r = gps_m / model_m
    med = float(np.median(r))
    scale = max(1.4826 * float(np.median(np.abs(r - med))), 0.05 * abs(med))
    return np.abs(r - med) <= s.outlier_mads * scale


def _gls_gain(rows: np.ndarray):
    """Generalised least squares of ``G = gain * M`` with :func:`stretch_covariance`; (gain, its
    standard error inflated by ``sqrt(chi^2 / dof)`` when that exceeds 1, chi^2 / dof)."""
    g, m = rows[:, _GPS], rows[:, _MODEL]
    solve = _cov_solve(rows)
    ci_m = solve(m)
    info = float(m @ ci_m)
    gain = float(ci_m @ g) / info
    k = g.size
    if k < 2:
        return gain, float(np.sqrt(1.0 / info)), float("nan")
    r = g - gain * m
    chi2_dof = float(r @ solve(r)) / (k - 1)
    return gain, float(np.sqrt(max(1.0, chi2_dof) / info)), chi2_dof


def _median_longitude(lon: np.ndarray) -> float:
    """The median of longitudes ``lon`` (deg, -180..180): across the antimeridian, taken about the
    first (the plain median of fixes on both sides of +-180 is near 0, on the far side of the Earth)."""
    if np.ptp(lon) <= 180.0:
        return float(np.median(lon))
    rel = (lon - lon[0] + 180.0) % 360.0 - 180.0
    return float((lon[0] + np.median(rel) + 180.0) % 360.0 - 180.0)


def fit_gps_gain(step_t_s, model_lengths_m, gps: GpsFixes | None, settings: GpsCalibrationSettings | None = None,
                 *, t_range_s: tuple | None = None, step_heading_rad=None, measure: str | None = None) -> GpsCalibration:
    """Fit the walker's gain on the model's step lengths from the GPS over walking stretches.

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s (``StepDetection.t_s``).
    model_lengths_m : array_like, shape (n,)
        The default model's length of each step, m.
    gps : GpsFixes or None
        The recording's fixes.
    settings : GpsCalibrationSettings, optional
    t_range_s : (float, float), optional
        Use only steps and fixes in this time range, s (the half-walk test calibrates on a first
        half).
    step_heading_rad : array_like, shape (n,), optional
        Heading of each step, rad (any north: only the shape of the track counts).  Given, each
        stretch compares displacements (chords) instead of path lengths (``measure``).
    measure : {"displacement", "track-path", "path"}, optional
        What each stretch compares (:data:`MEASURES`); default ``"displacement"`` with
        ``step_heading_rad``, else ``"path"`` (which ignores any headings).

    Returns
    -------
    GpsCalibration
        ``trusted`` says whether to use ``gain``; ``reason`` says why not.

    Raises
    ------
    PdrkitError
        ``step_t_s`` and ``model_lengths_m`` differ in length.
    """
    s = settings or GpsCalibrationSettings()
    t = np.asarray(step_t_s, float)
    L = np.asarray(model_lengths_m, float)
    if t.shape != L.shape:
        raise PdrkitError(f"'step_t_s' and 'model_lengths_m' must have the same length; got {t.size} and {L.size}")
    h = None if step_heading_rad is None else np.asarray(step_heading_rad, float)
    if h is not None and (h.shape != t.shape or not np.all(np.isfinite(h))):
        raise PdrkitError(f"'step_heading_rad' must hold {t.size} finite headings; got shape {h.shape}")
    if gps is not None and t_range_s is not None:
        keep = (np.asarray(gps.t_s) >= t_range_s[0]) & (np.asarray(gps.t_s) <= t_range_s[1])
        gps = GpsFixes(**{k: np.asarray(getattr(gps, k))[keep] for k in GpsFixes.__dataclass_fields__})
    if t_range_s is not None:
        m = (t >= t_range_s[0]) & (t <= t_range_s[1])
        t, L = t[m], L[m]
        h = None if h is None else h[m]
    none = np.zeros(0)
    if measure is None:
        measure = "path" if h is None else "displacement"
    elif measure not in MEASURES or (measure != "path" and h is None):
        raise PdrkitError(f"'measure' must be 'path', or 'displacement' or 'track-path' with 'step_heading_rad'; "
                          f"got {measure!r}")
    if measure == "path":
        h = None

    def fail(reason, fixes=None, rejected=0, gain=float("nan"), sd=float("nan"), st=None, g=none, mm=none, acc=float("nan")):
        return GpsCalibration(gain, sd, False, reason, np.zeros((0, 2)) if st is None else st, g, mm, rejected, acc, fixes,
                              measure)

    if gps is None or len(gps) == 0:
        return fail("the recording has no GPS fixes")
    fixes = screen_fixes(gps, s)
    if len(fixes) < 2:
        return fail(f"{len(fixes)} of {fixes.n_input} GPS fixes usable ({_dropped_text(fixes)})", fixes)
    st = walking_stretches(t, stretch_s=s.stretch_s, max_step_gap_s=s.max_step_gap_s)
    rows = _stretch_rows(t, L, h, fixes, st, s, measure)
    usable = np.isfinite(rows[:, _GPS]) & (rows[:, _MODEL] > 0)
    usable &= rows[:, _GPS] <= s.max_speed_mps * (rows[:, _T1] - rows[:, _T0])
    rows_u = rows[usable]
    rejected = int(rows.shape[0] - rows_u.shape[0])
    if rows_u.shape[0] < 2:
        return fail(f"{rows_u.shape[0]} walking stretch(es) of about {s.stretch_s:g} s with GPS fixes "
                    f"(of {rows.shape[0]}; fixes: {_dropped_text(fixes)})", fixes, rejected)
    inl = _outliers(rows_u[:, _GPS], rows_u[:, _MODEL], s)
    used = rows_u[inl]
    rejected += int(np.count_nonzero(~inl))
    gain, sd, chi2_dof = _gls_gain(used)
    med_acc = float(np.median(fixes.accuracy_m))
    reason = _distrust(gain, sd, chi2_dof, used, med_acc, s) or _not_moving(gps, used, t, L, s)
    return GpsCalibration(gain, sd, not reason, reason, used[:, :2], used[:, _GPS], used[:, _MODEL], rejected, med_acc,
                          fixes, measure, chi2_dof)


def _dropped_text(fixes: ScreenedFixes) -> str:
    parts = [f"{v} {k}" for k, v in fixes.dropped.items() if v]
    return "dropped " + ", ".join(parts) if parts else "none dropped"


def _not_moving(gps: GpsFixes, used: np.ndarray, t, L, s: GpsCalibrationSettings) -> str:
    """'' unless the receiver's own (Doppler) speed over the stretches used says the phone was not
    moving at the steps' pace (less than ``gain_range[0]`` of it): indoors a phone keeps reporting
    positions of a few metres' "accuracy" while its speed is 0 and the steps go on (the IPIN 2023
    logs).  Fixes without a speed are not judged, nor a speed that is 0 at every fix (some phones
    write 0 when they have no Doppler speed)."""
    ft = np.asarray(gps.t_s, float)
    sp = np.asarray(gps.speed_mps, float)
    inside = np.zeros(ft.size, bool)
    cum = np.concatenate([[0.0], np.cumsum(L)])
    walked = 0.0
    for t0, t1, a, b in used[:, [_T0, _T1, _FIRST, _LAST]]:
        inside |= (ft >= t0) & (ft <= t1)
        walked += cum[int(b) + 1] - cum[int(a) + 1]
    with np.errstate(invalid="ignore"):
        sp = sp[inside & np.isfinite(sp) & (sp >= 0) & (sp < 1e3)]
    if sp.size < 2 or not np.any(sp > 0):
        return ""
    pace = walked / float(np.sum(used[:, _T1] - used[:, _T0]))
    receiver = float(np.median(sp))
    if receiver < s.gain_range[0] * pace:
        return (f"the receiver's own speed (median {receiver:.2f} m/s over the walking stretches) is not the "
                f"steps' pace ({pace:.2f} m/s): its positions do not track the walk")
    return ""


def _distrust(gain, sd, chi2_dof, used, med_acc, s: GpsCalibrationSettings) -> str:
    """Why a fitted GPS gain is not to be used ('' when it is)."""
    lo, hi = s.gain_range
    dist = float(np.sum(used[:, _GPS]))
    if used.shape[0] < s.min_stretches:
        return f"{used.shape[0]} consistent walking stretches with GPS, {s.min_stretches} needed"
    need = max(s.min_distance_m, s.min_distance_accuracies * med_acc)
    if dist < need:
        return (f"{dist:.0f} m of GPS path over the walking stretches, {need:.0f} m needed "
                f"(median accuracy {med_acc:.1f} m)")
    if not (lo <= gain <= hi):
        return (f"gain {gain:.3f} outside the plausible {lo:g}-{hi:g} (GPS positions do not follow the steps; "
                f"median accuracy {med_acc:.1f} m)")
    dof = used.shape[0] - 1
    if dof >= 1 and not chi2_survival(chi2_dof * dof, dof) >= s.min_chi2_p:  # a non-finite chi-square fails too
        return (f"the walking stretches scatter {np.sqrt(chi2_dof):.1f} x what the fixes' stated accuracy allows "
                f"(chi-square {chi2_dof * dof:.1f} on {dof} degrees of freedom; median accuracy {med_acc:.1f} m)")
    if not (np.isfinite(sd) and sd <= s.prior_sd):
        scatter = f", stretches scatter {np.sqrt(chi2_dof):.1f} x the stated accuracy" if chi2_dof > 1 else ""
        return (f"GPS gain {gain:.3f} +- {sd:.3f} no better than the default model's +- {s.prior_sd:g} "
                f"(median accuracy {med_acc:.1f} m over {dist:.0f} m{scatter})")
    return ""


@dataclass(frozen=True)
class LengthChoice:
    """Which step lengths a run uses, and why (:func:`choose_lengths`).

    Attributes
    ----------
    lengths_m : ndarray, shape (n_steps,)
        The lengths used for ``distance_m`` and the track, m.
    source : str
        ``profile`` (a calibrated profile was given), ``gps-calibrated`` (the default model times
        a trusted GPS gain) or ``default`` (the default model).
    calibration : GpsCalibration or None
        The GPS fit (also when not trusted, or not used because a profile was given); None without
        GPS fixes or steps.
    note : str
        One line for the run's ``notes`` ('' when there is nothing to say).
    """

    lengths_m: np.ndarray
    source: str
    calibration: GpsCalibration | None
    note: str


def fit_walker_gain(step_t_s, model_lengths_m, gps: GpsFixes, settings: GpsCalibrationSettings | None = None, *,
                    step_heading_rad=None, t_range_s: tuple | None = None) -> GpsCalibration:
    """The gain :func:`choose_lengths` uses: fitted on displacements when the steps' headings are
    given (unbiased at corners, but a heading's shape errors scatter them); when that gives no
    trusted gain, on the GPS path against the dead-reckoned track's path smoothed alike (``measure``
    ``"track-path"``: a long chord is not needed, and a corner cuts both); then, or without a heading,
    on the GPS path against the summed step lengths (short where the walk turns: a simulated walk
    turning every 4 s came out 22-29 % short that way).  Arguments as in :func:`fit_gps_gain`.

    Parameters
    ----------
    step_t_s : array_like, shape (n,)
        Step times, s.
    model_lengths_m : array_like, shape (n,)
        The default model's length of each step, m.
    gps : GpsFixes
        The recording's fixes.
    settings : GpsCalibrationSettings, optional
    step_heading_rad : array_like, shape (n,), optional
        Heading of each step, rad (any north); None fits on path lengths only.
    t_range_s : (float, float), optional
        Use only steps and fixes in this time range, s.

    Returns
    -------
    GpsCalibration
        The first trusted of the displacement, track-path and path fits (the path fit alone without
        a heading); else the (untrusted) displacement fit, or path fit without a heading.

    Raises
    ------
    PdrkitError
        ``step_t_s`` and ``model_lengths_m`` differ in length, or ``step_heading_rad`` does not hold
        n finite headings.
    """
    cal = None
    if step_heading_rad is not None:
        cal = fit_gps_gain(step_t_s, model_lengths_m, gps, settings, t_range_s=t_range_s,
                           step_heading_rad=step_heading_rad)
    if cal is not None and not cal.trusted:
        track_cal = fit_gps_gain(step_t_s, model_lengths_m, gps, settings, t_range_s=t_range_s,
                                 step_heading_rad=step_heading_rad, measure="track-path")
        cal = track_cal if track_cal.trusted else cal
    if cal is None or not cal.trusted:
        path_cal = fit_gps_gain(step_t_s, model_lengths_m, gps, settings, t_range_s=t_range_s)
        cal = path_cal if cal is None or path_cal.trusted else cal
    return cal


def choose_lengths(step_t_s, model_lengths_m, gps: GpsFixes | None, *, profile_calibrated: bool,
                   settings: GpsCalibrationSettings | None = None, step_heading_rad=None) -> LengthChoice:
    """The step lengths to report: a calibrated profile's, else GPS-calibrated when trustworthy,
    else the default model's.

    Parameters
    ----------
    step_t_s, model_lengths_m : array_like, shape (n,)
        Step times (s) and the profile's default-method lengths (m).
    gps : GpsFixes or None
    profile_calibrated : bool
        Whether the profile was fitted on the walker's walks (``pdrkit calibrate``); its lengths
        are then used as they are, and the GPS fit is only reported.
    settings : GpsCalibrationSettings, optional
    step_heading_rad : array_like, shape (n,), optional
        Heading of each step, rad: the fit compares displacements (:func:`fit_gps_gain`) and falls
        back to path lengths when that gives no trusted gain.

    Returns
    -------
    LengthChoice
    """
    L = np.asarray(model_lengths_m, float)
    cal = None
    if gps is not None and len(gps) and L.size:
        cal = fit_walker_gain(step_t_s, L, gps, settings, step_heading_rad=step_heading_rad)
    if profile_calibrated:
        note = ""
        if cal is not None and cal.trusted:
            note = (f"distance: from the profile; the recording's GPS would scale it by {cal.gain:.3f} "
                    f"+- {cal.gain_sd:.3f} ({cal.n_stretches} stretches)")
        return LengthChoice(L, "profile", cal, note)
    if cal is not None and cal.trusted:
        return LengthChoice(cal.gain * L, "gps-calibrated", cal, cal.note())
    return LengthChoice(L, "default", cal, "" if cal is None else cal.note())
