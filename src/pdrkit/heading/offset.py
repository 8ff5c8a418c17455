"""The compass-gyroscope offset: a slowly varying, robustly fitted difference between the compass and
the integrated gyroscope, whose slope is the gyroscope's yaw bias while walking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..angles import unwrap, wrap_pi
from ..arrays import row_blocks, solve_symmetric_banded
from ..bounds import grid_length
from ..errors import PdrkitError

__all__ = ["CompassGyroOffset", "compass_gyro_offset"]

#: Tukey's biweight constant (95 % efficiency at the normal).
_TUKEY_C = 4.685
#: Up to this many knots (3.3 h at 30 s knots) the normal equations are dense; above it, banded.  A
#: dense k x k system costs k^3 / 3 flops and 8 k^2 bytes per solve, about 20 solves a fit (10 h at
#: 30 s knots is 1201 knots: 2.2 s; 24 h 2881); the banded one costs O(k) but imports scipy.linalg
#: (0.4 s, once), so it pays from about 400 knots.
_DENSE_MAX_KNOTS = 400


@dataclass(frozen=True, eq=False)
class CompassGyroOffset:
    """Result of :func:`compass_gyro_offset`.

    Attributes
    ----------
    offset_rad : ndarray (n,)
        Offset, rad, continuous: ``gyro_heading_rad + offset_rad`` follows the undisturbed compass
        (zeros when no sample is valid).
    spread_rad : float
        Robust scale of the compass about ``gyro_heading_rad + offset_rad``, rad, per ``bin_s`` bin:
        how disturbed the compass is (nan when no sample is valid).
    scale_error : float
        Fitted scale-factor error of the gyroscope heading (0.01: it over-reads turns by 1 %).
    bias_radps : ndarray (n,)
        Fitted residual yaw bias of the gyroscope at each sample, rad/s (positive clockwise), the
        spline's slope with the sign turned.
    """

    offset_rad: np.ndarray
    spread_rad: float
    scale_error: float
    bias_radps: np.ndarray


def compass_gyro_offset(t_s, compass_rad, gyro_heading_rad, valid=None, *, knot_s: float = 30.0, sigma_rad: float = math.radians(10.0), bias_prior_radps: float = math.radians(0.5), bias_walk_radps_per_sqrt_s: float = math.radians(0.5) / math.sqrt(60.0), scale_prior: float = 0.01, bin_s: float = 1.0, iterations: int = 8, min_sigma_rad: float = math.radians(2.0)) -> CompassGyroOffset:
    """Slowly varying offset between the compass and the integrated gyroscope, fitted robustly.

    The compass minus the gyroscope heading is, for an undisturbed compass, a constant (the unknown
    initial heading) plus the integral of the gyroscope's residual yaw bias, which changes slowly.
    It is fitted by a linear spline with knots every ``knot_s`` seconds, penalised towards a small and
    slowly changing bias, with redescending weights so that magnetic disturbances (the compass off by
    tens of degrees for seconds or minutes) do not pull it.  The spline's slope is minus the bias.

    Parameters
    ----------
    t_s : array_like (n,)
        Increasing times, s.
    compass_rad, gyro_heading_rad : array_like (n,)
        Compass heading and integrated gyroscope heading, rad clockwise (any branch).
    valid : array_like of bool (n,), optional
        Compass samples to use (default all finite ones).
    knot_s : float
        Knot spacing, s.
    sigma_rad : float
        Initial scale of compass errors, rad (per ``bin_s`` bin); re-estimated from the residuals
        (1.4826 x their median absolute value, at least ``min_sigma_rad``) at every pass.  Residuals
        beyond 4.7 of these are ignored.
    bias_prior_radps : float
        Prior root mean square of the bias (the slope) over the recording, rad/s.
    bias_walk_radps_per_sqrt_s : float
        Random-walk intensity of the bias, rad/s per sqrt(s): the slope changes between neighbouring
        knot intervals with standard deviation ``bias_walk_radps_per_sqrt_s * sqrt(knot_s)``, so the
        fit does not depend on the knot spacing beyond its resolution.
    scale_prior : float
        Prior standard deviation of the gyroscope's scale-factor error (a fraction; 0: not fitted).
        The offset then also holds ``-error x gyro_heading_rad``: a gyroscope that over-reads turns
        by 3 % drifts 3 % of every turn from the compass.
    bin_s : float
        The residual is averaged in bins of this many seconds before the fit.
    iterations : int
        Reweighting passes: the first half fit a straight line, the second half the spline.  Two
        schedules are run (Tukey's biweight from a quarter or from half of the passes, Huber before)
        and the fit with the lower Tukey objective (robust misfit plus the priors) is kept.
    min_sigma_rad : float
        Floor of the re-estimated scale, rad.

    Returns
    -------
    CompassGyroOffset
    """
    t = np.asarray(t_s, dtype=float)
    _check_arguments(t, compass_rad, gyro_heading_rad, valid, knot_s=knot_s, sigma_rad=sigma_rad,
                     bias_prior_radps=bias_prior_radps, bias_walk_radps_per_sqrt_s=bias_walk_radps_per_sqrt_s,
                     bin_s=bin_s, min_sigma_rad=min_sigma_rad, scale_prior=scale_prior, iterations=iterations)
    y = np.asarray(compass_rad, dtype=float) - np.asarray(gyro_heading_rad, dtype=float)
    ok = np.isfinite(y) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(y))
    n = t.shape[0]
    if not ok.any():
        return CompassGyroOffset(np.zeros(n), float("nan"), 0.0, np.zeros(n))
    g_all = np.asarray(gyro_heading_rad, dtype=float)
    g_ref = float(np.mean(g_all[ok]))
    t0 = float(t[0])
    yv = unwrap(wrap_pi(y[ok]))  # np.unwrap's bits, a block at a time
    del y
    tb, yb, gb = _binned(t[ok], yv, g_all[ok] - g_ref, t0, bin_s)
    del yv
    span = max(float(t[-1]) - t0, bin_s)
    m = int(math.ceil(span / knot_s)) + 1
    grid_length(span, 1.0 / knot_s, n, "'t_s'")  # the knots bounded by the samples
    knots = _Knots(t0, span / (m - 1), m)
    j, f = knots.basis(tb)
    fit_scale = scale_prior > 0
    k = m + 1 if fit_scale else m
    if m > _DENSE_MAX_KNOTS:  # long recordings: banded normal equations, O(m) time and memory
        pen_line, pen_bend = _banded_penalties(knots, k, bias_prior_radps, bias_walk_radps_per_sqrt_s, scale_prior)
    else:
        pen_line, pen_bend = _penalties(knots, k, bias_prior_radps, bias_walk_radps_per_sqrt_s, scale_prior)
    p = _Problem(yb, gb, j, 1.0 - f, f, m, fit_scale, pen_line, pen_bend, float(sigma_rad), float(min_sigma_rad))
    # Two schedules reach different local minima of the robust fit: rejecting early (from the line:
    # right for long step-like disturbances) or late (from the Huber spline: right when the bias
    # changes within the recording).  Keep the one with the lower Tukey objective.
    candidates = [_run(p, iterations // 4, iterations), _run(p, iterations // 2, iterations)]
    scale = min(float(sigma_rad), min(sg for _, sg in candidates))
    c, sigma = min(candidates, key=lambda cs: _objective(p, cs[0], scale))
    bias = -np.diff(c[:m]) / knots.h if m >= 2 else np.zeros(1)
    out, bias_t = np.empty(n), np.empty(n)
    for rows in row_blocks(n):  # the spline at every sample, a block at a time (the same numbers)
        j, f = knots.basis(t[rows])
        o = c[j] * (1.0 - f) + c[j + 1] * f
        if fit_scale:
            o += c[m] * (g_all[rows] - g_ref)
        out[rows] = o
        bias_t[rows] = bias[np.minimum(j, bias.shape[0] - 1)]
    return CompassGyroOffset(out, sigma, float(-c[m]) if fit_scale else 0.0, bias_t)


def _check_arguments(t, compass_rad, gyro_heading_rad, valid, *, scale_prior, iterations, **positive) -> None:
    if t.ndim != 1 or t.shape[0] == 0:
        raise PdrkitError(f"'t_s' must be a non-empty 1-D array; got shape {t.shape}")
    for name, a in (("compass_rad", compass_rad), ("gyro_heading_rad", gyro_heading_rad)) + ((("valid", valid),) if valid is not None else ()):
        if np.shape(a) != t.shape:
            raise PdrkitError(f"'{name}' must have shape {t.shape} like 't_s'; got {np.shape(a)}")
    for name, v in positive.items():
        if not (math.isfinite(v) and v > 0):
            raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
    if not (math.isfinite(scale_prior) and scale_prior >= 0):
        raise PdrkitError(f"'scale_prior' must be a fraction >= 0; got {scale_prior!r}")
    if int(iterations) != iterations or iterations < 2:
        raise PdrkitError(f"'iterations' must be an integer >= 2; got {iterations!r}")


def _binned(tv, yv, gv, t0: float, bin_s: float):
    """Means of the times, residuals and (centred) gyroscope headings in bins of ``bin_s`` seconds."""
    b = np.floor((tv - t0) / bin_s).astype(np.int64)
    cnt = np.bincount(b)
    keep = cnt > 0
    tb = (np.bincount(b, weights=tv)[keep]) / cnt[keep]
    yb = (np.bincount(b, weights=yv)[keep]) / cnt[keep]
    gb = (np.bincount(b, weights=gv)[keep]) / cnt[keep]
    return tb, yb, gb


@dataclass(frozen=True)
class _Knots:
    """Knots of the linear spline: ``m`` of them from ``t0``, ``h`` seconds apart."""

    t0: float
    h: float
    m: int

    def basis(self, x):
        """Interval index ``j`` and fraction ``f`` of each time: the value is c[j] (1 - f) + c[j+1] f."""
        u = np.clip((x - self.t0) / self.h, 0.0, self.m - 1 - 1e-12)
        j = np.floor(u).astype(np.int64)
        f = u - j
        return j, f


def _penalties(knots: _Knots, k: int, bias_prior_radps, bias_walk_radps_per_sqrt_s, scale_prior):
    """The priors as normal-equation blocks (D1' D1: the bias; D2' D2: the bias change; the scale term).

    The data's block is banded and built by bincount, so memory grows with the number of knots, not
    with bins x knots.
    """
    m, h = knots.m, knots.h
    eye = np.eye(m)
    pen_line = np.zeros((k, k))  # D1' D1: the bias prior
    pen_bend = np.zeros((k, k))  # D2' D2: the bias-change prior
    if m >= 2:
        # The bias' root mean square over the recording ~ bias_prior_radps: each interval's slope
        # weighted by its share of the recording (knot-invariant).
        D1 = (eye[1:] - eye[:-1]) / (h * bias_prior_radps * math.sqrt(m - 1))
        pen_line[:m, :m] = D1.T @ D1
    if m >= 3:
        D2 = (eye[2:] - 2.0 * eye[1:-1] + eye[:-2]) / (h * math.sqrt(h) * bias_walk_radps_per_sqrt_s)
        pen_bend[:m, :m] = D2.T @ D2
    if k > m:
        pen_line[m, m] = 1.0 / scale_prior**2
    return pen_line, pen_bend


@dataclass(frozen=True, eq=False)
class _Bands:
    """A symmetric matrix with two bands above its diagonal over the first ``m`` rows and columns, and
    (for the scale term) a last row and column: ``diag`` (m,), ``off1`` (m - 1,), ``off2`` (m - 2,),
    ``border`` (m,) and ``corner`` (zero when there is no scale term)."""

    diag: np.ndarray
    off1: np.ndarray
    off2: np.ndarray
    border: np.ndarray
    corner: float

    def __add__(self, other: "_Bands") -> "_Bands":
        return _Bands(self.diag + other.diag, self.off1 + other.off1, self.off2 + other.off2,
                      self.border + other.border, self.corner + other.corner)

    def scaled(self, f: float) -> "_Bands":
        return _Bands(self.diag * f, self.off1 * f, self.off2 * f, self.border * f, self.corner * f)

    def quadratic(self, c: np.ndarray, m: int) -> float:
        """``c' M c``."""
        x = c[:m]
        q = float(np.dot(self.diag, x * x)) + 2.0 * float(np.dot(self.off1, x[:-1] * x[1:]))
        q += 2.0 * float(np.dot(self.off2, x[:-2] * x[2:]))
        if c.shape[0] > m:
            q += 2.0 * float(c[m] * np.dot(self.border, x)) + self.corner * float(c[m]) ** 2
        return q

    def dense(self, k: int) -> np.ndarray:
        m = self.diag.shape[0]
        a = np.zeros((k, k))
        i = np.arange(m)
        a[i, i] = self.diag
        a[i[:-1], i[1:]] = a[i[1:], i[:-1]] = self.off1
        a[i[:-2], i[2:]] = a[i[2:], i[:-2]] = self.off2
        if k > m:
            a[:m, m] = a[m, :m] = self.border
            a[m, m] = self.corner
        return a


def _banded_penalties(knots: _Knots, k: int, bias_prior_radps, bias_walk_radps_per_sqrt_s, scale_prior):
    """:func:`_penalties` as :class:`_Bands` (the same priors, without m x m matrices)."""
    m, h = knots.m, knots.h
    z = np.zeros
    line = _Bands(z(m), z(m - 1), z(max(m - 2, 0)), z(m), 1.0 / scale_prior**2 if k > m else 0.0)
    bend = _Bands(z(m), z(m - 1), z(max(m - 2, 0)), z(m), 0.0)
    # D1' D1 from the rows (e_{i+1} - e_i) / s1; D2' D2 from the rows (e_i - 2 e_{i+1} + e_{i+2}) / s2,
    # as products of the rows' own (rounded) elements like _penalties' matrix products: the fit is
    # ill-conditioned enough (condition numbers of 1e13 and more on long walks that keep turning one
    # way) that a last-bit difference in the priors moves it by up to 1e-2 rad
    r1 = 1.0 / (h * bias_prior_radps * math.sqrt(m - 1))
    q1 = r1 * r1
    line.diag[:-1] += q1
    line.diag[1:] += q1
    line.off1[:] = -q1
    r2 = 1.0 / (h * math.sqrt(h) * bias_walk_radps_per_sqrt_s)
    row = (r2, -2.0 * r2, r2)
    for a in range(3):
        for b in range(a, 3):
            band = (bend.diag, bend.off1, bend.off2)[b - a]
            band[a : a + m - 2] += row[a] * row[b]
    return line, bend


def _solve_banded(N: _Bands, rhs: np.ndarray, m: int) -> np.ndarray:
    """``N c = rhs`` for a banded :class:`_Bands` system with its border (the scale term) by the Schur
    complement: two right-hand sides through one banded LU (:func:`pdrkit.arrays.solve_symmetric_banded`)."""
    bands = (N.diag, N.off1, N.off2)
    if rhs.shape[0] == m:
        return solve_symmetric_banded(bands, rhs)
    uv = solve_symmetric_banded(bands, np.column_stack([rhs[:m], N.border]))
    u, v = uv[:, 0], uv[:, 1]
    ck = (rhs[m] - float(np.dot(N.border, u))) / (N.corner - float(np.dot(N.border, v)))
    return np.concatenate([u - v * ck, [ck]])


@dataclass(frozen=True, eq=False)
class _Problem:
    """The binned residuals ``yb`` (and centred gyroscope headings ``gb``, for the scale term) with
    their spline basis (``j``, weights ``a0``, ``a1``), the priors, and the scale limits."""

    yb: np.ndarray
    gb: np.ndarray
    j: np.ndarray
    a0: np.ndarray
    a1: np.ndarray
    m: int
    fit_scale: bool
    pen_line: "np.ndarray | _Bands"  # dense (k, k) up to _DENSE_MAX_KNOTS knots, banded above
    pen_bend: "np.ndarray | _Bands"
    sigma_rad: float
    min_sigma_rad: float

    @property
    def k(self) -> int:
        return self.m + 1 if self.fit_scale else self.m


def _model(p: _Problem, c):
    out = c[p.j] * p.a0 + c[p.j + 1] * p.a1
    return out + c[p.m] * p.gb if p.fit_scale else out


def _solve(p: _Problem, w, sigma, stiffness):
    """Weighted least squares with the priors (the bending one times ``stiffness``)."""
    m, k, j, a0, a1, yb, gb = p.m, p.k, p.j, p.a0, p.a1, p.yb, p.gb
    wd = w / (sigma * sigma)
    if isinstance(p.pen_line, _Bands):
        return _solve_bands(p, wd, stiffness)
    diag_idx = np.arange(m)
    N = p.pen_line + stiffness * p.pen_bend
    N[diag_idx, diag_idx] += np.bincount(j, wd * a0 * a0, m) + np.bincount(j + 1, wd * a1 * a1, m)
    off = np.bincount(j, wd * a0 * a1, m - 1) if m >= 2 else np.zeros(0)
    N[diag_idx[:-1], diag_idx[1:]] += off
    N[diag_idx[1:], diag_idx[:-1]] += off
    rhs = np.zeros(k)
    rhs[:m] = np.bincount(j, wd * a0 * yb, m) + np.bincount(j + 1, wd * a1 * yb, m)
    if p.fit_scale:
        col = np.bincount(j, wd * a0 * gb, m) + np.bincount(j + 1, wd * a1 * gb, m)
        N[:m, m] += col
        N[m, :m] += col
        N[m, m] += float(np.sum(wd * gb * gb))
        rhs[m] = float(np.sum(wd * gb * yb))
    try:
        return np.linalg.solve(N, rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(N, rhs, rcond=None)[0]


def _solve_bands(p: _Problem, wd, stiffness):
    """:func:`_solve` on banded normal equations (the same sums)."""
    m, j, a0, a1, yb, gb = p.m, p.j, p.a0, p.a1, p.yb, p.gb
    N = p.pen_line + p.pen_bend.scaled(stiffness)
    N.diag[:] += np.bincount(j, wd * a0 * a0, m) + np.bincount(j + 1, wd * a1 * a1, m)
    N.off1[:] += np.bincount(j, wd * a0 * a1, m - 1)
    rhs = np.zeros(p.k)
    rhs[:m] = np.bincount(j, wd * a0 * yb, m) + np.bincount(j + 1, wd * a1 * yb, m)
    if p.fit_scale:
        N.border[:] += np.bincount(j, wd * a0 * gb, m) + np.bincount(j + 1, wd * a1 * gb, m)
        N = replace(N, corner=N.corner + float(np.sum(wd * gb * gb)))
        rhs[m] = float(np.sum(wd * gb * yb))
    try:
        c = _solve_banded(N, rhs, m)
        if np.all(np.isfinite(c)):
            return c
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(N.dense(p.k), rhs, rcond=None)[0]


def _reweight(p: _Problem, c, huber):
    """Robust weights (Huber or Tukey) and the re-estimated scale of the residuals."""
    res = np.abs(p.yb - _model(p, c))
    sigma = max(p.min_sigma_rad, 1.4826 * float(np.median(res)))
    r = res / min(sigma, p.sigma_rad)
    if huber:
        w = np.minimum(1.0, 1.5 / np.maximum(r, 1e-12))
    else:
        w = np.where(r < _TUKEY_C, (1.0 - (r / _TUKEY_C) ** 2) ** 2, 0.0)
        if not np.any(w > 0):
            w = np.ones_like(w)
    return w, sigma


def _run(p: _Problem, huber_passes: int, iterations: int):
    """One schedule of reweighting passes: the first half fit a stiff spline (a straight line, plus
    the scale term), so that a long disturbance can be rejected before the spline may bend towards
    it (graduated non-convexity), then the spline; Huber weights for the first ``huber_passes``,
    then Tukey."""
    w, sigma, c = np.ones(p.yb.shape[0]), p.sigma_rad, np.zeros(p.k)
    for it in range(iterations):
        c = _solve(p, w, sigma, 1e8 if it < iterations // 2 else 1.0)
        w, sigma = _reweight(p, c, it < huber_passes)
    return c, sigma


def _objective(p: _Problem, c, scale):
    """Tukey's robust misfit at ``scale`` plus the priors."""
    u = np.abs(p.yb - _model(p, c)) / scale
    rho = np.where(u < _TUKEY_C, (_TUKEY_C**2 / 3.0) * (1.0 - (1.0 - (u / _TUKEY_C) ** 2) ** 3), _TUKEY_C**2 / 3.0)
    if isinstance(p.pen_line, _Bands):
        return float(np.sum(rho)) + (p.pen_line + p.pen_bend).quadratic(c, p.m)
    return float(np.sum(rho)) + float(c @ ((p.pen_line + p.pen_bend) @ c))
