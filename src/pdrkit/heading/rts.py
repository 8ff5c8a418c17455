"""The whole-recording heading: RTS smoother over [heading, yaw bias] with up to three absolute references.

:func:`smoothed_heading` is what :func:`pdrkit.heading.estimate_heading` calls when
``HeadingSettings.smoother`` is set, as it is by default (``pdrkit run`` sees the whole recording, so
it can smooth; ``pdrkit live`` streams the causal filter).  On a coarse grid of ``node_s`` it fuses, around the integrated
gyroscope (:mod:`pdrkit.heading.smoother`):

1. the compass, where its samples passed the magnitude, dip, upright, turning and consistency checks
   of the estimator *and* the quasi-static field test (:mod:`pdrkit.heading.field_consistency`), each sample
   weighted by its variance plus the square of its field deviation;
2. with ``use_orientation`` on (off by default), the phone's own orientation azimuth, when the
   recording has one and north comes from the magnetometer: its bias against the compass (circular
   median of the difference on accepted compass samples) and its spread (robust, about the
   compass-only smoothed heading) are measured on the recording, not assumed;
3. with ``building_directions`` on (off by default), a soft prior toward the walk's own dominant directions on its
   straight stretches (:mod:`pdrkit.heading.building_directions`), only where those are clear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .building_directions import BuildingDirectionSettings, building_directions, direction_prior
from ..errors import PdrkitError
from .field_consistency import FieldConsistency, field_consistency
from .smoother import SmootherSettings, bin_measurements, smooth_heading

__all__ = ["HeadingSmootherSettings", "SmoothedHeading", "smoothed_heading"]

#: 1.4826 x median absolute deviation estimates a normal distribution's standard deviation.
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class HeadingSmootherSettings:
    """Settings of :func:`smoothed_heading` (units in the names).

    Parameters
    ----------
    node_s : float
        Spacing of the smoother's grid, s; the correction to the gyroscope is interpolated between nodes.
    noise : SmootherSettings
        Heading noise, yaw-bias random walk and bias prior.
    compass_correlation_s : float
        One independent compass heading per this many seconds, s.
    field_gate_rad : float
        Compass samples whose field deviates from the quasi-static (world-constant) field by more than
        this are not used, rad; inf: test off.
    field_window_s : float
        Window of the quasi-static field test, s.
    field_weight : float
        A used sample's variance is its compass variance plus ``(field_weight x deviation)^2``, rad^2.
    use_orientation : bool
        Fuse the phone's orientation azimuth as a second reference (with its measured bias and spread).
    orientation_correlation_s : float
        One independent orientation heading per this many seconds (the phone's own filter smooths), s.
    orientation_north_weight : float
        Share of north taken from the orientation, 0-1: the measured bias ``d`` (orientation minus
        compass) is split, the compass moved by ``w d`` and the orientation by ``-(1 - w) d``, so both
        agree on the same north.  0: the compass alone sets north (the orientation only shapes the
        track); 0.5: north halfway, right when both norths are equally uncertain and independent.
    gyro_scale_correction : bool
        Divide the integrated gyroscope by ``1 + scale_error`` (the estimator's compass-gyroscope fit).
    use_offset_fit : bool
        Smooth around the integrated gyroscope plus the estimator's robust compass-gyroscope offset
        (the spline the causal filter propagates with) instead of the integrated gyroscope alone: the
        smoother then estimates what the spline left.
    building_directions : bool
        Soft prior toward the walk's dominant directions where they are clear.
    directions : BuildingDirectionSettings
    rigid_spread_window_s : float
        Per window of this many seconds, raise the compass variance to the compass's robust spread
        about the gyroscope's rigid shape there (the integrated gyroscope plus a constant and a linear
        drift, fitted robustly to the accepted samples), s; inf: off.  The estimator's spread is
        measured about its offset spline, which follows slow disturbances; this one is not.  300 s:
        chosen by leave-one-route-out cross-validation (``pdrkit heading-cv``).
    """

    node_s: float = 0.2
    noise: SmootherSettings = field(default_factory=SmootherSettings)
    compass_correlation_s: float = 5.0
    field_gate_rad: float = math.radians(5.0)
    field_window_s: float = 1.0
    field_weight: float = 1.0
    use_orientation: bool = False
    orientation_correlation_s: float = 5.0
    orientation_north_weight: float = 0.0
    gyro_scale_correction: bool = False
    use_offset_fit: bool = False
    building_directions: bool = False
    directions: BuildingDirectionSettings = field(default_factory=BuildingDirectionSettings)
    rigid_spread_window_s: float = 300.0

    def __post_init__(self) -> None:
        for name in ("node_s", "field_window_s", "orientation_correlation_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PdrkitError(f"'{name}' must be a positive number of seconds; got {v!r}")
        for name in ("compass_correlation_s", "field_weight"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise PdrkitError(f"'{name}' must be a number >= 0; got {v!r}")
        w = self.orientation_north_weight
        if not (isinstance(w, (int, float)) and 0.0 <= w <= 1.0):
            raise PdrkitError(f"'orientation_north_weight' must be in [0, 1]; got {w!r}")
        w = self.rigid_spread_window_s
        if not (isinstance(w, (int, float)) and not math.isnan(w) and w > 0):
            raise PdrkitError(f"'rigid_spread_window_s' must be a positive number of seconds (inf: off); got {w!r}")
        g = self.field_gate_rad
        if not (isinstance(g, (int, float)) and not math.isnan(g) and g > 0):
            raise PdrkitError(f"'field_gate_rad' must be a positive number of rad (inf: off); got {g!r}")
        if not isinstance(self.noise, SmootherSettings):
            raise PdrkitError(f"'noise' must be a SmootherSettings; got {type(self.noise).__name__}")
        if not isinstance(self.directions, BuildingDirectionSettings):
            raise PdrkitError(f"'directions' must be a BuildingDirectionSettings; got {type(self.directions).__name__}")


@dataclass(frozen=True, eq=False)
class SmoothedHeading:
    """Result of :func:`smoothed_heading` on the estimator's grid.

    Attributes
    ----------
    smoothed_rad, filtered_rad : ndarray (n,)
        RTS-smoothed and causal (forward-filtered) heading, unwrapped, rad.
    bias_radps : ndarray (n,)
        Smoothed yaw bias (on top of the still-period estimate), rad/s.
    compass_used : ndarray of bool (n,)
        Compass samples fused (after the quasi-static field test).
    orientation_bias_rad, orientation_spread_rad : float
        Measured bias (orientation minus compass) and spread of the orientation; NaN when unused.
    directions_clear : bool or None
        Whether the building directions were clear; None when the prior is off.
    notes : tuple of str

    ``filtered_rad`` and ``bias_radps`` are interpolated from the smoother's nodes when asked for
    (the same values each time), so a caller that uses only the smoothed heading does not hold them.
    """

    smoothed_rad: np.ndarray
    compass_used: np.ndarray
    orientation_bias_rad: float
    orientation_spread_rad: float
    directions_clear: bool | None
    notes: tuple
    _fine: tuple = field(default=(), repr=False)  # (t, gyro heading, node times, node gyro, filtered, bias at the nodes)

    @property
    def filtered_rad(self) -> np.ndarray:
        t, g, tn, gn, filtered, _ = self._fine
        return _to_fine(t, g, tn, gn, filtered)

    @property
    def bias_radps(self) -> np.ndarray:
        t, _, tn, _, _, bias = self._fine
        return np.interp(t, tn, bias)


def _wrap(a):
    return np.remainder(np.asarray(a, dtype=float) + math.pi, 2 * math.pi) - math.pi


def _circular_median_offset(d: np.ndarray) -> float:
    """Median of wrapped differences about their circular mean (robust, no branch cut problem)."""
    c = math.atan2(float(np.mean(np.sin(d))), float(np.mean(np.cos(d))))
    return c + float(np.median(_wrap(d - c)))


def _grid_step(t: np.ndarray, default_s: float) -> float:
    """The estimator's grid spacing, s: the median interval (``default_s`` for a single sample)."""
    return float(np.median(np.diff(t), overwrite_input=True)) if t.size > 1 else default_s  # (the same median, no copy)


def _nodes(t: np.ndarray, node_s: float, dt: float) -> np.ndarray:
    """Grid rows of the smoother's nodes, about ``node_s`` apart on a grid of spacing ``dt`` (and the last row)."""
    stride = max(int(round(node_s / dt)), 1)
    idx = np.arange(0, t.size, stride)
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    return idx


def _run(t_nodes, gyro_nodes, streams, noise, still=None):
    du = np.concatenate([[0.0], np.diff(gyro_nodes)])
    return smooth_heading(t_nodes, du, streams, settings=noise, still=still)


def _to_fine(t, gyro_heading, t_nodes, gyro_nodes, h_nodes):
    return gyro_heading + np.interp(t, t_nodes, h_nodes - gyro_nodes)


def _field_test(t, valid, mag_uT, gyro_radps, field_deviation_rad, s: HeadingSmootherSettings, notes):
    """The quasi-static field test: clears ``valid`` where it fails (in place, noted) and returns
    ``(field_weight x deviation)^2`` per sample, rad^2, or None when the test does not run."""
    have_field = field_deviation_rad is not None or (mag_uT is not None and gyro_radps is not None)
    if not (math.isfinite(s.field_gate_rad) and have_field):
        return None
    fc = (FieldConsistency(np.asarray(field_deviation_rad, dtype=float).copy(), float(s.field_window_s))
          if field_deviation_rad is not None else field_consistency(t, mag_uT, gyro_radps, window_s=s.field_window_s))
    off = ~fc.valid(s.field_gate_rad)
    notes.append(f"quasi-static field test: compass not used where its field, rotated by the gyroscope, moves "
                 f"more than {math.degrees(s.field_gate_rad):.1f} deg within {s.field_window_s:g} s: "
                 f"{100 * np.mean(off & valid):.1f} % more of the samples")
    valid &= ~off
    del off
    dev = fc.deviation_rad
    del fc
    dev *= s.field_weight  # in place: the same operations as var + (field_weight * deviation) ** 2
    dev **= 2
    return dev


#: Fewest measured compass samples (accepted, :data:`_RIGID_SAMPLE_S` apart) in a window for its
#: rigid-shape spread to be measured.
_RIGID_MIN_SAMPLES = 50
#: The rigid-shape spread is measured on one accepted sample in every this many seconds of the grid, s
#: (a spread, not a fit: ten samples a second are plenty, and a finer grid only costs time).
_RIGID_SAMPLE_S = 0.1


def _rigid_spreads(t, z, g, valid, window_s: float, dt: float) -> list:
    """``(first, stop, spread_rad)`` of each window of about ``window_s`` (sample rows
    ``first:stop``, on a grid of spacing ``dt``): the robust spread (1.4826 x MAD) of the accepted compass samples ``z`` about the
    integrated gyroscope ``g`` plus a constant and a linear drift, on every finite accepted sample
    :data:`_RIGID_SAMPLE_S` apart on the grid; NaN in a window with fewer than
    :data:`_RIGID_MIN_SAMPLES` of them.

    The compass-minus-gyroscope residual is unwrapped in time (a gyroscope drifting by more than a
    turn in the window is a drift, not a spread), the line fitted by least squares, then again on
    the samples within three spreads of the residuals' median (twice), and the spread taken of all
    the samples' residuals, wrapped to (-pi, pi]."""
    span = float(t[-1] - t[0]) if t.size else 0.0
    k = max(int(round(span / window_s)), 1) if math.isfinite(window_s) else 1
    edges = np.searchsorted(t, np.linspace(t[0], t[-1], k + 1)[1:-1])
    stride = max(int(round(_RIGID_SAMPLE_S / dt)), 1)
    out = []
    for a, b in zip([0, *edges.tolist()], [*edges.tolist(), t.size]):
        sel = np.flatnonzero(valid[a:b])[::stride] + a
        sel = sel[np.isfinite(z[sel]) & np.isfinite(g[sel])]
        if sel.size < _RIGID_MIN_SAMPLES:
            out.append((a, b, math.nan))
            continue
        r = np.unwrap(_wrap(z[sel] - g[sel]))
        x = t[sel] - float(np.mean(t[sel]))
        keep = None
        for _ in range(3):
            if keep is not None and keep.sum() < 3:  # (a trim that leaves no line to fit: keep the last)
                break
            xk, rk = (x, r) if keep is None else (x[keep], r[keep])
            xm, rm = float(np.mean(xk)), float(np.mean(rk))
            xk = xk - xm
            c1 = float(np.dot(xk, rk - rm)) / max(float(np.dot(xk, xk)), 1e-300)  # least squares line
            e = _wrap(r - (rm + c1 * (x - xm)))
            med = float(np.median(e))
            sd = _MAD_TO_SIGMA * float(np.median(np.abs(e - med)))
            keep = np.abs(e - med) <= 3.0 * max(sd, math.radians(0.5))
        out.append((a, b, sd))
    return out


def _floor_at_rigid_spread(t, z, g, valid, var, window_s: float, dt: float, notes) -> None:
    """Raise ``var`` (in place) to the squared rigid-shape spread of each window, and note it."""
    raised, largest = 0, 0.0
    for a, b, sd in _rigid_spreads(t, z, g, valid, window_s, dt):
        if not math.isfinite(sd):
            continue
        seg = var[a:b]
        low = seg < sd * sd
        if low.any():
            raised += int(np.count_nonzero(low & valid[a:b]))
            seg[low] = sd * sd
            largest = max(largest, sd)
    if raised:
        notes.append(f"compass variance raised to its spread about the gyroscope's rigid shape (per "
                     f"{window_s:g} s, up to {math.degrees(largest):.1f} deg) on {100 * raised / max(int(valid.sum()), 1):.0f} % "
                     f"of the compass samples used")


def smoothed_heading(t_s, gyro_heading_rad, compass_rad, compass_valid, compass_var_rad2, *, settings: HeadingSmootherSettings,
                     mag_uT=None, gyro_radps=None, orientation_rad=None, orientation_usable=None,
                     gyro_scale_error: float = 0.0, still=None, offset_rad=None, field_deviation_rad=None) -> SmoothedHeading:
    """RTS-smoothed heading of a recording from its integrated gyroscope and absolute references.

    Parameters
    ----------
    t_s : array (n,)
        The estimator's uniform grid, s.
    gyro_heading_rad : array (n,)
        Integrated gyroscope yaw (still-period bias removed), rad clockwise.
    compass_rad : array (n,)
        Absolute heading of the north source (tilt-compensated compass, or the orientation when it is
        the north source), rad clockwise from north.
    compass_valid : bool array (n,)
        Samples the estimator's checks accepted.
    compass_var_rad2 : float
        Variance of one independent compass heading, rad^2 (the estimator's measured spread); > 0,
        inf: the compass is not used.
    mag_uT, gyro_radps : arrays (n, 3), optional (``gyro_radps`` may be an :class:`pdrkit.arrays.InterpolatedColumns`)
        Calibrated field and bias-free rates on the grid, device axes: for the quasi-static field test
        (skipped without them).
    orientation_rad : array (n,), optional
        The phone's orientation azimuth on the same north, rad: the second reference.
    orientation_usable : bool array (n,), optional
        Samples where the orientation may be used (e.g. not turning).
    gyro_scale_error : float
        The gyroscope's fitted scale-factor error (0.01: over-reads turns by 1 %), used with
        ``settings.gyro_scale_correction``.
    still : bool array (n,), optional
        Samples where the phone is still (the estimator's still periods): the smoother's yaw bias is
        held at the still-period estimate there, so a still phone keeps its heading.
    offset_rad : array (n,), optional
        The estimator's compass-gyroscope offset (``CompassGyroOffset.offset_rad``), for
        ``settings.use_offset_fit``.
    field_deviation_rad : array (n,), optional
        The quasi-static field test's deviations computed by the caller,
        ``field_consistency(t_s, mag_uT, gyro_radps, window_s=settings.field_window_s).deviation_rad``,
        in place of ``mag_uT`` and ``gyro_radps`` (the same test, without holding the field).

    Returns
    -------
    SmoothedHeading
    """
    s = settings
    t = np.asarray(t_s, dtype=float)
    g = np.asarray(gyro_heading_rad, dtype=float)
    if s.gyro_scale_correction and math.isfinite(gyro_scale_error) and gyro_scale_error > -0.5:
        g = g[0] + (g - g[0]) / (1.0 + gyro_scale_error)
    g_gyro = g  # the gyroscope's own shape, for the rigid-shape spread (not the offset spline's)
    if s.use_offset_fit and offset_rad is not None:
        g = g + np.asarray(offset_rad, dtype=float)
    z = np.asarray(compass_rad, dtype=float)
    v0 = compass_var_rad2
    if not (isinstance(v0, (int, float, np.floating)) and not math.isnan(v0) and v0 > 0):
        raise PdrkitError(f"'compass_var_rad2' must be a positive number of rad^2 (inf: no compass); got {v0!r}")
    valid = np.asarray(compass_valid, dtype=bool).copy()
    notes: list[str] = []
    dev = _field_test(t, valid, mag_uT, gyro_radps, field_deviation_rad, s, notes)
    var = np.full(t.size, float(compass_var_rad2))  # (made after the field test: one array fewer during it)
    dt = _grid_step(t, s.node_s)
    if math.isfinite(s.rigid_spread_window_s) and valid.any():
        _floor_at_rigid_spread(t, z, g_gyro, valid, var, s.rigid_spread_window_s, dt, notes)
    if dev is not None:
        var += dev
        del dev
    idx = _nodes(t, s.node_s, dt)
    tn, gn = t[idx], g[idx]
    still_n = None if still is None else np.asarray(still, dtype=bool)[idx]
    # rejected samples get an infinite variance rather than a NaN heading: bin_measurements skips
    # both alike (the same samples and sums), without a series-long copy of the compass
    var[~valid] = np.inf
    compass_stream = bin_measurements(t, z, var, g, tn, correlation_s=s.compass_correlation_s)
    del var
    streams = [compass_stream]
    res = _run(tn, gn, streams, s.noise, still_n)
    ori_bias = ori_spread = math.nan
    if s.use_orientation and orientation_rad is not None:
        o = np.asarray(orientation_rad, dtype=float)
        usable = np.ones(t.size, bool) if orientation_usable is None else np.asarray(orientation_usable, bool)
        usable = usable & np.isfinite(o)
        if valid.any() and usable.any():
            d = _circular_median_offset(_wrap(o[valid & usable] - z[valid & usable])) if (valid & usable).any() else 0.0
            shift = s.orientation_north_weight * d
            ori_bias = d - shift
            if shift:
                z = z + shift
                streams[0] = (compass_stream[0] + shift, compass_stream[1])
                res = _run(tn, gn, streams, s.noise, still_n)
            h1 = _to_fine(t, g, tn, gn, res.smoothed_heading_rad)
            resid = _wrap(o[usable] - ori_bias - h1[usable])
            ori_spread = max(_MAD_TO_SIGMA * float(np.median(np.abs(resid - np.median(resid)))), math.radians(0.5))
            streams.append(bin_measurements(t, np.where(usable, o - ori_bias, np.nan), np.full(t.size, ori_spread ** 2),
                                            g, tn, correlation_s=s.orientation_correlation_s))
            res = _run(tn, gn, streams, s.noise, still_n)
            notes.append(f"second reference: the phone's orientation, bias {math.degrees(d):+.1f} deg against the "
                         f"compass ({100 * s.orientation_north_weight:.0f} % of it given to the compass) and spread {math.degrees(ori_spread):.1f} deg about the smoothed heading (measured)")
    clear = None
    if s.building_directions:
        bd = building_directions(tn, res.smoothed_heading_rad, settings=s.directions)
        clear = bd.clear
        notes.append(bd.describe())
        if bd.clear:
            zp, vp = direction_prior(tn, res.smoothed_heading_rad, bd, settings=s.directions)
            streams.append((zp, vp))
            res = _run(tn, gn, streams, s.noise, still_n)
            notes.append(f"direction prior on {100 * np.mean(np.isfinite(vp)):.0f} % of the walk "
                         f"(sigma {math.degrees(s.directions.sigma_rad):g} deg per {s.directions.correlation_s:g} s)")
    notes.append(f"RTS smoother over [heading, yaw bias] on a {s.node_s:g} s grid; "
                 f"yaw bias {math.degrees(float(np.median(res.smoothed_bias_radps))):+.3f} deg/s median")
    return SmoothedHeading(
        smoothed_rad=_to_fine(t, g, tn, gn, res.smoothed_heading_rad),
        compass_used=valid,
        orientation_bias_rad=ori_bias,
        orientation_spread_rad=ori_spread,
        directions_clear=clear,
        notes=tuple(notes),
        _fine=(t, g, tn, gn, res.filtered_heading_rad, res.smoothed_bias_radps),
    )
