"""Where north comes from: the declination (World Magnetic Model, or as given) and the phone's own
orientation azimuth, referred to the same north as the other headings.
"""

from __future__ import annotations

import math

import numpy as np

from ..angles import unwrap
from ..geomag import magnetic_field

__all__ = ["declination", "orientation_azimuth", "orientation_heading"]


def declination(rec, declination_deg, location, log):
    """The World Magnetic Model's field at the recording and the declination to use.

    Parameters
    ----------
    rec : Recording
        Its first GPS fix and start time place the model (when ``location`` is not given).
    declination_deg : float or None
        Given declination, degrees east: used as is.
    location : (lat_deg, lon_deg) or None
        Where the recording was made.
    log : HeadingLog

    Returns
    -------
    (MagneticField or None, float or None)
        The model (None without a place) and the declination in degrees (None when unknown).
    """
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
            log.note("the recording has no date: the World Magnetic Model is evaluated for today")
        if model.note:
            log.note(f"World Magnetic Model: {model.note}")
    if declination_deg is not None:
        log.note(f"declination {declination_deg:.2f} deg as given")
        return model, declination_deg
    if model is not None:
        log.note(
            f"declination {model.declination_deg:.2f} deg from {model.model} at {where[3]} "
            f"({model.lat_deg:.5f}, {model.lon_deg:.5f}), {model.decimal_year:.2f}"
        )
        return model, model.declination_deg
    return None, None


def orientation_azimuth(rec, ori, t, decl):
    """The phone's orientation azimuth on the grid ``t``, unwrapped, referred to true north when the
    declination is known: (rad, "true" or "magnetic").

    Parameters
    ----------
    rec : Recording
        Its ``metadata["orientation_reference"]`` (default ``"magnetic"``) says which north the
        azimuth is referred to.
    ori : Stream
        The ``orientation`` stream; column 0 is the azimuth, rad clockwise from north.
    t : ndarray, shape (m,)
        Grid times, s.
    decl : float or None
        Declination, degrees east (:func:`declination`); added to a magnetic azimuth when given.

    Returns
    -------
    azimuth_rad : ndarray, shape (m,)
        Unwrapped azimuth on ``t`` (linear interpolation), rad; times outside the stream hold its
        end values.
    reference : str
        ``"true"`` when the declination was added (or the phone already refers to true north), else
        the stream's own reference.
    """
    az = np.interp(t, ori.t_s, unwrap(ori.values[:, 0]))
    ori_ref = rec.metadata.get("orientation_reference", "magnetic")
    if ori_ref == "magnetic" and decl is not None:
        return az + math.radians(decl), "true"
    return az, ori_ref


def orientation_heading(ori_az, reference, log):
    """The orientation heading of the estimate (:func:`orientation_azimuth`'s result, or None), with a
    note where its north is not the other headings'.  (A "true" estimate always has the
    declination, so the azimuth is then referred to true north; a "magnetic" one never has it.)

    Parameters
    ----------
    ori_az : (ndarray, str) or None
        :func:`orientation_azimuth`'s ``(azimuth_rad, reference)``; None without an orientation
        stream (then a skip is logged).
    reference : {"true", "magnetic", "relative"}
        The estimate's heading reference.
    log : HeadingLog
        Receives the note or the skip.

    Returns
    -------
    ndarray, shape (m,), or None
        The azimuth, rad, as given.
    """
    if ori_az is None:
        log.skip("orientation heading: no orientation stream")
        return None
    az, oref = ori_az
    if reference == "magnetic" and oref == "true":
        log.note("the phone's orientation is referred to true north; the other headings to magnetic north")
    elif reference == "relative":
        log.note(f"the phone's orientation is absolute ({oref} north); the other headings are relative")
    return az
