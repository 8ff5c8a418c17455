"""The Earth's magnetic field from the World Magnetic Model (via ``pygeomag``): declination for true north.

``magnetic_field(lat_deg, lon_deg, date)`` returns a :class:`GeomagneticField` with the declination
(degrees east of true north: true heading = magnetic heading + declination), inclination (dip, degrees,
positive downward, so negative in the southern hemisphere) and intensities in uT.  The model is chosen
by the date's year (WMM2010 ... WMM2025, 2010.0-2030.0); dates outside are evaluated with the nearest
model, with a note.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

from .errors import PdrkitError

__all__ = ["GeomagneticField", "magnetic_field", "decimal_year"]

_FIRST_YEAR, _LAST_YEAR = 2010, 2029


@dataclass(frozen=True)
class GeomagneticField:
    """Main field of the World Magnetic Model at one place and date.

    Attributes
    ----------
    declination_deg : float
        Angle from true north to magnetic north, degrees, positive east.
    inclination_deg : float
        Dip below the horizontal, degrees, positive downward.
    total_intensity_uT, horizontal_intensity_uT : float
        Field magnitude and its horizontal part, uT.
    lat_deg, lon_deg, alt_m : float
        Where it was evaluated (WGS-84).
    decimal_year : float
        When.
    model : str
        Coefficient set used (e.g. ``"WMM-2020"``).
    note : str
        Empty, or why the value is less certain (date outside the model's span, polar caution zone).
    """

    declination_deg: float
    inclination_deg: float
    total_intensity_uT: float
    horizontal_intensity_uT: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    decimal_year: float
    model: str
    note: str = ""


def decimal_year(when) -> float:
    """Decimal year of a ``datetime``/``date`` (or a number, returned as is).

    Parameters
    ----------
    when : datetime.datetime, datetime.date, int or float
        A datetime counts the fraction of its year in seconds, in its own time zone; a date is
        taken at 00:00.

    Returns
    -------
    float
        E.g. 2024.5 for about the start of July 2024.

    Raises
    ------
    PdrkitError
        ``when`` is none of these types.
    """
    if isinstance(when, (int, float)):
        return float(when)
    if isinstance(when, _dt.datetime):
        start = _dt.datetime(when.year, 1, 1, tzinfo=when.tzinfo)
        end = _dt.datetime(when.year + 1, 1, 1, tzinfo=when.tzinfo)
        return when.year + (when - start).total_seconds() / (end - start).total_seconds()
    if isinstance(when, _dt.date):
        return decimal_year(_dt.datetime(when.year, when.month, when.day))
    raise PdrkitError(f"'date' must be a datetime, date or decimal year; got {type(when).__name__}")


def magnetic_field(lat_deg: float, lon_deg: float, date=None, *, alt_m: float = 0.0) -> GeomagneticField:
    """World Magnetic Model field at a position and date.

    Parameters
    ----------
    lat_deg, lon_deg : float
        WGS-84 latitude (-90..90) and longitude (-180..180, or 0..360), degrees.
    date : datetime, date, float or None
        When (decimal year allowed); None means today at 00:00 UTC (reruns on one day agree).
    alt_m : float
        Height above the ellipsoid, metres (-1000 .. 850 000).

    Returns
    -------
    GeomagneticField

    Examples
    --------
    >>> f = magnetic_field(-37.799, 144.940, 2023.35)   # Melbourne, May 2023
    >>> round(f.declination_deg, 1), round(f.inclination_deg, 1), round(f.total_intensity_uT, 1)
    (11.8, -68.8, 60.0)
    """
    lat, lon, alt = float(lat_deg), float(lon_deg), float(alt_m)
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise PdrkitError(f"'lat_deg' must be in [-90, 90]; got {lat_deg!r}")
    if not (math.isfinite(lon) and -180.0 <= lon <= 360.0):
        raise PdrkitError(f"'lon_deg' must be in [-180, 360]; got {lon_deg!r}")
    if lon > 180.0:
        lon -= 360.0
    if not (math.isfinite(alt) and -1000.0 <= alt <= 850e3):
        raise PdrkitError(f"'alt_m' must be in [-1000, 850000] m; got {alt_m!r}")
    if date is None:  # today at 00:00 UTC, so reruns on one day give identical outputs
        date = _dt.datetime.combine(_dt.datetime.now(_dt.timezone.utc).date(), _dt.time(), _dt.timezone.utc)
    year = decimal_year(date)
    from pygeomag import GeoMag

    note = ""
    model_year = min(max(int(math.floor(year)), _FIRST_YEAR), _LAST_YEAR)
    if model_year != int(math.floor(year)):
        note = f"date {year:.2f} is outside the World Magnetic Model's 2010-2030 span; extrapolated"
    gm = GeoMag(base_year=model_year)
    r = gm.calculate(glat=lat, glon=lon, alt=alt / 1000.0, time=year, allow_date_outside_lifespan=True)
    if r.in_blackout_zone or r.in_caution_zone:
        note = (note + "; " if note else "") + (
            f"horizontal field {r.h / 1000:.1f} uT is weak here: compass headings are unreliable"
        )
    return GeomagneticField(
        declination_deg=float(r.d),
        inclination_deg=float(r.i),
        total_intensity_uT=float(r.f) / 1000.0,
        horizontal_intensity_uT=float(r.h) / 1000.0,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
        decimal_year=year,
        model=str(gm.model),
        note=note,
    )
