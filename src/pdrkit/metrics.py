"""Accuracy metrics shared by ``pdrkit run`` and ``pdrkit evaluate``; definitions in docs/metrics.md.

Positions are local (east, north) metres, shape (n, 2).  Angles are radians inside; metric results
are plain dicts of floats (degrees where the key ends in ``_deg``, percent where it ends in ``_pct``)
so they can go straight into JSON and CSV.  Turns and rotations are positive **clockwise**.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geo
from .angles import circular_mean_numpy, interp_heading, unwrap, wrap_pi_lower
from .arrays import as_en, is_finite_real, moving_mean_edge_padded, true_runs
from .errors import PdrkitError
from .path import Track
from .recording import GpsFixes

__all__ = [
    "rigid_align_2d",
    "rotation_deg",
    "position_errors",
    "ate_m",
    "loop_closure",
    "compare_with_track",
    "compare_with_gps",
    "step_count_error",
    "distance_error",
    "Turns",
    "turns_from_heading",
    "turn_errors",
    "leg_heading_errors",
    "AS_IS_GPS_KEYS",
    "has_as_is_errors",
    "compare_tracks_with_gps",
]

NAN = float("nan")


def _pair(est_xy, ref_xy) -> tuple[np.ndarray, np.ndarray]:
    est = as_en("est_xy", est_xy)
    ref = as_en("ref_xy", ref_xy)
    if est.shape != ref.shape:
        raise PdrkitError(f"'est_xy' and 'ref_xy' must have the same shape; got {est.shape} and {ref.shape}")
    return est, ref


# --------------------------------------------------------------------------------------------------
# Alignment and position errors


def rigid_align_2d(est_xy, ref_xy, *, with_scale: bool = False):
    """Best rigid (optionally similarity) 2-D transform taking ``est_xy`` onto ``ref_xy``.

    Least squares over the point pairs (Kabsch / Umeyama 1991): minimises
    ``sum |s R est_i + t - ref_i|^2`` over rotations ``R`` (no reflection), translations ``t`` and,
    when ``with_scale``, a scale ``s > 0``.  Pairs with a non-finite coordinate are ignored.  With one
    usable pair only the translation is fitted.

    Parameters
    ----------
    est_xy, ref_xy : array_like, shape (n, 2)
        Estimated and reference positions, metres.
    with_scale : bool
        Also fit a scale.

    Returns
    -------
    R : ndarray, shape (2, 2)
        The linear part ``s R`` (a pure rotation when ``with_scale`` is False); its rotation is
        :func:`rotation_deg` (degrees, positive clockwise) and its scale ``sqrt(det(R))``.
    t : ndarray, shape (2,)
        Translation, metres.
    aligned : ndarray, shape (n, 2)
        ``est_xy @ R.T + t`` (nan rows stay nan).
    """
    est, ref = _pair(est_xy, ref_xy)
    ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(ref), axis=1)
    if not np.any(ok):
        raise PdrkitError("rigid_align_2d: no pair of finite positions to align")
    a, b = est[ok], ref[ok]
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ma, b - mb
    if a.shape[0] < 2 or not np.any(a0) or not np.any(b0):
        rot = np.eye(2)
        scale = 1.0
    else:
        cov = b0.T @ a0 / a.shape[0]
        u, sv, vt = np.linalg.svd(cov)
        d = np.sign(np.linalg.det(u @ vt)) or 1.0
        dmat = np.diag([1.0, d])
        rot = u @ dmat @ vt
        scale = float(np.trace(np.diag(sv) @ dmat) / np.mean(np.sum(a0 * a0, axis=1))) if with_scale else 1.0
    lin = scale * rot
    t = mb - lin @ ma
    return lin, t, est @ lin.T + t


def rotation_deg(R) -> float:
    """Rotation of a 2-D (east, north) linear map, degrees, positive **clockwise** (compass sense).

    A track whose headings are all 10 degrees too small (anticlockwise of the truth) needs a
    +10 degree (clockwise) rotation to match.

    Parameters
    ----------
    R : array_like, shape (2, 2)
        Linear map of (east, north) coordinates, e.g. the ``R`` of :func:`rigid_align_2d`; a scale
        in it does not change the result.

    Returns
    -------
    float
        Rotation angle in [-180, 180] degrees, positive clockwise.

    Raises
    ------
    PdrkitError
        ``R`` is not of shape (2, 2).
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (2, 2):
        raise PdrkitError(f"'R' must be a (2, 2) matrix, got shape {R.shape}")
    # In (east, north) coordinates an anticlockwise rotation by a is [[cos a, -sin a], [sin a, cos a]].
    return float(-np.degrees(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])))


def position_errors(est_xy, ref_xy) -> dict:
    """Statistics of the Euclidean distances ``|est_i - ref_i|``, metres.

    Parameters
    ----------
    est_xy, ref_xy : array_like, shape (n, 2)
        Estimated and reference (east, north) positions, metres, paired by row.

    Returns
    -------
    dict
        ``mean_m``, ``rmse_m`` (root mean square of the distances), ``median_m``, ``p75_m`` (75th
        percentile, linear interpolation between order statistics: numpy's default, Hyndman & Fan
        type 7), ``max_m``, and ``n`` (pairs used; pairs with a non-finite coordinate are skipped).
        All nan when ``n == 0``.

    Raises
    ------
    PdrkitError
        ``est_xy`` or ``ref_xy`` is not an (n, 2) array, or their shapes differ.
    """
    est, ref = _pair(est_xy, ref_xy)
    d = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    d = d[np.isfinite(d)]
    if d.size == 0:
        return {"mean_m": NAN, "rmse_m": NAN, "median_m": NAN, "p75_m": NAN, "max_m": NAN, "n": 0}
    return {
        "mean_m": float(np.mean(d)),
        "rmse_m": float(np.sqrt(np.mean(d * d))),
        "median_m": float(np.median(d)),
        "p75_m": float(np.percentile(d, 75.0)),
        "max_m": float(np.max(d)),
        "n": int(d.size),
    }


def ate_m(est_xy, ref_xy) -> float:
    """Absolute trajectory error as RoNIN defines it: RMS over **all coordinates** of est - ref, metres.

    In 2-D this is the Euclidean RMSE divided by sqrt(2).  Alignment is the caller's choice
    (:func:`compare_with_track` reports it after the best rigid alignment).  Note TLIO's code uses
    the mean Euclidean error under the same name; that is ``mean_m`` here.

    Parameters
    ----------
    est_xy, ref_xy : array_like, shape (n, 2)
        Estimated and reference (east, north) positions, metres, paired by row; rows whose
        difference is not finite are skipped.

    Returns
    -------
    float
        ``sqrt(mean((est - ref)**2))`` over both coordinates of the used rows, metres; nan when no
        row is usable.

    Raises
    ------
    PdrkitError
        ``est_xy`` or ``ref_xy`` is not an (n, 2) array, or their shapes differ.
    """
    est, ref = _pair(est_xy, ref_xy)
    diff = est - ref
    diff = diff[np.all(np.isfinite(diff), axis=1)]
    return float(np.sqrt(np.mean(diff * diff))) if diff.size else NAN


def loop_closure(track: Track) -> dict:
    """Gap between the end and the start of a track, for walks that return to their start.

    Parameters
    ----------
    track : Track
        Positions in local (east, north) metres.

    Returns
    -------
    dict
        ``loop_closure_m`` (distance from the last to the first position, m) and
        ``loop_closure_pct`` (that distance as a percentage of the track's path length; nan for a
        track of zero length).

    Raises
    ------
    PdrkitError
        ``track`` is not a :class:`~pdrkit.path.Track`.
    """
    if not isinstance(track, Track):
        raise PdrkitError(f"'track' must be a Track, got {type(track).__name__}")
    gap = float(np.hypot(track.east_m[-1] - track.east_m[0], track.north_m[-1] - track.north_m[0]))
    length = track.path_length_m
    return {"loop_closure_m": gap, "loop_closure_pct": 100.0 * gap / length if length > 0 else NAN}


def _prefixed(d: dict, prefix: str) -> dict:
    return {f"{prefix}{k}": v for k, v in d.items() if k != "n"}


def compare_with_track(
    track: Track,
    ref_t_s,
    ref_en_m,
    *,
    outside: str = "hold",
    path_length_m: float | None = None,
) -> dict:
    """Position errors of a track against reference positions at known times.

    The track is interpolated linearly in time at ``ref_t_s``.  Reference times before the track's
    start or after its last step are counted in ``n_outside``; with ``outside="hold"`` they are
    compared with the start or end position (the walker stood there), with ``"drop"`` they are left out.

    Parameters
    ----------
    track : Track
    ref_t_s : array_like, shape (n,)
        Reference times, s, on the track's clock.
    ref_en_m : array_like, shape (n, 2)
        Reference positions (east, north), metres, in the track's frame (for a map frame that is not
        north-aligned only the ``aligned_*`` keys are meaningful).
    outside : {"hold", "drop"}
        What to do with reference times outside the track's span.
    path_length_m : float or None
        Length for ``drift_pct``; default the track's path length up to the last reference time used.

    Returns
    -------
    dict
        ``n``, ``n_outside``; as-is errors ``mean_m``, ``rmse_m``, ``median_m``, ``p75_m``,
        ``max_m`` (see :func:`position_errors`); the same after the best rigid 2-D alignment
        (:func:`rigid_align_2d`) prefixed ``aligned_``, with ``alignment_rotation_deg`` (positive
        clockwise), ``alignment_east_m``, ``alignment_north_m`` (the translation); ``ate_m`` (RoNIN
        ATE after alignment, see :func:`ate_m`); ``final_error_m`` (as-is error at the last reference
        time), ``path_length_m`` and ``drift_pct`` (= 100 * final_error_m / path_length_m); and
        ``loop_closure_m``/``loop_closure_pct`` of the whole track (:func:`loop_closure`).
    """
    if not isinstance(track, Track):
        raise PdrkitError(f"'track' must be a Track, got {type(track).__name__}")
    t = np.asarray(ref_t_s, dtype=float).reshape(-1)
    ref = as_en("ref_en_m", ref_en_m)
    if ref.shape[0] != t.size:
        raise PdrkitError(f"'ref_t_s' and 'ref_en_m' must have the same length; got {t.size} and {ref.shape[0]}")
    if outside not in ("hold", "drop"):
        raise PdrkitError(f"'outside' must be 'hold' or 'drop', got {outside!r}")
    ok = np.isfinite(t) & np.all(np.isfinite(ref), axis=1)
    t, ref = t[ok], ref[ok]
    out_mask = (t < track.t_s[0]) | (t > track.t_s[-1])
    n_outside = int(np.count_nonzero(out_mask))
    if outside == "drop":
        t, ref = t[~out_mask], ref[~out_mask]
    order = np.argsort(t, kind="stable")
    t, ref = t[order], ref[order]
    result: dict = {"n": int(t.size), "n_outside": n_outside}
    if t.size == 0:
        keys = ("mean_m", "rmse_m", "median_m", "p75_m", "max_m")
        result.update({k: NAN for k in keys})
        result.update({f"aligned_{k}": NAN for k in keys})
        result.update(alignment_rotation_deg=NAN, alignment_east_m=NAN, alignment_north_m=NAN, ate_m=NAN,
                      final_error_m=NAN, path_length_m=NAN, drift_pct=NAN)
        result.update(loop_closure(track))
        return result
    est = track.position_at(t)
    result.update(_prefixed(position_errors(est, ref), ""))
    R, shift, aligned = rigid_align_2d(est, ref)
    result.update(_prefixed(position_errors(aligned, ref), "aligned_"))
    result["alignment_rotation_deg"] = rotation_deg(R)
    result["alignment_east_m"] = float(shift[0])
    result["alignment_north_m"] = float(shift[1])
    result["ate_m"] = ate_m(aligned, ref)
    final = float(np.hypot(*(est[-1] - ref[-1])))
    if path_length_m is None:
        t_end = min(float(t[-1]), float(track.t_s[-1]))
        length = float(np.interp(t_end, track.t_s, track.cumulative_distance_m))
    else:
        length = float(path_length_m)
    result["final_error_m"] = final
    result["path_length_m"] = length
    result["drift_pct"] = 100.0 * final / length if length > 0 else NAN
    result.update(loop_closure(track))
    return result


def compare_with_gps(track: Track, gps: GpsFixes, origin=None, *, outside: str = "hold") -> dict:
    """Compare a track with the phone's own GPS fixes (a weak reference: mind ``gps_median_accuracy_m``).

    Parameters
    ----------
    track : Track
        In local metres about ``origin``.
    gps : GpsFixes
    origin : (lat0_deg, lon0_deg, alt0_m) or None
        The track's local origin; default the first GPS fix.
    outside : {"hold", "drop"}
        As in :func:`compare_with_track`.

    Returns
    -------
    dict
        Everything :func:`compare_with_track` returns at the GPS fix times, plus ``gps_fixes``,
        ``gps_median_accuracy_m``, ``distance_m`` (the track's path length), ``gps_distance_m``
        (GPS speed integral over the track's time span, :func:`pdrkit.geo.gps_distance_m`),
        ``distance_error_pct`` (100 * (distance_m - gps_distance_m) / gps_distance_m), and
        ``gps_loop_closure_m`` (distance between the first and last GPS fix of the span, for context).
    """
    if not isinstance(track, Track):
        raise PdrkitError(f"'track' must be a Track, got {type(track).__name__}")
    t, e, n, acc = geo.gps_local(gps, origin)
    result = compare_with_track(track, t, np.column_stack([e, n]), outside=outside)
    t0, t1 = float(track.t_s[0]), float(track.t_s[-1])
    gps_d = geo.gps_distance_m(gps, t0_s=t0, t1_s=t1)
    dist = track.path_length_m
    inside = (t >= t0) & (t <= t1)
    result["gps_fixes"] = int(len(gps))
    result["gps_median_accuracy_m"] = float(np.nanmedian(acc)) if np.any(np.isfinite(acc)) else NAN
    result["distance_m"] = dist
    result["gps_distance_m"] = gps_d
    result["distance_error_pct"] = 100.0 * (dist - gps_d) / gps_d if gps_d > 0 else NAN
    if np.count_nonzero(inside) >= 2:
        ei, ni = e[inside], n[inside]
        result["gps_loop_closure_m"] = float(np.hypot(ei[-1] - ei[0], ni[-1] - ni[0]))
    else:
        result["gps_loop_closure_m"] = NAN
    return result


# --------------------------------------------------------------------------------------------------
# Counts and distances


def step_count_error(estimated: int, truth: int) -> dict:
    """``error`` = estimated - truth (steps), ``error_pct`` = 100 * error / truth, ``abs_error_pct``.

    Parameters
    ----------
    estimated : int
        Estimated step count (any real number that is a whole number, e.g. ``12.0``).
    truth : int
        True step count, > 0.

    Returns
    -------
    dict
        ``error`` (int, steps), ``error_pct`` and ``abs_error_pct`` (float, percent of ``truth``).

    Raises
    ------
    PdrkitError
        A count that is not a finite whole number, or ``truth <= 0``.
    """
    for name, v in (("estimated", estimated), ("truth", truth)):
        if not (is_finite_real(v) and float(v).is_integer()):
            raise PdrkitError(f"'{name}' must be a whole number of steps, got {v!r}")
    est, tru = int(estimated), int(truth)
    if tru <= 0:
        raise PdrkitError(f"'truth' step count must be > 0, got {truth!r}")
    err = est - tru
    return {"error": err, "error_pct": 100.0 * err / tru, "abs_error_pct": 100.0 * abs(err) / tru}


def distance_error(estimated_m: float, truth_m: float) -> dict:
    """``error_m`` = estimated - truth (m), ``error_pct`` = 100 * error / truth, ``abs_error_pct``.

    Parameters
    ----------
    estimated_m : float
        Estimated distance, m (not checked: a nan gives nan errors).
    truth_m : float
        True distance, m, finite and > 0.

    Returns
    -------
    dict
        ``error_m`` (m), ``error_pct`` and ``abs_error_pct`` (percent of ``truth_m``), floats.

    Raises
    ------
    PdrkitError
        ``truth_m`` is not a finite number > 0.
    """
    est, tru = float(estimated_m), float(truth_m)
    if not (np.isfinite(tru) and tru > 0):
        raise PdrkitError(f"'truth_m' must be > 0 m, got {truth_m!r}")
    err = est - tru
    return {"error_m": err, "error_pct": 100.0 * err / tru, "abs_error_pct": 100.0 * abs(err) / tru}


# --------------------------------------------------------------------------------------------------
# Turns


@dataclass(frozen=True)
class Turns:
    """Turns found in a heading series.

    ``t_start_s``/``t_end_s`` (shape (k,)) bound each turn's rotation, s; ``angle_rad`` is the signed
    change of heading across it, radians, **positive clockwise** (a right turn), not wrapped (a full
    spin is 2 pi).
    """

    t_start_s: np.ndarray
    t_end_s: np.ndarray
    angle_rad: np.ndarray

    @property
    def angle_deg(self) -> np.ndarray:
        return np.degrees(self.angle_rad)

    def __len__(self) -> int:
        return int(self.angle_rad.size)


def turns_from_heading(
    t_s,
    heading_rad,
    *,
    min_rate_radps: float = np.radians(12.0),
    end_rate_radps: float = np.radians(3.0),
    min_turn_rad: float = np.radians(30.0),
    smooth_s: float = 1.0,
    merge_gap_s: float = 0.5,
    rate_hz: float = 20.0,
) -> Turns:
    """Detect turns in a heading series: sustained rotation between straight (or still) stretches.

    The heading is unwrapped, resampled at ``rate_hz`` and smoothed by two passes of a centred
    moving average of ``smooth_s`` (a triangular window of twice that span, which removes the sway
    of a hand-held phone at the stride and step frequencies, about 1 and 2 Hz).  A turn is a run of
    the smoothed rotation rate that exceeds ``min_rate_radps`` somewhere, extended on both sides
    while the rate keeps its sign and stays above ``end_rate_radps``; runs of the same sign closer
    than ``merge_gap_s`` are merged.  Its angle is the smoothed heading at the end of the run minus
    that at its start; turns smaller than ``min_turn_rad`` are dropped.  Turns closer together than
    about ``2 * smooth_s`` blur into each other.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times, s, increasing.
    heading_rad : array_like, shape (n,)
        Heading, radians clockwise from north (any wrapping; a relative heading works too).
    min_rate_radps, end_rate_radps : float
        Smoothed rotation rate that starts a turn, and below which it ends, rad/s.
    min_turn_rad : float
        Smallest turn reported, radians.
    smooth_s : float
        Moving-average window (applied twice), s.
    merge_gap_s : float
        Same-direction rotations separated by less than this are one turn, s.
    rate_hz : float
        Resampling rate, Hz.

    Returns
    -------
    Turns
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    h = np.asarray(heading_rad, dtype=float).reshape(-1)
    if t.shape != h.shape:
        raise PdrkitError(f"'t_s' and 'heading_rad' must have the same length; got {t.size} and {h.size}")
    for name, val in (("min_rate_radps", min_rate_radps), ("end_rate_radps", end_rate_radps),
                      ("smooth_s", smooth_s), ("rate_hz", rate_hz)):
        if not (np.isfinite(val) and val > 0):
            raise PdrkitError(f"'{name}' must be > 0, got {val!r}")
    if not (min_turn_rad >= 0 and merge_gap_s >= 0):
        raise PdrkitError("'min_turn_rad' and 'merge_gap_s' must be >= 0")
    if end_rate_radps > min_rate_radps:
        raise PdrkitError("'end_rate_radps' must not exceed 'min_rate_radps'")
    ok = np.isfinite(t) & np.isfinite(h)
    t, h = t[ok], h[ok]
    empty = Turns(np.zeros(0), np.zeros(0), np.zeros(0))
    if t.size < 3:
        return empty
    if np.any(np.diff(t) <= 0):
        raise PdrkitError("'t_s' must be strictly increasing")
    dt = 1.0 / rate_hz
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    w = max(int(round(smooth_s * rate_hz)), 1)
    hs = moving_mean_edge_padded(moving_mean_edge_padded(np.interp(grid, t, unwrap(h)), w), w)
    rate = np.gradient(hs, dt)

    segments = []
    for sign in (1.0, -1.0):
        r = sign * rate
        starts, ends = true_runs(r > end_rate_radps)
        for a, b in zip(starts, ends):
            if np.max(r[a:b]) >= min_rate_radps:
                segments.append([int(a), int(b), sign])
    segments.sort(key=lambda seg: seg[0])
    merged: list[list] = []
    gap_n = merge_gap_s * rate_hz
    for seg in segments:
        if merged and merged[-1][2] == seg[2] and seg[0] - merged[-1][1] <= gap_n:
            merged[-1][1] = seg[1]
        else:
            merged.append(seg)
    t0s, t1s, angles = [], [], []
    for a, b, _ in merged:
        end = min(b, grid.size - 1)
        angle = float(hs[end] - hs[max(a - 1, 0)])
        if abs(angle) >= min_turn_rad:
            t0s.append(grid[max(a - 1, 0)])
            t1s.append(grid[end])
            angles.append(angle)
    if not angles:
        return empty
    return Turns(np.asarray(t0s), np.asarray(t1s), np.asarray(angles))


def turn_errors(est_deg, truth_deg, *, gap_penalty_deg: float = 90.0) -> dict:
    """Errors of estimated turn angles against true ones (degrees, positive clockwise).

    The two sequences are matched in order by dynamic programming (like an edit distance): matching
    turn i with turn j costs ``|est_i - truth_j|``; leaving a turn unmatched costs
    ``gap_penalty_deg``.  The error of a matched pair is ``est - truth`` without wrapping (a turn is a
    rotation: +180 and -180 differ).

    Parameters
    ----------
    est_deg : array_like, shape (m,)
        Estimated turn angles in order, degrees, positive clockwise (e.g. :attr:`Turns.angle_deg`).
    truth_deg : array_like, shape (n,)
        True turn angles in order, degrees, positive clockwise.
    gap_penalty_deg : float
        Cost of leaving one turn unmatched, degrees, > 0.

    Returns
    -------
    dict
        ``n_truth``, ``n_est``, ``n_matched``, ``n_missed`` (true turns without a match),
        ``n_extra`` (estimated turns without a match), ``errors_deg`` (list, per matched pair in
        order), ``mean_abs_deg``, ``rmse_deg``, ``max_abs_deg`` (nan without matches), ``bias_deg``
        (mean signed error).

    Raises
    ------
    PdrkitError
        A turn angle that is not finite, or ``gap_penalty_deg`` not > 0.
    """
    est = np.asarray(est_deg, dtype=float).reshape(-1)
    tru = np.asarray(truth_deg, dtype=float).reshape(-1)
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(tru))):
        raise PdrkitError("turn_errors: turn angles must be finite")
    if not (gap_penalty_deg > 0):
        raise PdrkitError(f"'gap_penalty_deg' must be > 0, got {gap_penalty_deg!r}")
    m, n = est.size, tru.size
    cost = np.zeros((m + 1, n + 1))
    cost[:, 0] = np.arange(m + 1) * gap_penalty_deg
    cost[0, :] = np.arange(n + 1) * gap_penalty_deg
    for i in range(1, m + 1):  # turn lists are short (tens), so the DP loops are cheap
        for j in range(1, n + 1):
            cost[i, j] = min(
                cost[i - 1, j - 1] + abs(est[i - 1] - tru[j - 1]),
                cost[i - 1, j] + gap_penalty_deg,
                cost[i, j - 1] + gap_penalty_deg,
            )
    pairs = []
    i, j = m, n
    while i > 0 and j > 0:
        if np.isclose(cost[i, j], cost[i - 1, j - 1] + abs(est[i - 1] - tru[j - 1])):
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif np.isclose(cost[i, j], cost[i - 1, j] + gap_penalty_deg):
            i -= 1
        else:
            j -= 1
    pairs.reverse()
    errs = np.array([est[a] - tru[b] for a, b in pairs], dtype=float)
    out = {
        "n_truth": int(n),
        "n_est": int(m),
        "n_matched": len(pairs),
        "n_missed": int(n - len(pairs)),
        "n_extra": int(m - len(pairs)),
        "errors_deg": [float(x) for x in errs],
    }
    if errs.size:
        out.update(
            mean_abs_deg=float(np.mean(np.abs(errs))),
            rmse_deg=float(np.sqrt(np.mean(errs * errs))),
            max_abs_deg=float(np.max(np.abs(errs))),
            bias_deg=float(np.mean(errs)),
        )
    else:
        out.update(mean_abs_deg=NAN, rmse_deg=NAN, max_abs_deg=NAN, bias_deg=NAN)
    return out


# --------------------------------------------------------------------------------------------------
# Heading against GPS course


def leg_heading_errors(heading_t_s, heading_rad, gps: GpsFixes, *, legs=None, **leg_options) -> dict:
    """Heading error per straight leg against the GPS course.

    Legs come from :func:`pdrkit.geo.gps_course_legs` (``leg_options`` are passed to it), or are
    given as ``legs`` (a list of ``GpsLeg``) when several headings are scored against the same fixes.  For each
    leg the error is the circular mean of the estimated heading at the leg's GPS fix times minus the
    leg's mean course, wrapped to [-180, 180) degrees.  GPS course is relative to **true** north, so
    pass a true heading (a magnetic heading carries the declination; a relative heading carries its
    arbitrary offset, which ``debiased_*`` removes).

    Parameters
    ----------
    heading_t_s : array_like, shape (n,)
        Times of the heading series, s, non-decreasing, on the GPS fixes' clock.
    heading_rad : array_like, shape (n,)
        Heading, radians clockwise from (true) north, any wrapping; non-finite samples are ignored.
    gps : GpsFixes
        The fixes; their times ``t_s`` select the heading samples of each leg.
    legs : list of GpsLeg or None
        Legs to score; default ``gps_course_legs(gps, **leg_options)``.
    **leg_options
        Keyword arguments of :func:`pdrkit.geo.gps_course_legs` (``min_speed_mps``,
        ``max_deviation_rad``, ``min_leg_s``, ``trim_s``, ``max_gap_s``); used only when ``legs`` is None.

    Returns
    -------
    dict
        ``n_legs``, ``errors_deg`` (list, per leg), ``mean_abs_deg``, ``max_abs_deg``, ``bias_deg``
        (circular mean of the errors), ``debiased_mean_abs_deg`` and ``debiased_max_abs_deg`` (after
        subtracting the bias); nan without legs.

    Raises
    ------
    PdrkitError
        From :func:`pdrkit.geo.gps_course_legs` (``gps`` not a GpsFixes or without fixes, a bad leg
        option), or, when there are legs, from :func:`pdrkit.angles.interp_heading` (``heading_t_s``
        and ``heading_rad`` of different lengths, no finite heading, times not non-decreasing).
    """
    if legs is None:
        legs = geo.gps_course_legs(gps, **leg_options)
    errs = []
    # The heading at every fix, interpolated once (interp_heading is pointwise in its query times, so
    # this is the per-leg call's result; one unwrap of the series instead of one per leg).
    h_fix = interp_heading(gps.t_s, heading_t_s, heading_rad) if legs else None
    t_fix = np.asarray(gps.t_s, dtype=float)
    ordered = bool(np.all(t_fix[1:] >= t_fix[:-1]))  # (the fixes' times are sorted when read)
    for leg in legs:
        if ordered and leg.t0_s == leg.t0_s and leg.t1_s == leg.t1_s:  # (a NaN end selects nothing: the mask)
            # the fixes inside the leg as a slice: the mask's samples, without a pass over all fixes per leg
            h = h_fix[np.searchsorted(t_fix, leg.t0_s, "left"):np.searchsorted(t_fix, leg.t1_s, "right")]
        else:
            h = h_fix[(t_fix >= leg.t0_s) & (t_fix <= leg.t1_s)]
        mean_h = circular_mean_numpy(h)
        errs.append(float(wrap_pi_lower(mean_h - leg.course_rad)))
    out: dict = {"n_legs": len(errs), "errors_deg": [float(np.degrees(e)) for e in errs]}
    if not errs:
        out.update(mean_abs_deg=NAN, max_abs_deg=NAN, bias_deg=NAN, debiased_mean_abs_deg=NAN,
                   debiased_max_abs_deg=NAN)
        return out
    e = np.asarray(errs)
    bias = circular_mean_numpy(e)
    deb = wrap_pi_lower(e - bias)
    out.update(
        mean_abs_deg=float(np.degrees(np.mean(np.abs(e)))),
        max_abs_deg=float(np.degrees(np.max(np.abs(e)))),
        bias_deg=float(np.degrees(bias)),
        debiased_mean_abs_deg=float(np.degrees(np.mean(np.abs(deb)))),
        debiased_max_abs_deg=float(np.degrees(np.max(np.abs(deb)))),
    )
    return out


# --------------------------------------------------------------------------------------------------
# The pipeline's comparison of every track with the GPS

#: Keys of :func:`compare_with_gps` that need a north-aligned (absolute) heading.
AS_IS_GPS_KEYS = ("mean_m", "rmse_m", "median_m", "p75_m", "max_m", "final_error_m", "drift_pct")


def has_as_is_errors(heading_reference: str | None) -> bool:
    """Whether a track of this heading reference has as-is (north-dependent) errors.

    A ``"relative"`` heading (no usable compass) has an unknown rotation against north: of its
    errors only those after the best alignment (and distances, loop closure, debiased leg errors)
    mean anything.  ``"true"`` and ``"magnetic"`` headings have as-is errors (a magnetic one
    carries the declination).

    Parameters
    ----------
    heading_reference : {"true", "magnetic", "relative"} or None
        :attr:`pdrkit.heading.HeadingEstimate.reference`.

    Returns
    -------
    bool
        True for ``"true"`` and ``"magnetic"``.
    """
    return heading_reference in ("true", "magnetic")


def compare_tracks_with_gps(tracks, gps: GpsFixes, heading) -> dict:
    """Every track against the GPS fixes, and every heading source against the GPS course.

    Parameters
    ----------
    tracks : dict of str to Track
        Non-empty; local metres about the first GPS fix (:func:`pdrkit.path.anchor_tracks`).
    gps : GpsFixes
    heading : HeadingEstimate
        The headings the tracks were made from: ``t_s`` (s), ``<name>_rad`` for every track name
        (rad), ``reference``.

    Returns
    -------
    dict
        :func:`compare_with_gps` of the main track (``fused`` when present, else the first) at the
        top level with ``track`` (its name) and ``heading_reference``; the same for every track under
        ``by_track``; :func:`leg_heading_errors` per heading source under ``heading_vs_gps_course``;
        ``definitions`` (the docs page).  Without as-is errors (:func:`has_as_is_errors`) the
        :data:`AS_IS_GPS_KEYS` and the as-is leg errors are None.
    """
    reference = getattr(heading, "reference", None)
    absolute = has_as_is_errors(reference)
    origin = geo.gps_origin(gps)
    by_track = {name: compare_with_gps(tr, gps, origin) for name, tr in tracks.items()}
    if not absolute:
        for d in by_track.values():
            for k in AS_IS_GPS_KEYS:
                if k in d:
                    d[k] = None
    main = "fused" if "fused" in by_track else next(iter(by_track))
    cmp = {"track": main, "heading_reference": reference, **by_track[main]}
    cmp["by_track"] = by_track
    legs = {}
    gps_legs = geo.gps_course_legs(gps)
    for name in tracks:
        legs[name] = leg_heading_errors(heading.t_s, getattr(heading, f"{name}_rad"), gps, legs=gps_legs)
        if not absolute:  # an arbitrary offset: only the debiased errors (and the offset itself) mean anything
            legs[name].update(errors_deg=None, mean_abs_deg=None, max_abs_deg=None)
    cmp["heading_vs_gps_course"] = legs
    cmp["definitions"] = "docs/metrics.md"
    return cmp
