"""The heading estimator: every heading of a recording on one grid, and their fusion (RTS smoother by default).

Heading is the direction of the device's y axis (up the screen) projected on the horizontal plane,
in radians clockwise from north (Android's azimuth convention).  ``estimate_heading(rec)`` puts every
sensor on one uniform time grid (by time, at the fastest of the gyroscope's and magnetometer's own
measured rates, over the span both cover) and computes

* the **magnetometer** heading: the field corrected with a :class:`~pdrkit.magnetometer.MagneticCalibration`
  (given, or fitted on the recording itself when its coverage allows), tilt-compensated with the
  gravity direction (the accelerometer low-passed at its own rate; flat without an accelerometer);
* the **gyroscope** heading: the rate about the vertical (gravity direction), bias removed (estimated
  while the phone is still), integrated by time;
* the **fused** heading: :func:`pdrkit.heading.kalman.fuse_heading` with the gyroscope yaw rate as input and
  the compass as measurement.  Compass samples are rejected whose field magnitude or dip is off the
  expected value (magnetic disturbance), taken while the phone turns fast (compass lag) or is upright
  (heading ill-conditioned), or that disagree with the gyroscope-propagated heading: the compass
  minus the integrated gyroscope is fitted over the whole recording by a slowly varying offset
  (:func:`pdrkit.heading.offset.compass_gyro_offset`: robust linear spline, its slope the gyroscope's yaw bias while
  walking, plus a scale-factor term), the yaw rate is corrected by it, and samples more than
  ``consistency_gate_rad`` off it are dropped.  The compass variance R is raised to the compass's
  measured spread about that offset and scaled by the number of grid samples in its error
  correlation time, so a disturbed compass (indoors) pulls the heading slowly and the gyroscope
  carries it; by default (``HeadingSettings.smoother``) the whole-recording RTS smoother over
  [heading, yaw bias] (:mod:`pdrkit.heading.rts`) then replaces the filter's heading, on the
  compass samples the filter's screening accepted;
* the phone's own **orientation** azimuth, for comparison.

Headings are referred to true north when the declination is known (World Magnetic Model at the
recording's first GPS fix and date, ``location=``, or ``declination_deg=``), else to magnetic north;
without a magnetometer they are relative to the initial heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .._dsp import cumulative_trapezoid
from ..angles import degrees_0_360, unwrap, wrap_pi
from ..arrays import InterpolatedColumns, interp_columns, row_blocks
from ..attitude import estimate_attitude
from ..bounds import grid_length
from ..errors import PdrkitError, RecordingError
from ..magnetometer import MagneticCalibration
from .compass import compass_heading, gravity_directions, gyro_aided_calibration, self_calibration, undisturbed, upright
from .field_consistency import field_consistency
from .diagnostics import CompassDropped, HeadingLog, NoTrueNorth, Outcome
from .gyro import gyro_bias, gyro_heading, gyro_heading_upright, heading_rate, still_mask, turning
from .kalman import HeadingKalmanSettings, fuse_heading
from .noise import load_noise
from .north import declination, orientation_azimuth, orientation_heading
from .offset import CompassGyroOffset, compass_gyro_offset
from .rts import HeadingSmootherSettings, smoothed_heading

__all__ = ["HeadingSettings", "HeadingEstimate", "estimate_heading", "heading_streams", "HEADING_SOURCES", "REFERENCES",
           "GYRO_ATTITUDES"]

REFERENCES = ("true", "magnetic", "relative")
#: How the gyroscope's yaw rate is taken (:attr:`HeadingSettings.gyro_attitude`).
GYRO_ATTITUDES = ("vertical", "3d", "3d-heading")
#: The headings an estimate can hold, in this order; ``fused`` is the one the track follows.
HEADING_SOURCES = ("fused", "magnetometer", "gyroscope", "orientation")
_WHICH = HEADING_SOURCES


@dataclass(frozen=True)
class HeadingSettings:
    """Tuning of :func:`estimate_heading`, in physical units.

    Parameters
    ----------
    gravity_cutoff_hz : float
        Low-pass cut-off for the gravity direction from the accelerometer, Hz.  Walking accelerations
        (steps near 2 Hz) are attenuated 16-fold by the default 2nd-order 0.5 Hz zero-phase filter.
    still_rate_radps : float
        The phone counts as still where the gyroscope magnitude stays below this, rad/s ...
    still_min_duration_s : float
        ... for at least this long, s.  Still samples give the gyroscope bias.
    field_tolerance : float
        Compass samples whose field magnitude differs from the expected by more than this fraction
        are rejected as magnetically disturbed.
    dip_tolerance_rad : float
        ... or whose dip (inclination) differs from the expected by more than this, rad.
    max_compass_rate_radps : float
        Compass samples are not used while the heading turns faster than this, rad/s: phone
        magnetometers lag (internal filtering, timestamps offset from the gyroscope's by 0.1-0.3 s),
        so during a turn the compass is off by rate x lag, while the gyroscope is at its best.
    turn_window_s : float
        ... with the rate averaged over this window, s, so the sway of each step (which averages
        out) does not count as turning.
    max_upright_rad : float
        Compass samples are not used while the device y axis is more than this above or below the
        horizontal, rad: the heading of its horizontal projection is then ill-conditioned (a phone held
        upright or in a pocket; its horizontal part shrinks as the cosine of the elevation).
    consistency_gate_rad : float
        Compass samples more than this off the gyroscope-propagated heading are rejected, rad: the
        compass minus the integrated gyroscope is fitted, robustly and over the whole recording, by a
        slowly varying offset (:func:`compass_gyro_offset`), and samples off that offset by more than
        this are magnetically disturbed even when their field magnitude and dip look right.  inf: off.
    max_compass_spread_rad : float
        A compass whose robust spread about that offset exceeds this, rad, carries no usable north
        (errors of a uniformly random heading have a spread near 100 deg; undisturbed and indoor
        corpus walks are 2-24 deg): it is not fused, and the heading is the gyroscope's, relative to
        the start, said under ``skipped`` (unless ``orientation_north`` finds north elsewhere).
        inf: always fuse.
    orientation_north : bool
        Without a usable magnetometer, take north from the phone's own orientation stream (the
        azimuth of its fusion, which runs on the phone's own calibrated magnetometer), screened and
        fused like the compass; the heading is then true (or magnetic) instead of relative.
    offset_knot_s : float
        Knot spacing of that offset (a linear spline), s: the finest time scale of gyroscope bias changes
        it can follow (the priors below do not depend on it).
    bias_prior_radps : float
        Prior root mean square of the gyroscope's yaw bias left after the still-period estimate, rad/s (the offset's slope is the bias; it is corrected while walking, not only while still).
    bias_walk_radps_per_sqrt_s : float
        Random-walk intensity of that bias, rad/s per square-root second: over ``T`` seconds the bias
        changes by this x sqrt(T) (default 0.5 deg/s per minute).
    gyro_scale_prior : float
        Prior standard deviation of the gyroscope's scale-factor error, a fraction (0: not fitted).
    compass_correlation_s : float
        Correlation time of compass heading errors, s: tilt errors and the local field change with the
        walker's position, not from sample to sample, so one compass heading per this many seconds is
        independent.  The filter's per-sample R is ``kalman.compass_variance_rad2`` times the number of
        grid samples in this time (0: one independent heading per magnetometer sample, as before).
    kalman : HeadingKalmanSettings
        Filter noise (q, R); replaced by a still recording's measurement when ``noise=`` is given.
    grid_rate_hz : float or None
        Rate of the common time grid, Hz; None: the fastest of the gyroscope's and magnetometer's rates.
    self_calibrate : bool
        Fit the magnetometer calibration on the recording itself when none is given.
    gyro_attitude : str
        How the gyroscope's yaw rate is taken: ``"vertical"`` (default), the rate about each
        sample's vertical from the low-passed accelerometer; ``"3d"``, the rate about the world
        vertical of the 3-D attitude propagated with the full gyroscope and tilt-corrected by
        gravity (:func:`pdrkit.attitude.estimate_attitude`); ``"3d-heading"``, from the same attitude,
        the rate of the heading of the device y axis (the compass's heading; exact under coning, but
        it amplifies in-hand rotations about the screen normal by 1/cos(elevation)).  Both 3-D modes
        fall back to ``"vertical"`` without an accelerometer.
    upright_swing_heading : bool
        With ``gyro_attitude="vertical"``: wherever the phone is upright for at least 5 s (the device
        y axis more than ``max_upright_rad`` from the horizontal, the samples the compass leaves out:
        a trouser pocket, a hand hanging by the side), the gyroscope heading follows the azimuth of
        the device axis the phone swings about, from the 3-D attitude
        (:func:`pdrkit.heading.gyro.gyro_heading_upright`), instead of the rate about the
        low-passed vertical, which misses much of a swinging phone's turns (ipin2019 rectangle:
        63-67 deg for each 90 deg corner).  ``notes`` say where.  False: the rate about the vertical
        everywhere.  A recording without such a stretch is the same either way, bit for bit.
    smoother : HeadingSmootherSettings or None
        Fuse with the whole-recording RTS smoother over [heading, yaw bias]
        (:mod:`pdrkit.heading.rts`: quasi-static field test, the phone's orientation as a second
        reference, building-direction prior) after the causal filter's screening (default:
        ``HeadingSmootherSettings()``, the settings chosen by leave-one-route-out cross-validation on
        the IPIN 2023 dev loops and checked on every other source with position truth,
        ``docs/accuracy.md``); None: the causal Kalman filter (what a live mode has).
    """

    gravity_cutoff_hz: float = 0.5
    still_rate_radps: float = 0.05
    still_min_duration_s: float = 1.0
    field_tolerance: float = 0.15
    dip_tolerance_rad: float = math.radians(10.0)
    max_compass_rate_radps: float = 0.5
    turn_window_s: float = 0.5
    max_upright_rad: float = math.radians(70.0)
    consistency_gate_rad: float = math.radians(15.0)
    max_compass_spread_rad: float = math.radians(60.0)
    orientation_north: bool = True
    offset_knot_s: float = 30.0
    bias_prior_radps: float = math.radians(0.5)
    bias_walk_radps_per_sqrt_s: float = math.radians(0.5) / math.sqrt(60.0)
    gyro_scale_prior: float = 0.01
    compass_correlation_s: float = 1.0
    kalman: HeadingKalmanSettings = field(default_factory=HeadingKalmanSettings)
    grid_rate_hz: float | None = None
    self_calibrate: bool = True
    gyro_attitude: str = "vertical"
    upright_swing_heading: bool = True
    smoother: HeadingSmootherSettings | None = field(default_factory=HeadingSmootherSettings)

    def __post_init__(self) -> None:
        if self.smoother is not None and not isinstance(self.smoother, HeadingSmootherSettings):
            raise PdrkitError(f"'smoother' must be a HeadingSmootherSettings or None; got {type(self.smoother).__name__}")
        if self.gyro_attitude not in GYRO_ATTITUDES:
            raise PdrkitError(f"'gyro_attitude' must be one of {', '.join(GYRO_ATTITUDES)}; got {self.gyro_attitude!r}")
        for name in ("gravity_cutoff_hz", "still_rate_radps", "still_min_duration_s", "field_tolerance", "dip_tolerance_rad", "max_compass_rate_radps", "turn_window_s", "max_upright_rad", "offset_knot_s", "bias_prior_radps", "bias_walk_radps_per_sqrt_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
        for name in ("consistency_gate_rad", "max_compass_spread_rad"):
            g = getattr(self, name)
            if not (isinstance(g, (int, float)) and not math.isnan(g) and g > 0):
                raise PdrkitError(f"'{name}' must be a positive number of rad (inf: off); got {g!r}")
        sp = self.gyro_scale_prior
        if not (isinstance(sp, (int, float)) and math.isfinite(sp) and sp >= 0):
            raise PdrkitError(f"'gyro_scale_prior' must be a fraction >= 0; got {sp!r}")
        c = self.compass_correlation_s
        if not (isinstance(c, (int, float)) and math.isfinite(c) and c >= 0):
            raise PdrkitError(f"'compass_correlation_s' must be a number of seconds >= 0; got {c!r}")
        if self.grid_rate_hz is not None and not (math.isfinite(self.grid_rate_hz) and self.grid_rate_hz > 0):
            raise PdrkitError(f"'grid_rate_hz' must be a positive number of Hz or None; got {self.grid_rate_hz!r}")
        if not isinstance(self.kalman, HeadingKalmanSettings):
            raise PdrkitError(f"'kalman' must be a HeadingKalmanSettings; got {type(self.kalman).__name__}")


@dataclass(frozen=True, eq=False)
class HeadingEstimate:
    """Headings on one time grid, rad clockwise from north, **unwrapped** (continuous, not in [0, 2 pi)).

    Attributes
    ----------
    t_s : ndarray (n,)
        Uniform time grid, seconds since the recording's first sample.
    fused_rad : ndarray (n,)
        Fused heading (the RTS smoother's by default, the causal filter's with ``smoother=None``;
        ``method`` says which), or the only one available.
    magnetometer_rad, gyroscope_rad, orientation_rad : ndarray (n,) or None
        Tilt-compensated compass; integrated gyroscope (starting at the fused heading); the phone's own
        azimuth, referred to the same north.  None when unavailable (see ``skipped``).
    reference : {"true", "magnetic", "relative"}
    declination_deg : float or None
        Declination added to magnetic headings (true = magnetic + declination).
    skipped : list of str
        ``"what: why"`` for everything that could not be computed.
    notes : list of str
        Decisions and assumptions (calibration fit, flat-phone assumption, rejected compass share...).
    compass_valid : ndarray of bool (n,) or None
        Compass samples accepted by the fusion (not magnetically disturbed).
    gyro_bias_radps : ndarray (3,) or None
        Gyroscope bias removed.
    mag_calibration : MagneticCalibration or None
        Calibration applied to the magnetometer.
    kalman : HeadingKalmanSettings or None
        Filter settings used (R already scaled to the grid rate).
    offset_fit : CompassGyroOffset or None
        The robust compass-gyroscope fit (compass spread, gyroscope scale error and yaw bias while
        walking); None without both sensors.
    method : str
        What produced ``fused_rad``: "kalman filter" (causal), "rts smoother" (whole recording),
        "gyroscope" or "compass" (one sensor only).
    compass_rejections : dict of str to ndarray of bool (n,), or None
        Why compass samples were not used, one mask per check in the order applied (``magnetic
        disturbance``, ``phone upright``, ``turning fast``, ``disagrees with the gyroscope``); a
        sample may be in several.  None without a compass.
    """

    t_s: np.ndarray
    fused_rad: np.ndarray
    magnetometer_rad: np.ndarray | None
    gyroscope_rad: np.ndarray | None
    orientation_rad: np.ndarray | None
    reference: str
    declination_deg: float | None
    skipped: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    compass_valid: np.ndarray | None = None
    gyro_bias_radps: np.ndarray | None = None
    mag_calibration: MagneticCalibration | None = None
    kalman: HeadingKalmanSettings | None = None
    offset_fit: CompassGyroOffset | None = None
    method: str = "kalman filter"
    compass_rejections: dict | None = None

    def series(self, which: str = "fused") -> np.ndarray:
        """The unwrapped heading array named ``which`` (fused, magnetometer, gyroscope, orientation).

        Parameters
        ----------
        which : {"fused", "magnetometer", "gyroscope", "orientation"}

        Returns
        -------
        ndarray, shape (n,)
            ``<which>_rad``: rad clockwise from north, unwrapped, on ``t_s`` (the attribute itself,
            not a copy).

        Raises
        ------
        PdrkitError
            ``which`` is not one of these names, or that heading is not available (the message
            gives its ``skipped`` reason).
        """
        if which not in _WHICH:
            raise PdrkitError(f"'which' must be one of {', '.join(_WHICH)}; got {which!r}")
        arr = getattr(self, f"{which}_rad")
        if arr is None:
            why = next((s for s in self.skipped if s.startswith(which)), f"{which}: not available")
            raise PdrkitError(f"no {which} heading ({why})")
        return arr

    def at(self, t_s, which: str = "fused"):
        """Heading at arbitrary times by circular (unwrapped-linear) interpolation, rad in [0, 2 pi).

        Times outside the grid get the first/last value.  Scalar in, float out; array in, array out.

        Parameters
        ----------
        t_s : float or array_like
            Times, seconds since the recording's first sample, finite.
        which : {"fused", "magnetometer", "gyroscope", "orientation"}
            The heading to interpolate (:meth:`series`).

        Returns
        -------
        float or ndarray
            Heading, rad clockwise from north in [0, 2 pi); an array of the shape of ``t_s``.

        Raises
        ------
        PdrkitError
            ``which`` unknown or not available, or ``t_s`` has non-finite values.
        """
        arr = self.series(which)
        t = np.asarray(t_s, dtype=float)
        if not np.all(np.isfinite(t)):
            raise PdrkitError("'t_s' has non-finite values")
        h = np.mod(np.interp(t, self.t_s, arr), 2 * math.pi)
        h = np.where(h >= 2 * math.pi, 0.0, h)
        return float(h) if h.ndim == 0 else h

    def to_frame(self):
        """pandas DataFrame with the ``heading.csv`` columns: ``t_s``, ``fused_deg`` and, where available,
        ``magnetometer_deg``, ``gyroscope_deg``, ``orientation_deg``; degrees in [0, 360)."""
        import pandas as pd

        cols = {"t_s": self.t_s}
        for which in _WHICH:
            arr = getattr(self, f"{which}_rad")
            if arr is not None:
                cols[f"{which}_deg"] = degrees_0_360(arr)
        return pd.DataFrame(cols)

    def summary(self) -> dict:
        """JSON-ready description for ``summary.json``."""
        out = {
            "heading_reference": self.reference,
            "declination_deg": None if self.declination_deg is None else round(self.declination_deg, 3),
            "samples": int(self.t_s.shape[0]),
            "rate_hz": round(float(1.0 / np.median(np.diff(self.t_s))), 3) if self.t_s.shape[0] > 1 else None,
            "available": [w for w in _WHICH if getattr(self, f"{w}_rad") is not None],
            "heading_method": self.method,
        }
        if self.compass_valid is not None:
            out["compass_rejected_fraction"] = round(float(1.0 - np.mean(self.compass_valid)), 4)
        if self.gyro_bias_radps is not None:
            out["gyro_bias_radps"] = [round(float(v), 6) for v in self.gyro_bias_radps]
        if self.mag_calibration is not None:
            out["mag_calibration"] = self.mag_calibration.to_dict()
        if self.offset_fit is not None and np.isfinite(self.offset_fit.spread_rad):
            out["compass_spread_deg"] = round(math.degrees(self.offset_fit.spread_rad), 2)
            out["gyro_scale_error_pct"] = round(100.0 * self.offset_fit.scale_error, 3)
            out["gyro_walking_bias_median_degps"] = round(math.degrees(float(np.median(self.offset_fit.bias_radps))), 4)
        if self.kalman is not None:
            out["kalman"] = self.kalman.to_dict()
        out["skipped"] = list(self.skipped)
        out["notes"] = list(self.notes)
        return out


def heading_streams(rec):
    """(gyroscope, magnetometer) streams of ``rec`` that a heading can use: each None when absent
    or with fewer than 2 samples.

    Parameters
    ----------
    rec : Recording

    Returns
    -------
    (Stream or None, Stream or None)
        The gyroscope (rad/s) and the magnetometer (uT) streams.
    """
    return tuple(s if s is not None and len(s) >= 2 else None for s in (rec.gyroscope, rec.magnetometer))


def estimate_heading(rec, *, mag_calibration: MagneticCalibration | None = None, declination_deg: float | None = None, location=None, noise=None, settings: HeadingSettings | None = None) -> HeadingEstimate:
    """Fused, magnetometer, gyroscope and orientation headings of a recording.

    Parameters
    ----------
    rec : Recording
        Needs a gyroscope and/or a magnetometer; uses the accelerometer (tilt), orientation (for
        comparison) and GPS (declination) when present.
    mag_calibration : MagneticCalibration, optional
        Hard/soft-iron correction (e.g. fitted on a separate calibration recording).  None: fit on this
        recording when its coverage allows (``settings.self_calibrate``), else no correction.
    declination_deg : float, optional
        Declination, degrees east; overrides the World Magnetic Model.
    location : (lat_deg, lon_deg), optional
        Where the recording was made, for the World Magnetic Model (declination, and the expected field
        for calibration and disturbance checks); overrides the recording's first GPS fix.
    noise : HeadingNoise, Recording, path or dict, optional
        A still recording (or its ``pdrkit noise --json`` output) giving the filter's q and R.
    settings : HeadingSettings, optional

    Returns
    -------
    HeadingEstimate

    Raises
    ------
    PdrkitError
        Neither a gyroscope nor a magnetometer; bad ``declination_deg``/``location``/``noise``.
    """
    if not hasattr(rec, "streams") or not hasattr(rec, "source"):
        raise PdrkitError(f"'rec' must be a Recording (pdrkit.read(path) reads one); got {type(rec).__name__}")
    settings, declination_deg, location = _checked_arguments(settings, mag_calibration, declination_deg, location)
    gyro, mag = heading_streams(rec)
    if gyro is None and mag is None:
        raise RecordingError(rec.source, "no gyroscope or magnetometer samples: heading cannot be estimated")
    log = HeadingLog()
    grid = _common_grid(gyro, mag, settings, log)
    ups = _verticals(rec.accelerometer, grid, settings, log)
    field_model, decl = declination(rec, declination_deg, location, log)
    reference = _reference_before_fusion(decl, grid.mag, log)
    kalman, noise_obj = _filter_noise(settings.kalman, noise, log)
    gyro_h, bias = _gyroscope(grid, ups, rec.accelerometer, settings, noise_obj, log)
    cal = None if grid.mag is None else self_calibration(grid.mag.values, mag_calibration, settings, field_model, log, ups.mag)
    if cal is not None and cal.fit == "none" and mag_calibration is None and settings.self_calibrate:
        if gyro_h is not None:  # too few directions for a ring: the gyroscope's turns may still tell the offset
            cal = gyro_aided_calibration(grid.mag, ups.mag, grid.t, gyro_h, field_model, log) or cal
        if cal.fit == "none":
            log.note("the magnetometer could not be calibrated on this recording: north is the raw field's, right for a "
                     "magnetometer the phone calibrates itself (Android's calibrated field, what most apps record), off by "
                     "up to asin(offset / horizontal field) for an uncalibrated one (give a recording of the phone turned "
                     "every way: --mag-calibration REC)")
    ups = ups.grid  # the up vectors at the streams' own samples are not needed past here (86 MB each for ten hours at 100 Hz)
    compass = _magnetometer(grid, ups, decl, cal, field_model, settings, log)
    del ups  # not needed past here
    compass = _field_test(grid, compass, bias, settings)
    yaw_rate = turn = None
    if gyro_h is not None:
        yaw_rate = heading_rate(grid.t, gyro_h)
        turn = turning(yaw_rate, settings.turn_window_s * grid.rate, settings.max_compass_rate_radps)
    north = (_North(compass.heading, compass.valid, None, reference, "magnetometer", dict(compass.rejections)) if compass
             else _North(None, None, None, reference, None, None))
    if gyro_h is not None and compass is not None:
        north = _screen_compass(grid, gyro_h, north, turn, settings, log)
    ori = rec.orientation
    ori_az = orientation_azimuth(rec, ori, grid.t, decl) if ori is not None and len(ori) >= 2 else None
    if gyro_h is not None and north.heading is None and settings.orientation_north and ori_az is not None:
        north = _orientation_north(grid, gyro_h, north, ori_az, turn, grid.mag is not None, settings, log)
    kal_used, method = None, "gyroscope" if gyro_h is not None else "compass"
    if gyro_h is not None and north.heading is not None:
        north_stream = grid.mag if north.source == "magnetometer" else ori
        fused, kal_used, valid, r_compass, off_gyro = _fuse(grid, gyro_h, yaw_rate, north, north_stream, kalman, settings, log,
                                                            heading=settings.smoother is None)
        yaw_rate = None  # not needed past the filter (memory of long recordings)
        north, method = replace(north, valid=valid), "kalman filter"
        if off_gyro is not None:
            north = replace(north, rejections={**north.rejections, "disagrees with the gyroscope": off_gyro})
        if settings.smoother is not None:
            fused, valid = _smooth(grid, gyro_h, bias, north, r_compass, compass, ori_az, turn, settings, log)
            north, method = replace(north, valid=valid), "rts smoother"
        gyro_out = gyro_h + (fused[0] - gyro_h[0])
    elif gyro_h is not None:
        fused, gyro_out = gyro_h.copy(), gyro_h
        if grid.mag is None:
            log.note("no magnetometer: the heading is the integrated gyroscope, relative to the start (0)")
            north = replace(north, reference="relative")
    else:
        fused, gyro_out = _fill_rejected(grid.t, unwrap(north.heading), north.valid), None
        log.note("no gyroscope: the fused heading is the compass alone (disturbed samples interpolated)")
    mag_out = unwrap(north.heading) if north.heading is not None and north.source != "orientation" else None
    ori_out = orientation_heading(ori_az, north.reference, log)
    skipped, notes = log.render(Outcome(north.reference, north.source))
    return HeadingEstimate(
        t_s=grid.t, fused_rad=fused, magnetometer_rad=mag_out, gyroscope_rad=gyro_out, orientation_rad=ori_out,
        reference=north.reference, declination_deg=decl, skipped=skipped, notes=notes, compass_valid=north.valid,
        gyro_bias_radps=bias, mag_calibration=compass.calibration if compass else None, kalman=kal_used,
        offset_fit=north.fit, method=method, compass_rejections=north.rejections if north.valid is not None else None,
    )


# ----------------------------------------------------------------------------------------------
# The steps of estimate_heading, in its order
# ----------------------------------------------------------------------------------------------


def _checked_arguments(settings, mag_calibration, declination_deg, location):
    """``(settings, declination_deg, location)`` validated and normalised."""
    settings = settings if settings is not None else HeadingSettings()
    if not isinstance(settings, HeadingSettings):
        raise PdrkitError(f"'settings' must be a HeadingSettings; got {type(settings).__name__}")
    if mag_calibration is not None and not isinstance(mag_calibration, MagneticCalibration):
        raise PdrkitError(f"'mag_calibration' must be a MagneticCalibration; got {type(mag_calibration).__name__}")
    if declination_deg is not None:
        try:
            declination_deg = float(declination_deg)
        except (TypeError, ValueError) as e:
            raise PdrkitError(f"'declination_deg' must be a number of degrees; got {declination_deg!r}") from e
        if not (math.isfinite(declination_deg) and -180.0 <= declination_deg <= 180.0):
            raise PdrkitError(f"'declination_deg' must be in [-180, 180]; got {declination_deg!r}")
    if location is not None:
        try:
            lat, lon = (float(v) for v in location)
        except (TypeError, ValueError) as e:
            raise PdrkitError(f"'location' must be (lat_deg, lon_deg); got {location!r}") from e
        if not (math.isfinite(lat) and -90.0 <= lat <= 90.0 and math.isfinite(lon) and -180.0 <= lon <= 360.0):
            raise PdrkitError(f"'location' must be (lat_deg, lon_deg) with the latitude in [-90, 90] and the longitude "
                              f"in [-180, 360]; got {location!r}")
        location = (lat, lon)
    return settings, declination_deg, location


@dataclass(frozen=True, eq=False)
class _Grid:
    """The common uniform time grid ``t`` (s) at ``rate`` (Hz), and the streams that overlap it."""

    t: np.ndarray
    rate: float
    gyro: object
    mag: object


def _common_grid(gyro, mag, settings, log) -> _Grid:
    """By time, at the fastest of the streams' own rates (or ``settings.grid_rate_hz``), over the
    span both cover; a stream that does not overlap the other is dropped (the shorter one)."""
    streams = [s for s in (gyro, mag) if s is not None]
    t0 = max(float(s.t_s[0]) for s in streams)
    t1 = min(float(s.t_s[-1]) for s in streams)
    if t1 <= t0:
        longer = max(streams, key=lambda s: s.span_s)
        other = mag if longer is gyro else gyro
        log.skip(f"{other.name}: its samples do not overlap the {longer.name}'s in time")
        if other is mag:
            mag = None
        else:
            gyro = None
        streams = [longer]
        t0, t1 = float(longer.t_s[0]), float(longer.t_s[-1])
    rate = settings.grid_rate_hz or max(s.rate_hz for s in streams)
    grid_length(t1 - t0, rate, sum(len(s) for s in streams))  # bounded by the samples, not the span
    n = int(math.floor((t1 - t0) * rate + 1e-9)) + 1
    return _Grid(t0 + np.arange(n) / rate, rate, gyro, mag)


@dataclass(frozen=True, eq=False)
class _Verticals:
    """Upward unit vectors (device frame) on the grid and at the gyroscope's and magnetometer's own
    samples (None where not needed, or without an accelerometer for the magnetometer)."""

    grid: np.ndarray
    gyro: np.ndarray | None
    mag: np.ndarray | None


def _verticals(acc, grid: _Grid, settings, log) -> _Verticals:
    """Gravity from the accelerometer, low-passed once for every set of times; flat without one."""
    gyro, mag = grid.gyro, grid.mag
    if acc is not None and len(acc) >= 2:
        wanted = [grid.t] + [s.t_s for s in (gyro, mag) if s is not None]
        ups = gravity_directions(acc.t_s, acc.values, wanted, settings.gravity_cutoff_hz)
        up_grid = ups.pop(0)
        up_gyro = ups.pop(0) if gyro is not None else None
        up_mag = ups.pop(0) if mag is not None else None
        return _Verticals(up_grid, up_gyro, up_mag)
    log.note("no accelerometer: the phone is assumed to lie flat (face up), no tilt compensation")
    face_up = np.array([0.0, 0.0, 1.0])
    return _Verticals(np.broadcast_to(face_up, (grid.t.shape[0], 3)),
                      None if gyro is None else np.broadcast_to(face_up, (len(gyro), 3)), None)


def _reference_before_fusion(decl, mag, log) -> str:
    """True north with a declination, magnetic without one, relative without a magnetometer."""
    if decl is not None and mag is not None:
        return "true"
    if mag is not None:
        log.skip(NoTrueNorth())
        return "magnetic"
    return "relative"


def _filter_noise(kalman, noise, log):
    """``(kalman settings, HeadingNoise or None)``: q and R from a still recording when given."""
    if noise is None:
        return kalman, None
    noise_obj = load_noise(noise)
    kalman = noise_obj.kalman_settings(kalman)
    log.note(
        f"filter noise from still recording {noise_obj.source or '(given)'}: "
        f"q = {kalman.process_noise_rad2ps:.3g} rad^2/s, R = {kalman.compass_variance_rad2:.3g} rad^2"
    )
    return kalman, noise_obj


def _gyroscope(grid: _Grid, ups: _Verticals, acc, settings, noise_obj, log):
    """``(integrated heading on the grid, bias)``, or ``(None, None)`` without a gyroscope.  The yaw
    rate is about each sample's vertical, or from the 3-D attitude (``settings.gyro_attitude``)."""
    gyro = grid.gyro
    if gyro is None:
        log.skip("gyroscope heading: no gyroscope stream")
        return None, None
    bias = gyro_bias(gyro, settings, noise_obj, log)
    if settings.gyro_attitude == "vertical":
        if settings.upright_swing_heading and acc is not None and len(acc) >= 2:
            heading, stretches = gyro_heading_upright(gyro, bias, ups.gyro, grid.t, acc, settings.max_upright_rad)
            if stretches:
                total = sum(s.t_end_s - s.t_start_s for s in stretches)
                span = max(float(gyro.t_s[-1] - gyro.t_s[0]), 1e-9)
                parts = "; ".join(f"{s.t_start_s:.1f}-{s.t_end_s:.1f} s about ({s.axis[0]:.2f}, 0, {s.axis[2]:.2f}), "
                                  f"swing {math.degrees(s.swing_radps):.0f} deg/s rms"
                                  + (f", {s.gaps} gyroscope gap(s) stepped over by the rate about the vertical" if s.gaps else "")
                                  for s in stretches[:5])
                more = f"; and {len(stretches) - 5} more" if len(stretches) > 5 else ""
                log.note(f"phone upright for {total:.1f} s ({100 * total / span:.0f} % of the gyroscope's span): "
                         f"gyroscope heading there from the azimuth of the device axis it swings about (3-D attitude), "
                         f"not the rate about the low-passed vertical: {parts}{more}")
            return heading, bias
        return gyro_heading(gyro, bias, ups.gyro, grid.t), bias
    if acc is None or len(acc) < 2:
        log.note(f"gyro_attitude {settings.gyro_attitude!r} needs an accelerometer: yaw rate about the assumed vertical instead")
        return gyro_heading(gyro, bias, ups.gyro, grid.t), bias
    att = estimate_attitude(gyro.t_s, gyro.values - bias, acc.t_s, acc.values)
    three_d_heading = settings.gyro_attitude == "3d-heading"
    log.note("gyroscope yaw rate from the 3-D attitude (full gyroscope, tilt corrected by gravity): "
             + ("heading of the device y axis" if three_d_heading else "rate about the world vertical"))
    rate = att.heading_rate_radps if three_d_heading else att.yaw_rate_radps
    return np.interp(grid.t, gyro.t_s, cumulative_trapezoid(rate, gyro.t_s)), bias


@dataclass(frozen=True, eq=False)
class _Compass:
    """The compass heading on the grid (rad, referred to true north with a declination), the samples
    that passed the field and upright checks, the calibration applied, the calibrated field on the
    grid (uT, (n, 3)) until :func:`_field_test` replaces it by the smoother's field deviations (rad,
    (n,)) or, without that test, by None."""

    heading: np.ndarray
    valid: np.ndarray
    calibration: MagneticCalibration
    field_uT: np.ndarray | None
    rejections: dict
    field_deviation_rad: np.ndarray | None = None


def _magnetometer(grid: _Grid, up_grid, decl, cal, field_model, settings, log) -> _Compass | None:
    """Tilt-compensate and screen the magnetometer with its calibration ``cal`` (None without one),
    ``up_grid`` the up vectors on the grid."""
    mag = grid.mag
    if mag is None:
        log.skip("magnetometer heading: no magnetometer stream")
        return None
    b_cal = interp_columns(grid.t, mag.t_s, mag.values, transform=cal.apply)
    compass = compass_heading(b_cal, up_grid)
    if decl is not None:
        compass = compass + math.radians(decl)
    valid = undisturbed(b_cal, up_grid, cal, field_model, settings, log)
    up_right = upright(up_grid, settings.max_upright_rad)
    rejections = {"magnetic disturbance": ~valid, "phone upright": up_right}
    if up_right.any():
        log.note(
            f"compass not used while the device y axis is more than {math.degrees(settings.max_upright_rad):.0f} deg "
            f"from the horizontal (phone upright: its heading is ill-conditioned): {100 * up_right.mean():.1f} % of samples"
        )
        valid = valid & ~up_right
    return _Compass(compass, valid, cal, b_cal, rejections)


def _field_test(grid: _Grid, compass: _Compass | None, bias, settings) -> _Compass | None:
    """The smoother's quasi-static field test (:func:`pdrkit.heading.field_consistency.field_consistency`)
    run while the calibrated field is at hand, its deviations kept in place of the field (which
    nothing else needs: an (n,) array instead of (n, 3) for the rest of the estimate).  Without the
    test (the causal filter, no gyroscope, or no gate) the field is dropped all the same: ten hours
    at 100 Hz, 82 MiB held through the causal filter for nothing."""
    sm = settings.smoother
    if compass is None:
        return None
    if grid.gyro is None or sm is None or not math.isfinite(sm.field_gate_rad):
        return replace(compass, field_uT=None)
    gyro = InterpolatedColumns(grid.t, grid.gyro.t_s, grid.gyro.values, subtract=bias)  # bias-free, by blocks
    dev = field_consistency(grid.t, compass.field_uT, gyro, window_s=sm.field_window_s).deviation_rad
    return replace(compass, field_uT=None, field_deviation_rad=dev)


@dataclass(frozen=True, eq=False)
class _North:
    """The absolute heading the filter corrects the gyroscope with (None: none), its accepted samples,
    its offset fit against the gyroscope, the reference it gives, and where it comes from
    ("magnetometer", "orientation" or None), and why samples were rejected (a mask per reason)."""

    heading: np.ndarray | None
    valid: np.ndarray | None
    fit: CompassGyroOffset | None
    reference: str
    source: str | None
    rejections: dict | None = None


def _fit_offset(grid: _Grid, north_rad, gyro_h, usable, settings) -> CompassGyroOffset:
    return compass_gyro_offset(
        grid.t, north_rad, gyro_h, usable, knot_s=settings.offset_knot_s, bias_prior_radps=settings.bias_prior_radps,
        bias_walk_radps_per_sqrt_s=settings.bias_walk_radps_per_sqrt_s, scale_prior=settings.gyro_scale_prior,
    )


def _screen_compass(grid: _Grid, gyro_h, north: _North, turn, settings, log) -> _North:
    """Drop compass samples taken while turning, fit the offset against the gyroscope, and drop the
    compass altogether when nothing passes or its spread shows no usable north."""
    valid, rejections = north.valid, north.rejections
    if turn.any():
        rejections = {**rejections, "turning fast": turn}
        log.note(
            f"compass not used while turning faster than {math.degrees(settings.max_compass_rate_radps):.0f} deg/s: "
            f"{100 * turn.mean():.1f} % of samples"
        )
        valid = valid & ~turn
    if not valid.any():
        log.skip(CompassDropped("no compass sample passed the disturbance, upright and turning checks"))
        return _North(None, valid, None, "relative", None, rejections)  # valid stays: all False, no compass sample used
    fit = _fit_offset(grid, north.heading, gyro_h, valid, settings)
    if math.isfinite(fit.spread_rad) and fit.spread_rad > settings.max_compass_spread_rad:
        log.skip(CompassDropped(
            f"the compass is unusable in this recording (its spread about the gyroscope-propagated heading "
            f"is {math.degrees(fit.spread_rad):.0f} deg, above {math.degrees(settings.max_compass_spread_rad):.0f})"
        ))
        return _North(None, np.zeros_like(valid), None, "relative", None, rejections)  # no compass sample used
    return replace(north, valid=valid, fit=fit, rejections=rejections)


def _orientation_north(grid: _Grid, gyro_h, north: _North, ori_az, turn, have_mag: bool, settings, log) -> _North:
    """Without a usable magnetometer, the phone's own orientation (its fusion runs on the phone's
    calibrated magnetometer), screened and fused the same way as the compass."""
    az, oref = wrap_pi(ori_az[0]), ori_az[1]
    ov = ~turn
    ofit = _fit_offset(grid, az, gyro_h, ov, settings) if ov.any() else None
    if ofit is not None and math.isfinite(ofit.spread_rad) and ofit.spread_rad <= settings.max_compass_spread_rad:
        why = "unusable" if have_mag else "absent"
        log.note(f"north from the phone's own orientation ({oref} north; its spread about the gyroscope "
                 f"{math.degrees(ofit.spread_rad):.1f} deg): the magnetometer is {why}")
        return _North(az, ov, ofit, oref, "orientation", {"turning fast": turn})
    if ofit is not None:
        log.skip(f"orientation north: the phone's orientation is unusable too (spread "
                 f"{math.degrees(ofit.spread_rad):.0f} deg about the gyroscope)")
    return north


def _fuse(grid: _Grid, gyro_h, yaw_rate, north: _North, north_stream, kalman, settings, log, heading: bool = True):
    """The Kalman filter: the gyroscope rate (corrected by the offset fit) as input, the north
    heading as measurement, R raised to its measured spread and scaled to its correlation time.
    Returns ``(fused heading, the filter settings used, the compass samples it accepted, the compass
    variance of one independent heading before the per-sample scaling, rad^2, the samples the
    consistency gate rejected or None)``; the fused heading is None with ``heading=False`` (the
    smoother replaces it: the filter is set up and described, not run)."""
    t, valid = grid.t, north.valid
    r_compass = kalman.compass_variance_rad2
    init_heading, init_var = 0.0, kalman.initial_variance_rad2
    off_gyro = None
    if north.fit is not None:
        yaw_rate, init_heading, init_var, r_compass, valid, off_gyro = _apply_offset_fit(
            grid, gyro_h, yaw_rate, north, r_compass, init_var, settings, log)
    kal_used = replace(kalman, compass_variance_rad2=r_compass * _variance_scale(grid.rate, north_stream, settings, log),
                       initial_variance_rad2=init_var)
    fused = fuse_heading(t, yaw_rate, north.heading, settings=kal_used, valid=valid, initial_heading_rad=init_heading) if heading else None
    if heading and valid.any() and math.isinf(init_var):
        i0 = int(np.argmax(valid))
        if i0 > 0:  # before the first accepted compass sample the filter only integrated the gyro
            fused[:i0] = fused[i0] - (gyro_h[i0] - gyro_h[:i0])
    log.note(
        f"Kalman filter: q = {kal_used.process_noise_rad2ps:.3g} rad^2/s, R = {kal_used.compass_variance_rad2:.3g} rad^2, "
        f"steady-state compass time constant {kal_used.time_constant_s(1.0 / grid.rate):.2f} s"
    )
    return fused, kal_used, valid, r_compass, off_gyro


def _smooth(grid: _Grid, gyro_h, bias, north: _North, r_compass, compass, ori_az, turn, settings, log):
    """The whole-recording RTS smoother (:func:`pdrkit.heading.rts.smoothed_heading`) in place of the
    causal filter's heading: ``(smoothed heading, the compass samples it used)``."""
    # the bias-free rates on the grid, interpolated a block of rows at a time where they are used
    gyro_grid = InterpolatedColumns(grid.t, grid.gyro.t_s, grid.gyro.values, subtract=bias)
    sm = smoothed_heading(
        grid.t, gyro_h, north.heading, north.valid, r_compass, settings=settings.smoother,
        field_deviation_rad=compass.field_deviation_rad if north.source == "magnetometer" else None,
        orientation_rad=None if ori_az is None or north.source == "orientation" else ori_az[0],
        orientation_usable=~turn, gyro_scale_error=north.fit.scale_error if north.fit is not None else 0.0,
        still=still_mask(grid.t, gyro_grid, settings.still_rate_radps, settings.still_min_duration_s),
        offset_rad=None if north.fit is None else north.fit.offset_rad,
    )
    for x in sm.notes:
        log.note(x)
    return sm.smoothed_rad, sm.compass_used


def _apply_offset_fit(grid: _Grid, gyro_h, yaw_rate, north: _North, r_compass, init_var, settings, log):
    """The offset fit corrects the yaw rate, gives the initial heading and the compass spread (the
    floor of R), and gates compass samples that disagree with the gyroscope-propagated heading.
    Returns ``(yaw rate, initial heading, initial variance, R, valid, the samples the gate rejected
    or None)``."""
    t, fit, valid = grid.t, north.fit, north.valid
    offset, spread = fit.offset_rad, fit.spread_rad
    init_heading, off_gyro = 0.0, None
    for rows in row_blocks(t.shape[0] - 1):  # yaw_rate[1:] += diff(offset) / diff(t), a block at a time
        a, b = rows.start, rows.stop
        yaw_rate[a + 1:b + 1] += (offset[a + 1:b + 1] - offset[a:b]) / (t[a + 1:b + 1] - t[a:b])
    log.note(
        f"gyroscope corrected while walking from the compass (offset spline, knots every "
        f"{settings.offset_knot_s:g} s): yaw bias {math.degrees(float(np.median(fit.bias_radps))):.3f} deg/s median, "
        f"{math.degrees(float(np.max(np.abs(fit.bias_radps)))):.3f} deg/s largest, scale error "
        f"{100 * fit.scale_error:+.2f} %; compass spread about the gyroscope-propagated heading "
        f"{math.degrees(spread):.1f} deg"
    )
    if math.isfinite(spread) and math.isinf(init_var):
        # Start from the robust fit rather than from the first accepted (noisy) compass sample.
        init_heading, init_var = float(gyro_h[0] + offset[0]), spread**2
        log.note(f"initial heading from the compass-gyroscope offset fit, standard deviation {math.degrees(spread):.1f} deg")
    if spread ** 2 > r_compass:
        r_compass = spread ** 2
        log.note(f"compass variance raised to its measured spread, ({math.degrees(spread):.1f} deg)^2")
    if math.isfinite(settings.consistency_gate_rad):
        off_gyro = np.empty(t.shape[0], dtype=bool)
        for rows in row_blocks(t.shape[0]):  # a block at a time (memory of long recordings; the same numbers)
            off_gyro[rows] = np.abs(wrap_pi(north.heading[rows] - gyro_h[rows] - offset[rows])) > settings.consistency_gate_rad
        log.note(
            f"compass rejected where it disagrees with the gyroscope-propagated heading by more than "
            f"{math.degrees(settings.consistency_gate_rad):.0f} deg: {100 * np.mean(off_gyro & valid):.1f} % more of the samples"
        )
        valid = valid & ~off_gyro
    return yaw_rate, init_heading, init_var, r_compass, valid, off_gyro


def _variance_scale(rate: float, north_stream, settings, log) -> float:
    """Factor on the per-sample R: the north stream's samples repeated on a faster grid, or its
    errors correlated over ``settings.compass_correlation_s``, are not independent per grid sample."""
    scale = max(rate / north_stream.rate_hz, 1.0)
    why = f"the {north_stream.name} ({north_stream.rate_hz:.1f} Hz) is interpolated onto the {rate:.1f} Hz grid"
    if rate * settings.compass_correlation_s > scale:
        scale = rate * settings.compass_correlation_s
        why = f"compass errors are correlated over {settings.compass_correlation_s:g} s ({scale:.0f} grid samples)"
    if scale > 1.0:
        log.note(f"compass variance per sample scaled by {scale:.2f}: {why}")
    return scale


def _fill_rejected(t, h, valid):
    if valid is None or valid.all() or not valid.any():
        return h.copy()
    return np.interp(t, t[valid], h[valid])
