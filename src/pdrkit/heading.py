"""Heading of the phone: tilt-compensated compass, gyroscope integration and their Kalman fusion.

Heading is the direction of the device's y axis (up the screen) projected on the horizontal plane,
in radians clockwise from north (Android's azimuth convention).  ``estimate_heading(rec)`` puts every
sensor on one uniform time grid (by time, at the fastest of the gyroscope's and magnetometer's own
measured rates, over the span both cover) and computes

* the **magnetometer** heading: the field corrected with a :class:`~pdrkit.magnetometer.MagneticCalibration`
  (given, or fitted on the recording itself when its coverage allows), tilt-compensated with the
  gravity direction (the accelerometer low-passed at its own rate; flat without an accelerometer);
* the **gyroscope** heading: the rate about the vertical (gravity direction), bias removed (estimated
  while the phone is still), integrated by time;
* the **fused** heading: :func:`pdrkit.fusion.fuse_heading` with the gyroscope yaw rate as input and
  the compass as measurement, rejecting compass samples whose field magnitude or dip is off the
  expected value (magnetic disturbance) or taken while the phone turns fast (compass lag);
* the phone's own **orientation** azimuth, for comparison.

Headings are referred to true north when the declination is known (World Magnetic Model at the
recording's first GPS fix and date, ``location=``, or ``declination_deg=``), else to magnetic north;
without a magnetometer they are relative to the initial heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import PdrkitError, RecordingError
from .fusion import HeadingKalmanSettings, fuse_heading, load_noise, wrap_angle
from .magnetometer import MagneticCalibration, calibrate_magnetometer

__all__ = [
    "HeadingSettings",
    "HeadingEstimate",
    "estimate_heading",
    "compass_heading",
    "gravity_direction",
    "steady_segments",
    "circular_mean",
]

REFERENCES = ("true", "magnetic", "relative")
_WHICH = ("fused", "magnetometer", "gyroscope", "orientation")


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
    kalman : HeadingKalmanSettings
        Filter noise (q, R); replaced by a still recording's measurement when ``noise=`` is given.
    grid_rate_hz : float or None
        Rate of the common time grid, Hz; None: the fastest of the gyroscope's and magnetometer's rates.
    self_calibrate : bool
        Fit the magnetometer calibration on the recording itself when none is given.
    """

    gravity_cutoff_hz: float = 0.5
    still_rate_radps: float = 0.05
    still_min_duration_s: float = 1.0
    field_tolerance: float = 0.15
    dip_tolerance_rad: float = math.radians(10.0)
    max_compass_rate_radps: float = 0.5
    turn_window_s: float = 0.5
    kalman: HeadingKalmanSettings = field(default_factory=HeadingKalmanSettings)
    grid_rate_hz: float | None = None
    self_calibrate: bool = True

    def __post_init__(self) -> None:
        for name in ("gravity_cutoff_hz", "still_rate_radps", "still_min_duration_s", "field_tolerance", "dip_tolerance_rad", "max_compass_rate_radps", "turn_window_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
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
        Kalman-fused heading (or the only one available).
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

    def series(self, which: str = "fused") -> np.ndarray:
        """The unwrapped heading array named ``which`` (fused, magnetometer, gyroscope, orientation)."""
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
                cols[f"{which}_deg"] = _deg360(arr)
        return pd.DataFrame(cols)

    def summary(self) -> dict:
        """JSON-ready description for ``summary.json``."""
        out = {
            "heading_reference": self.reference,
            "declination_deg": None if self.declination_deg is None else round(self.declination_deg, 3),
            "samples": int(self.t_s.shape[0]),
            "rate_hz": round(float(1.0 / np.median(np.diff(self.t_s))), 3) if self.t_s.shape[0] > 1 else None,
            "available": [w for w in _WHICH if getattr(self, f"{w}_rad") is not None],
        }
        if self.compass_valid is not None:
            out["compass_rejected_fraction"] = round(float(1.0 - np.mean(self.compass_valid)), 4)
        if self.gyro_bias_radps is not None:
            out["gyro_bias_radps"] = [round(float(v), 6) for v in self.gyro_bias_radps]
        if self.mag_calibration is not None:
            out["mag_calibration"] = self.mag_calibration.to_dict()
        if self.kalman is not None:
            out["kalman"] = self.kalman.to_dict()
        out["skipped"] = list(self.skipped)
        out["notes"] = list(self.notes)
        return out


def _deg360(arr: np.ndarray) -> np.ndarray:
    d = np.mod(np.degrees(arr), 360.0)
    return np.where(d >= 360.0, 0.0, d)


# ----------------------------------------------------------------------------------------------
# Building blocks
# ----------------------------------------------------------------------------------------------


def compass_heading(mag_uT, up) -> np.ndarray:
    """Tilt-compensated compass heading of the device y axis, rad clockwise from magnetic north, in (-pi, pi].

    Parameters
    ----------
    mag_uT : array_like, shape (n, 3)
        Calibrated magnetic field, device frame.
    up : array_like, shape (n, 3) or (3,)
        Upward unit vector in the device frame (the accelerometer's gravity-including reading, normalised,
        points up).  ``[0, 0, 1]`` for a phone lying face up.

    Notes
    -----
    east = B x up and north = up x east span the horizontal plane; the heading is
    ``atan2(east . y, north . y)`` with y the device's y axis.  It is undefined when the y axis is
    vertical (phone upright) or the field is vertical.
    """
    m = np.asarray(mag_uT, dtype=float)
    u = np.broadcast_to(np.asarray(up, dtype=float), m.shape)
    east = np.cross(m, u)
    north = np.cross(u, east)
    return np.arctan2(east[..., 1], north[..., 1])


def gravity_direction(t_s, acc_mps2, t_out_s, *, cutoff_hz: float = 0.5) -> np.ndarray:
    """Upward unit vector in the device frame at ``t_out_s``: the accelerometer low-passed at its own rate.

    The samples are put on a uniform grid at their median rate (by time), filtered with a 2nd-order
    zero-phase Butterworth low-pass at ``cutoff_hz``, interpolated to ``t_out_s`` and normalised.

    Parameters
    ----------
    t_s : array_like (m,)
        Accelerometer times, s.
    acc_mps2 : array_like (m, 3)
        Specific force including gravity, m/s^2 (+9.81 on z face up).
    t_out_s : array_like (n,)
    cutoff_hz : float

    Returns
    -------
    ndarray (n, 3)
    """
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(acc_mps2, dtype=float)
    tout = np.asarray(t_out_s, dtype=float)
    if a.shape[0] < 2:
        g = np.broadcast_to(a.mean(axis=0), (tout.shape[0], 3))
    else:
        dt = np.diff(t)
        rate = 1.0 / float(np.median(dt[dt > 0]))
        n = int(math.floor((t[-1] - t[0]) * rate)) + 1
        tu = t[0] + np.arange(n) / rate
        au = np.column_stack([np.interp(tu, t, a[:, i]) for i in range(3)])
        if cutoff_hz < 0.5 * rate and n > 15:
            from scipy.signal import butter, sosfiltfilt

            sos = butter(2, cutoff_hz, btype="low", fs=rate, output="sos")
            au = sosfiltfilt(sos, au, axis=0, padlen=min(3 * 6, n - 1))
        g = np.column_stack([np.interp(tout, tu, au[:, i]) for i in range(3)])
    norm = np.linalg.norm(g, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return g / norm


def circular_mean(angles_rad) -> float:
    """Circular mean, rad in (-pi, pi] (nan for an empty input)."""
    a = np.asarray(angles_rad, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan")
    return float(math.atan2(float(np.mean(np.sin(a))), float(np.mean(np.cos(a)))))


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
    edges = np.diff(np.concatenate([[0], steady.view(np.int8), [0]]))
    out = []
    for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if t[e - 1] - t[s] >= min_duration_s:
            out.append((float(t[s]), float(t[e - 1]), circular_mean(h[s:e])))
    return out


def _still_mask(t_s: np.ndarray, gyro: np.ndarray, threshold: float, min_duration_s: float) -> np.ndarray:
    """Samples inside periods of at least ``min_duration_s`` where |gyro| < threshold."""
    below = np.linalg.norm(gyro, axis=1) < threshold
    edges = np.diff(np.concatenate([[0], below.view(np.int8), [0]]))
    mask = np.zeros_like(below)
    for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if t_s[e - 1] - t_s[s] >= min_duration_s:
            mask[s:e] = True
    return mask


def _moving_average(x: np.ndarray, window_samples: float) -> np.ndarray:
    w = int(round(window_samples))
    if w <= 1:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = w // 2
    lo = np.clip(np.arange(x.size) - half, 0, x.size)
    hi = np.clip(np.arange(x.size) - half + w, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def _interp_rows(t_out, t, v):
    return np.column_stack([np.interp(t_out, t, v[:, i]) for i in range(v.shape[1])])


# ----------------------------------------------------------------------------------------------
# The estimator
# ----------------------------------------------------------------------------------------------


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
        location = (lat, lon)

    gyro, mag, acc, ori = rec.gyroscope, rec.magnetometer, rec.accelerometer, rec.orientation
    if gyro is not None and len(gyro) < 2:
        gyro = None
    if mag is not None and len(mag) < 2:
        mag = None
    if gyro is None and mag is None:
        raise RecordingError(rec.source, "no gyroscope or magnetometer samples: heading cannot be estimated")
    notes: list[str] = []
    skipped: list[str] = []

    # --- common time grid
    streams = [s for s in (gyro, mag) if s is not None]
    t0 = max(float(s.t_s[0]) for s in streams)
    t1 = min(float(s.t_s[-1]) for s in streams)
    if t1 <= t0:
        longer = max(streams, key=lambda s: s.span_s)
        other = mag if longer is gyro else gyro
        skipped.append(f"{other.name}: its samples do not overlap the {longer.name}'s in time")
        if other is mag:
            mag = None
        else:
            gyro = None
        streams = [longer]
        t0, t1 = float(longer.t_s[0]), float(longer.t_s[-1])
    rate = settings.grid_rate_hz or max(s.rate_hz for s in streams)
    n = int(math.floor((t1 - t0) * rate + 1e-9)) + 1
    t = t0 + np.arange(n) / rate
    dt = 1.0 / rate

    # --- vertical
    if acc is not None and len(acc) >= 2:
        up_grid = gravity_direction(acc.t_s, acc.values, t, cutoff_hz=settings.gravity_cutoff_hz)
        up_gyro = gravity_direction(acc.t_s, acc.values, gyro.t_s, cutoff_hz=settings.gravity_cutoff_hz) if gyro is not None else None
    else:
        notes.append("no accelerometer: the phone is assumed to lie flat (face up), no tilt compensation")
        up_grid = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3))
        up_gyro = None if gyro is None else np.broadcast_to(np.array([0.0, 0.0, 1.0]), (len(gyro), 3))

    # --- declination and the expected field
    field_model, decl = _declination(rec, declination_deg, location, notes)
    if decl is not None and mag is not None:
        reference = "true"
    elif mag is not None:
        reference = "magnetic"
        skipped.append("true north: no GPS fix, --location or --declination, so headings are magnetic")
    else:
        reference = "relative"

    # --- filter noise
    kalman = settings.kalman
    noise_obj = None
    if noise is not None:
        noise_obj = load_noise(noise)
        kalman = noise_obj.kalman_settings(kalman)
        notes.append(
            f"filter noise from still recording {noise_obj.source or '(given)'}: "
            f"q = {kalman.process_noise_rad2ps:.3g} rad^2/s, R = {kalman.compass_variance_rad2:.3g} rad^2"
        )

    # --- gyroscope
    gyro_heading = None
    bias = None
    if gyro is not None:
        bias = _gyro_bias(gyro, settings, noise_obj, notes)
        rate_h = -np.einsum("ij,ij->i", gyro.values - bias, up_gyro)
        g_t = np.concatenate([[0.0], np.cumsum(0.5 * (rate_h[1:] + rate_h[:-1]) * np.diff(gyro.t_s))])
        gyro_heading = np.interp(t, gyro.t_s, g_t)
    else:
        skipped.append("gyroscope heading: no gyroscope stream")

    # --- magnetometer
    compass = valid = None
    cal = None
    if mag is not None:
        up_mag = None
        if acc is not None and len(acc) >= 2:
            up_mag = gravity_direction(acc.t_s, acc.values, mag.t_s, cutoff_hz=settings.gravity_cutoff_hz)
        cal = _calibration(mag.values, mag_calibration, settings, field_model, notes, up_mag)
        b_cal = _interp_rows(t, mag.t_s, cal.apply(mag.values))
        compass = compass_heading(b_cal, up_grid)
        if decl is not None:
            compass = compass + math.radians(decl)
        valid = _undisturbed(b_cal, up_grid, cal, field_model, settings, notes)
    else:
        skipped.append("magnetometer heading: no magnetometer stream")

    # --- fusion
    kal_used = None
    if gyro_heading is not None and compass is not None:
        yaw_rate = np.empty(n)
        yaw_rate[0] = 0.0
        yaw_rate[1:] = np.diff(gyro_heading) / np.diff(t)
        kal_used = kalman
        if mag.rate_hz < rate:
            kal_used = replace(kalman, compass_variance_rad2=kalman.compass_variance_rad2 * rate / mag.rate_hz)
            notes.append(
                f"compass variance scaled by {rate / mag.rate_hz:.2f}: the magnetometer ({mag.rate_hz:.1f} Hz) "
                f"is interpolated onto the {rate:.1f} Hz grid"
            )
        turning = np.abs(_moving_average(yaw_rate, settings.turn_window_s * rate)) > settings.max_compass_rate_radps
        if turning.any():
            notes.append(
                f"compass not used while turning faster than {math.degrees(settings.max_compass_rate_radps):.0f} deg/s: "
                f"{100 * turning.mean():.1f} % of samples"
            )
            valid = valid & ~turning
        if not valid.any():
            notes.append("every compass sample was rejected as disturbed: the fused heading is gyroscope only")
        fused = fuse_heading(t, yaw_rate, compass, settings=kal_used, valid=valid)
        if valid.any():
            i0 = int(np.argmax(valid))
            if i0 > 0:  # before the first accepted compass sample the filter only integrated the gyro
                fused[:i0] = fused[i0] - (gyro_heading[i0] - gyro_heading[:i0])
        notes.append(
            f"Kalman filter: q = {kal_used.process_noise_rad2ps:.3g} rad^2/s, R = {kal_used.compass_variance_rad2:.3g} rad^2, "
            f"steady-state compass time constant {kal_used.time_constant_s(dt):.2f} s"
        )
        gyro_out = gyro_heading + (fused[0] - gyro_heading[0])
    elif gyro_heading is not None:
        fused = gyro_heading.copy()
        gyro_out = gyro_heading
        notes.append("no magnetometer: the heading is the integrated gyroscope, relative to the start (0)")
    else:
        fused = _fill_rejected(t, np.unwrap(compass), valid)
        gyro_out = None
        notes.append("no gyroscope: the fused heading is the compass alone (disturbed samples interpolated)")
    mag_out = None if compass is None else np.unwrap(compass)

    # --- the phone's own orientation
    ori_out = _orientation(rec, ori, t, reference, decl, notes, skipped)

    return HeadingEstimate(
        t_s=t,
        fused_rad=fused,
        magnetometer_rad=mag_out,
        gyroscope_rad=gyro_out,
        orientation_rad=ori_out,
        reference=reference,
        declination_deg=decl,
        skipped=skipped,
        notes=notes,
        compass_valid=valid,
        gyro_bias_radps=bias,
        mag_calibration=cal,
        kalman=kal_used,
    )


def _declination(rec, declination_deg, location, notes):
    """(World Magnetic Model field or None, declination in degrees or None)."""
    from .geomag import magnetic_field

    where = None
    if location is not None:
        where = (location[0], location[1], 0.0, "the given location")
    elif rec.gps is not None and len(rec.gps):
        g = rec.gps
        alt = float(g.alt_m[0]) if np.isfinite(g.alt_m[0]) else 0.0
        where = (float(g.lat_deg[0]), float(g.lon_deg[0]), alt, "the first GPS fix")
    model = None
    if where is not None:
        when = rec.start_time
        model = magnetic_field(where[0], where[1], when, alt_m=min(max(where[2], -1000.0), 850e3))
        if when is None:
            notes.append("the recording has no date: the World Magnetic Model is evaluated for today")
        if model.note:
            notes.append(f"World Magnetic Model: {model.note}")
    if declination_deg is not None:
        notes.append(f"declination {declination_deg:.2f} deg as given")
        return model, declination_deg
    if model is not None:
        notes.append(
            f"declination {model.declination_deg:.2f} deg from {model.model} at {where[3]} "
            f"({model.lat_deg:.5f}, {model.lon_deg:.5f}), {model.decimal_year:.2f}"
        )
        return model, model.declination_deg
    return None, None


def _gyro_bias(gyro, settings, noise_obj, notes) -> np.ndarray:
    still = _still_mask(gyro.t_s, gyro.values, settings.still_rate_radps, settings.still_min_duration_s)
    if still.any():
        bias = gyro.values[still].mean(axis=0)
        notes.append(
            f"gyroscope bias {np.round(bias, 4).tolist()} rad/s from {still.sum() / gyro.rate_hz:.1f} s still"
        )
        return bias
    if noise_obj is not None and noise_obj.gyro_bias_radps is not None:
        notes.append("no still period: gyroscope bias taken from the still (noise) recording")
        return np.asarray(noise_obj.gyro_bias_radps, dtype=float)
    notes.append(
        f"no still period of {settings.still_min_duration_s:g} s: gyroscope bias not removed"
    )
    return np.zeros(3)


def _calibration(mag_values, given, settings, field_model, notes, up=None) -> MagneticCalibration:
    if given is not None:
        notes.append(f"magnetometer calibration given ({given.fit} fit)")
        return given
    if not settings.self_calibrate:
        notes.append("magnetometer not calibrated (self-calibration off)")
        return MagneticCalibration.identity(float(np.median(np.linalg.norm(mag_values, axis=1))))
    expected = None if field_model is None else field_model.total_intensity_uT
    try:
        cal = calibrate_magnetometer(mag_values, expected_field_uT=expected, up=up)
    except PdrkitError as e:
        notes.append(f"magnetometer not calibrated ({e})")
        return MagneticCalibration.identity(float(np.median(np.linalg.norm(mag_values, axis=1))))
    notes.append(f"magnetometer self-calibrated on this recording: {cal.fit} fit, b = {np.round(cal.b, 2).tolist()} uT")
    notes.extend(f"calibration: {x}" for x in cal.notes)
    return cal


def _undisturbed(b_cal, up, cal, field_model, settings, notes) -> np.ndarray:
    """Compass samples whose field magnitude and dip agree with the expected values."""
    mag = np.linalg.norm(b_cal, axis=1)
    incl = np.arcsin(np.clip(-np.einsum("ij,ij->i", b_cal, up) / np.where(mag > 0, mag, 1.0), -1.0, 1.0))
    med_mag = float(np.median(mag))
    med_incl = float(np.median(incl))
    exp_mag, src = (cal.field_strength_uT, f"{cal.fit} calibration") if cal.fit != "none" and np.isfinite(cal.field_strength_uT) else (med_mag, "the recording's median")
    if abs(med_mag / exp_mag - 1.0) > settings.field_tolerance:
        notes.append(
            f"expected field {exp_mag:.1f} uT (from {src}) is far from the recording's median {med_mag:.1f} uT; "
            "using the median"
        )
        exp_mag, src = med_mag, "the recording's median"
    if field_model is not None and abs(math.radians(field_model.inclination_deg) - med_incl) <= settings.dip_tolerance_rad:
        exp_incl, isrc = math.radians(field_model.inclination_deg), "the World Magnetic Model"
    else:
        exp_incl, isrc = med_incl, "the recording's median"
        if field_model is not None:
            notes.append(
                f"the recording's median dip {math.degrees(med_incl):.1f} deg differs from the World Magnetic "
                f"Model's {field_model.inclination_deg:.1f} deg; using the median"
            )
    valid = (np.abs(mag / exp_mag - 1.0) <= settings.field_tolerance) & (np.abs(incl - exp_incl) <= settings.dip_tolerance_rad)
    notes.append(
        f"compass rejected where the field is off {exp_mag:.1f} uT (from {src}) by more than "
        f"{100 * settings.field_tolerance:.0f} % or the dip off {math.degrees(exp_incl):.1f} deg (from {isrc}) by more than "
        f"{math.degrees(settings.dip_tolerance_rad):.0f} deg: {100 * (1 - valid.mean()):.1f} % of samples"
    )
    return valid


def _fill_rejected(t, h, valid):
    if valid is None or valid.all() or not valid.any():
        return h.copy()
    return np.interp(t, t[valid], h[valid])


def _orientation(rec, ori, t, reference, decl, notes, skipped):
    if ori is None or len(ori) < 2:
        skipped.append("orientation heading: no orientation stream")
        return None
    az = np.interp(t, ori.t_s, np.unwrap(ori.values[:, 0]))
    ori_ref = rec.metadata.get("orientation_reference", "magnetic")
    if reference == "true" and ori_ref == "magnetic":
        az = az + math.radians(decl)
    elif reference == "magnetic" and ori_ref == "true":
        notes.append("the phone's orientation is referred to true north; the other headings to magnetic north")
    elif reference == "relative":
        if ori_ref == "magnetic" and decl is not None:
            az = az + math.radians(decl)
            notes.append("the phone's orientation is absolute (true north); the other headings are relative")
        else:
            notes.append(f"the phone's orientation is absolute ({ori_ref} north); the other headings are relative")
    return az
