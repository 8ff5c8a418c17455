"""The compass: tilt-compensated heading from the magnetic field and the gravity direction, the
magnetometer's calibration for it, and the checks that find a magnetically disturbed or
ill-conditioned compass sample (field magnitude, dip, an upright phone).
"""

from __future__ import annotations

import math

import numpy as np

from .._dsp import butter_sos, sosfiltfilt
from ..bounds import grid_length
from ..arrays import interp_columns, row_blocks
from ..errors import PdrkitError
from ..magnetometer import MIN_SAMPLES, MagneticCalibration, calibrate_magnetometer, calibrate_with_gyroscope

__all__ = ["compass_heading", "gravity_direction", "gravity_directions", "self_calibration",
           "undisturbed", "upright"]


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
    if m.shape[-1:] != (3,):
        east = np.cross(m, u)  # np.cross's own error for a wrong shape
        north = np.cross(u, east)
        return np.arctan2(east[..., 1], north[..., 1])
    if m.ndim != 2:
        return _compass_rows(m, u)
    out = np.empty(m.shape[0])
    for rows in row_blocks(m.shape[0]):  # a block of rows at a time: its temporaries, not the whole array's
        out[rows] = _compass_rows(m[rows], u[rows])
    return out


def _compass_rows(m, u):
    # Only the y components are needed: east = m x u, north_y = u_z east_x - u_x east_z
    # (np.cross's products and differences, component by component: the same numbers).
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    east_x = my * uz - mz * uy
    east_y = mz * ux - mx * uz
    east_z = mx * uy - my * ux
    north_y = uz * east_x - ux * east_z
    return np.arctan2(east_y, north_y)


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
    return gravity_directions(t_s, acc_mps2, [t_out_s], cutoff_hz)[0]


def gravity_directions(t_s, acc_mps2, t_outs, cutoff_hz: float) -> list:
    """:func:`gravity_direction` at several sets of times; the low-pass runs once.

    Axis by axis (resampled, filtered, interpolated to every set of times), so that only one axis
    of the resampled and filtered signal is in memory at a time; the filter is run in the chunks of
    the three axes together (``chunk_rows=3``), which gives the same bits as filtering them at once.

    Parameters
    ----------
    t_s : array_like, shape (m,)
        Accelerometer times, s, non-decreasing.
    acc_mps2 : array_like, shape (m, 3)
        Specific force including gravity, m/s^2, device axes.  With fewer than two samples the
        direction is their mean.
    t_outs : sequence of array_like, shape (n_k,) each
        The sets of output times, s.  Sets equal to an earlier one get that set's array (the same
        object), not a copy.
    cutoff_hz : float
        Low-pass cutoff, Hz; no filter when it is not below half the sampling rate, or the grid has
        15 points or fewer.

    Returns
    -------
    list of ndarray, shape (n_k, 3)
        Upward unit vectors, device axes, one array per set of ``t_outs`` in order.

    Raises
    ------
    PdrkitError
        The uniform grid would be far longer than the samples (times with huge gaps;
        :func:`pdrkit.bounds.grid_length`).
    """
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(acc_mps2, dtype=float)
    touts = [np.asarray(x, dtype=float) for x in t_outs]
    # Streams often share their times: the same times give the same result (not recomputed).
    same = [next((j for j in range(k) if touts[j] is touts[k] or (touts[j].shape == touts[k].shape and np.array_equal(touts[j], touts[k]))), None)
            for k in range(len(touts))]
    if a.shape[0] < 2:
        gs = {k: np.array(np.broadcast_to(a.mean(axis=0), (tout.shape[0], 3))) for k, tout in enumerate(touts) if same[k] is None}
    else:
        dt = np.diff(t)
        rate = 1.0 / float(np.median(dt[dt > 0], overwrite_input=True))  # (the same median, no copy)
        del dt
        grid_length(t[-1] - t[0], rate, len(t))  # bounded by the samples, not the span
        n = int(math.floor((t[-1] - t[0]) * rate)) + 1
        tu = t[0] + np.arange(n) / rate
        gs = {k: np.empty((tout.shape[0], a.shape[1])) for k, tout in enumerate(touts) if same[k] is None}
        sos = butter_sos(2, cutoff_hz, rate, btype="lowpass") if cutoff_hz < 0.5 * rate and n > 15 else None
        for i in range(a.shape[1]):
            # resampled by blocks (interp_columns: np.interp's values without its series-long copies)
            if sos is None:
                au = interp_columns(tu, t, a[:, i:i + 1]).ravel()
            else:  # the resampled axis handed to the filter, not kept here: it frees it once extended
                au = sosfiltfilt(sos, interp_columns(tu, t, a[:, i:i + 1]).ravel(), padlen=min(3 * 6, n - 1), chunk_rows=a.shape[1])
            for k, g in gs.items():
                for rows in row_blocks(g.shape[0]):  # np.interp's slopes and result a block at a time
                    g[rows, i] = np.interp(touts[k][rows], tu, au)
            del au
    out = []
    for k in range(len(touts)):
        if same[k] is not None:
            out.append(out[same[k]])
            continue
        g = gs.pop(k)
        for rows in row_blocks(g.shape[0]):  # normalised in place, a block of rows at a time
            blk = g[rows]
            norm = np.linalg.norm(blk, axis=1, keepdims=True)
            norm[norm == 0] = 1.0
            blk /= norm
        out.append(g)
    return out


def _expected_field(field_model):
    """(total, upward component) of the model's field, uT, or (None, None)."""
    if field_model is None:
        return None, None
    total = field_model.total_intensity_uT
    return total, -total * math.sin(math.radians(field_model.inclination_deg))


def gyro_aided_calibration(mag, up, grid_t, gyro_heading_rad, field_model, log) -> MagneticCalibration | None:
    """The hard-iron offset fitted with the gyroscope's heading
    (:func:`pdrkit.magnetometer.calibrate_with_gyroscope`) where the field alone could not be
    calibrated, or None (with the reason in ``log``) when that fails too.

    Parameters
    ----------
    mag : Stream
        The magnetometer, raw field (uT) at its own times.
    up : ndarray (n, 3) or None
        Upward unit vectors at the magnetometer's samples (None without an accelerometer: the
        phone is taken to lie flat, as the gyroscope's heading does then).
    grid_t, gyro_heading_rad : ndarray (m,)
        The heading grid, s, and the integrated gyroscope heading on it, rad.
    field_model : MagneticField or None
    log : HeadingLog

    Returns
    -------
    MagneticCalibration or None
    """
    inside = (mag.t_s >= grid_t[0]) & (mag.t_s <= grid_t[-1])
    stride = max(1, -(-int(inside.sum()) // _CAL_MAX_SAMPLES))
    idx = np.flatnonzero(inside)[::stride]
    if idx.size < MIN_SAMPLES:
        return None
    total, up_uT = _expected_field(field_model)
    up = np.broadcast_to([0.0, 0.0, 1.0], mag.values.shape) if up is None else up  # no accelerometer: flat, as the gyroscope's
    cal = calibrate_with_gyroscope(mag.values[idx], up[idx], np.interp(mag.t_s[idx], grid_t, gyro_heading_rad),
                                   t_s=mag.t_s[idx], expected_field_uT=total, expected_up_uT=up_uT)
    for x in cal.notes:
        log.note(f"calibration: {x}")
    return None if cal.fit == "none" else cal


#: Self-calibration uses at most this many magnetometer samples (evenly spaced).
_CAL_MAX_SAMPLES = 50_000


def self_calibration(mag_values, given, settings, field_model, log, up=None) -> MagneticCalibration:
    """The magnetometer calibration a heading uses: ``given``, else one fitted on the recording itself.

    Parameters
    ----------
    mag_values : ndarray (n, 3)
        Raw field, uT, device frame.
    given : MagneticCalibration or None
        A calibration from elsewhere (used as is).
    settings : HeadingSettings
        ``self_calibrate`` switches the fit on this recording on or off.
    field_model : MagneticField or None
        World Magnetic Model at the recording (its total intensity is the expected field).
    log : HeadingLog
        Receives what was decided.
    up : ndarray (n, 3), optional
        Upward unit vectors at the samples (a level phone's ring of samples is fitted as a plane).

    Returns
    -------
    MagneticCalibration
        The identity (scaled to the median field) when there is nothing to fit or the fit fails.
    """
    if given is not None:
        log.note(f"magnetometer calibration given ({given.fit} fit)")
        return given
    if not settings.self_calibrate:
        log.note("magnetometer not calibrated (self-calibration off)")
        return MagneticCalibration.identity(float(np.median(np.linalg.norm(mag_values, axis=1))))
    expected, expected_up = _expected_field(field_model)
    # Long recordings: fit on at most _CAL_MAX_SAMPLES evenly spaced samples (every k-th).  The fit is
    # a least-squares one over the whole recording's coverage; thinning keeps the coverage and changes
    # the fitted offset by far less than its own uncertainty (0.003 uT on a simulated hour, tested).
    stride = -(-mag_values.shape[0] // _CAL_MAX_SAMPLES)
    if stride > 1:
        mag_values = mag_values[::stride]
        up = None if up is None else up[::stride]
        log.note(f"magnetometer calibration fitted on {mag_values.shape[0]} evenly spaced samples (1 in {stride})")
    try:
        cal = calibrate_magnetometer(mag_values, expected_field_uT=expected, up=up, expected_up_uT=expected_up)
    except PdrkitError as e:
        log.note(f"magnetometer not calibrated ({e})")
        return MagneticCalibration.identity(float(np.median(np.linalg.norm(mag_values, axis=1))))
    log.note(f"magnetometer self-calibrated on this recording: {cal.fit} fit, b = {np.round(cal.b, 2).tolist()} uT")
    for x in cal.notes:
        log.note(f"calibration: {x}")
    return cal


def undisturbed(b_cal, up, cal, field_model, settings, log) -> np.ndarray:
    """Compass samples whose field magnitude and dip agree with the expected values.

    Parameters
    ----------
    b_cal : ndarray (n, 3)
        Calibrated field, uT, device frame.
    up : ndarray (n, 3)
        Upward unit vectors, device frame.
    cal : MagneticCalibration
        Its field strength is the expected magnitude (the recording's median when that is far off).
    field_model : MagneticField or None
        The World Magnetic Model's dip is the expected one when the recording's median agrees.
    settings : HeadingSettings
        ``field_tolerance`` (fraction) and ``dip_tolerance_rad``.
    log : HeadingLog

    Returns
    -------
    ndarray of bool (n,)
    """
    # Magnitude and dip a block of rows at a time, each series whole only for its median (taken in
    # place, the same value), then again per block for the checks: one series-long array at a time.
    med_mag = float(np.median(_field_magnitude_dip(b_cal, up, 0), overwrite_input=True))
    med_incl = float(np.median(_field_magnitude_dip(b_cal, up, 1), overwrite_input=True))
    exp_mag, src = (cal.field_strength_uT, f"{cal.fit} calibration") if cal.fit != "none" and np.isfinite(cal.field_strength_uT) else (med_mag, "the recording's median")
    if abs(med_mag / exp_mag - 1.0) > settings.field_tolerance:
        log.note(
            f"expected field {exp_mag:.1f} uT (from {src}) is far from the recording's median {med_mag:.1f} uT; "
            "using the median"
        )
        exp_mag, src = med_mag, "the recording's median"
    if field_model is not None and abs(math.radians(field_model.inclination_deg) - med_incl) <= settings.dip_tolerance_rad:
        exp_incl, isrc = math.radians(field_model.inclination_deg), "the World Magnetic Model"
    else:
        exp_incl, isrc = med_incl, "the recording's median"
        if field_model is not None:
            log.note(
                f"the recording's median dip {math.degrees(med_incl):.1f} deg differs from the World Magnetic "
                f"Model's {field_model.inclination_deg:.1f} deg; using the median"
            )
    valid = np.empty(b_cal.shape[0], dtype=bool)
    for rows in row_blocks(b_cal.shape[0]):
        mag, incl = _magnitude_dip_rows(b_cal[rows], up[rows])
        valid[rows] = (np.abs(mag / exp_mag - 1.0) <= settings.field_tolerance) & (np.abs(incl - exp_incl) <= settings.dip_tolerance_rad)
    log.note(
        f"compass rejected where the field is off {exp_mag:.1f} uT (from {src}) by more than "
        f"{100 * settings.field_tolerance:.0f} % or the dip off {math.degrees(exp_incl):.1f} deg (from {isrc}) by more than "
        f"{math.degrees(settings.dip_tolerance_rad):.0f} deg: {100 * (1 - valid.mean()):.1f} % of samples"
    )
    return valid


def _dip_rows(b, up, mag):
    """Dip (rad, down positive) of rows of ``b`` with their up vectors and magnitudes ``mag`` (uT)."""
    return np.arcsin(np.clip(-np.einsum("ij,ij->i", b, up) / np.where(mag > 0, mag, 1.0), -1.0, 1.0))


def _magnitude_dip_rows(b, up):
    """Field magnitude (uT) and dip (rad, down positive) of rows of ``b`` with their up vectors."""
    mag = np.linalg.norm(b, axis=1)
    return mag, _dip_rows(b, up, mag)


def _field_magnitude_dip(b, up, which: int) -> np.ndarray:
    """The magnitude (``which`` 0) or the dip (1) of every row, computed a block of rows at a time
    (the magnitude alone needs no dip)."""
    out = np.empty(b.shape[0])
    for rows in row_blocks(b.shape[0]):
        mag = np.linalg.norm(b[rows], axis=1)
        out[rows] = mag if which == 0 else _dip_rows(b[rows], up[rows], mag)
    return out


def upright(up, max_upright_rad: float) -> np.ndarray:
    """Samples where the device y axis is more than ``max_upright_rad`` above or below the horizontal
    (phone upright: the heading of its horizontal projection is ill-conditioned).

    Parameters
    ----------
    up : ndarray (n, 3)
        Upward unit vectors, device frame.
    max_upright_rad : float

    Returns
    -------
    ndarray of bool (n,)
    """
    return np.abs(up[:, 1]) > math.sin(max_upright_rad)
