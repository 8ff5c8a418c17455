"""Geodetic <-> local east/north/up conversion and GPS helpers.

Local frame: a tangent plane (ENU) at an origin ``(lat0, lon0, alt0)`` on the WGS-84 ellipsoid,
computed with pymap3d (``geodetic2enu``/``enu2geodetic``), the equivalent of MATLAB's
``latlon2local``/``local2latlon``.  Degrees for latitude/longitude (they come from and go to files),
metres for everything else.  GPS course is degrees clockwise from **true** north (as phones report it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .angles import circular_mean_std, wrap_pi_lower
from .errors import PdrkitError
from .recording import GpsFixes

__all__ = [
    "valid_coordinates",
    "geodetic2local",
    "local2geodetic",
    "gps_origin",
    "gps_local",
    "gps_distance_m",
    "GpsLeg",
    "gps_course_legs",
    "utm_to_geodetic",
]


def valid_coordinates(lat_deg, lon_deg) -> np.ndarray:
    """Where a position is one to use: finite, latitude within +-90 deg and longitude within
    +-180 deg, and not (0, 0) (a receiver's placeholder for no fix).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, same shape
        Latitude and longitude, degrees.

    Returns
    -------
    ndarray of bool, that shape
    """
    lat, lon = np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float)
    with np.errstate(invalid="ignore"):
        return (np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
                & ~((lat == 0) & (lon == 0)))


def _alt(alt_m, like: np.ndarray, alt0: float) -> np.ndarray:
    h = np.broadcast_to(np.asarray(alt_m if alt_m is not None else np.nan, dtype=float), like.shape)
    return np.where(np.isfinite(h), h, alt0)


def _origin(lat0, lon0, alt0) -> tuple[float, float, float]:
    lat0, lon0 = float(lat0), float(lon0)
    alt0 = 0.0 if alt0 is None or not np.isfinite(float(alt0)) else float(alt0)
    if not (np.isfinite(lat0) and -90.0 <= lat0 <= 90.0):
        raise PdrkitError(f"'lat0' must be a latitude in [-90, 90] degrees, got {lat0!r}")
    if not np.isfinite(lon0):
        raise PdrkitError(f"'lon0' must be a finite longitude in degrees, got {lon0!r}")
    return lat0, lon0, alt0


def geodetic2local(lat_deg, lon_deg, alt_m, lat0, lon0, alt0):
    """WGS-84 latitude/longitude/altitude to local east/north/up metres about an origin.

    Parameters
    ----------
    lat_deg, lon_deg : array_like, shape (n,)
        Geodetic latitude and longitude, degrees.
    alt_m : array_like, shape (n,), scalar or None
        Ellipsoidal height, metres.  Missing (None or nan) heights are taken as ``alt0``, so the
        point is put on the origin's height (phones often omit altitude).
    lat0, lon0 : float
        Origin, degrees.
    alt0 : float or None
        Origin height, metres (None or nan means 0).

    Returns
    -------
    east_m, north_m, up_m : ndarray, shape (n,)
    """
    import pymap3d

    lat0, lon0, alt0 = _origin(lat0, lon0, alt0)
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    if lat.shape != lon.shape:
        raise PdrkitError(f"'lat_deg' and 'lon_deg' must have the same shape; got {lat.shape} and {lon.shape}")
    with np.errstate(invalid="ignore"):
        if np.any(np.abs(lat) > 90.0) or np.any(np.abs(lon) > 360.0):
            raise PdrkitError("'lat_deg' must be in [-90, 90] and 'lon_deg' in [-360, 360] degrees (nan for none); "
                              f"got latitudes {np.nanmin(lat):g}..{np.nanmax(lat):g}, longitudes {np.nanmin(lon):g}..{np.nanmax(lon):g}")
    h = _alt(alt_m, lat, alt0)
    e, n, u = pymap3d.geodetic2enu(lat, lon, h, lat0, lon0, alt0, deg=True)
    return np.asarray(e, dtype=float), np.asarray(n, dtype=float), np.asarray(u, dtype=float)


def local2geodetic(east_m, north_m, up_m, lat0, lon0, alt0):
    """Local east/north/up metres about an origin to WGS-84 latitude/longitude (degrees) and height (m).

    ``up_m`` may be None (0: on the origin's tangent plane).  Inverse of :func:`geodetic2local`.

    Parameters
    ----------
    east_m, north_m : array_like, same shape (e.g. (n,))
        Local east and north coordinates, metres.
    up_m : array_like broadcastable to that shape, scalar or None
        Local up coordinate, metres; None means 0.
    lat0, lon0 : float
        Origin, degrees.
    alt0 : float or None
        Origin height, metres (None or nan means 0).

    Returns
    -------
    lat_deg, lon_deg, alt_m : ndarray, the shape of ``east_m``
        WGS-84 latitude and longitude, degrees, and ellipsoidal height, metres.

    Raises
    ------
    PdrkitError
        ``lat0`` outside [-90, 90] or not finite, ``lon0`` not finite, or ``east_m`` and ``north_m``
        of different shapes.
    """
    import pymap3d

    lat0, lon0, alt0 = _origin(lat0, lon0, alt0)
    e = np.asarray(east_m, dtype=float)
    n = np.asarray(north_m, dtype=float)
    if e.shape != n.shape:
        raise PdrkitError(f"'east_m' and 'north_m' must have the same shape; got {e.shape} and {n.shape}")
    u = np.zeros_like(e) if up_m is None else np.broadcast_to(np.asarray(up_m, dtype=float), e.shape)
    lat, lon, h = pymap3d.enu2geodetic(e, n, u, lat0, lon0, alt0, deg=True)
    return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), np.asarray(h, dtype=float)


def _check_gps(gps) -> GpsFixes:
    if not isinstance(gps, GpsFixes):
        raise PdrkitError(f"'gps' must be a GpsFixes, got {type(gps).__name__}")
    if len(gps) == 0:
        raise PdrkitError("'gps' has no fixes")
    return gps


def gps_origin(gps: GpsFixes) -> tuple[float, float, float]:
    """The first fix as a local origin ``(lat0_deg, lon0_deg, alt0_m)``; a missing altitude gives 0 m.

    Parameters
    ----------
    gps : GpsFixes

    Returns
    -------
    lat0_deg, lon0_deg, alt0_m : float
        The first fix's latitude and longitude, degrees, and height, metres (0 when not finite).

    Raises
    ------
    PdrkitError
        ``gps`` is not a :class:`~pdrkit.recording.GpsFixes` or has no fixes.
    """
    gps = _check_gps(gps)
    alt0 = float(gps.alt_m[0])
    return float(gps.lat_deg[0]), float(gps.lon_deg[0]), alt0 if np.isfinite(alt0) else 0.0


def gps_local(gps: GpsFixes, origin=None):
    """GPS fixes in local east/north metres.

    Parameters
    ----------
    gps : GpsFixes
    origin : (lat0_deg, lon0_deg, alt0_m) or None
        Local origin; default the first fix (:func:`gps_origin`).

    Returns
    -------
    t_s, east_m, north_m, accuracy_m : ndarray, shape (n,)
        Fix times (s), positions (m) and reported horizontal accuracy (m, nan when not reported).
    """
    gps = _check_gps(gps)
    lat0, lon0, alt0 = gps_origin(gps) if origin is None else origin
    e, n, _ = geodetic2local(gps.lat_deg, gps.lon_deg, gps.alt_m, lat0, lon0, alt0)
    return gps.t_s.copy(), e, n, gps.accuracy_m.copy()


def gps_distance_m(gps: GpsFixes, *, t0_s: float | None = None, t1_s: float | None = None) -> float:
    """Distance travelled according to the GPS, metres: the integral of speed over time.

    The reported speed is interpolated linearly between fixes and integrated exactly over
    ``[t0_s, t1_s]`` (default: from the first to the last fix; nothing is extrapolated beyond the
    fixes).  An interval between consecutive fixes where either speed is invalid (non-finite or
    negative: Android reports -1 or nothing without Doppler) contributes instead the straight-line
    horizontal distance between its two fixes, pro rata to the part of it inside the window.
    Doppler speed is preferred because it is far less noisy than differenced positions: fix-to-fix
    distances of a standing phone add up with the position noise, and positions are often rounded
    (1e-5 degree, about 1 m).

    Parameters
    ----------
    gps : GpsFixes
    t0_s, t1_s : float or None
        Integration window, s (same clock as ``gps.t_s``).

    Returns
    -------
    float
        Metres; 0 when fewer than two fixes bound any part of the window.
    """
    gps = _check_gps(gps)
    ok = np.isfinite(gps.t_s)
    order = np.flatnonzero(ok)[np.argsort(gps.t_s[ok], kind="stable")]
    t = gps.t_s[order]
    if t.size < 2:
        return 0.0
    a = -np.inf if t0_s is None else float(t0_s)
    b = np.inf if t1_s is None else float(t1_s)
    if not a <= b:
        raise PdrkitError(f"'t0_s' ({t0_s!r}) must not be after 't1_s' ({t1_s!r})")
    v = gps.speed_mps[order]
    v_ok = np.isfinite(v) & (v >= 0)
    ta, tb = t[:-1], t[1:]
    dt = tb - ta
    lo, hi = np.maximum(ta, a), np.minimum(tb, b)
    use = (dt > 0) & (hi > lo)
    if not np.any(use):
        return 0.0
    lo, hi, ta, dt = lo[use], hi[use], ta[use], dt[use]
    idx = np.flatnonzero(use)
    va = np.where(v_ok, v, 0.0)[idx]
    vb = np.where(v_ok, v, 0.0)[idx + 1]
    slope = (vb - va) / dt
    by_speed = (hi - lo) * (va + slope * (0.5 * (lo + hi) - ta))
    both = v_ok[idx] & v_ok[idx + 1]
    if np.all(both):
        return float(np.sum(by_speed))
    lat0, lon0, alt0 = gps_origin(gps)
    e, n, _ = geodetic2local(gps.lat_deg[order], gps.lon_deg[order], None, lat0, lon0, alt0)
    seg = np.hypot(np.diff(e), np.diff(n))[idx]
    by_fix = seg * (hi - lo) / dt
    return float(np.sum(np.where(both, by_speed, by_fix)))


@dataclass(frozen=True)
class GpsLeg:
    """A straight leg of a walk according to GPS course.

    ``t0_s``/``t1_s`` bound the leg (s); ``course_rad`` is the circular mean of the reported course
    over the leg, radians clockwise from true north; ``n`` fixes were used; ``spread_rad`` is the
    circular standard deviation of the course within the leg.
    """

    t0_s: float
    t1_s: float
    course_rad: float
    n: int
    spread_rad: float


def gps_course_legs(
    gps: GpsFixes,
    *,
    min_speed_mps: float = 0.7,
    max_deviation_rad: float = np.radians(25.0),
    min_leg_s: float = 6.0,
    trim_s: float = 1.0,
    max_gap_s: float = 3.0,
) -> list[GpsLeg]:
    """Split a GPS-tracked walk into straight legs by the reported course.

    Fixes are used when moving (speed >= ``min_speed_mps``) with a finite course.  A leg grows fix
    by fix while every course stays within ``max_deviation_rad`` of the leg's running circular mean
    and fixes are at most ``max_gap_s`` apart; legs shorter than ``min_leg_s`` are dropped, and
    ``trim_s`` is removed from both ends of each kept leg (the turn itself).

    Parameters
    ----------
    gps : GpsFixes
    min_speed_mps : float
        Speed below which course is meaningless, m/s.
    max_deviation_rad : float
        Largest course deviation within a leg, radians.
    min_leg_s : float
        Shortest leg kept (before trimming), s.
    trim_s : float
        Time removed at each end of a leg, s.
    max_gap_s : float
        Largest gap between fixes inside a leg, s.

    Returns
    -------
    list of GpsLeg
    """
    gps = _check_gps(gps)
    for name, val in (("min_speed_mps", min_speed_mps), ("max_deviation_rad", max_deviation_rad),
                      ("min_leg_s", min_leg_s), ("trim_s", trim_s), ("max_gap_s", max_gap_s)):
        if not (np.isfinite(val) and val >= 0):
            raise PdrkitError(f"'{name}' must be a finite number >= 0, got {val!r}")
    ok = np.isfinite(gps.course_deg) & np.isfinite(gps.speed_mps) & (gps.speed_mps >= min_speed_mps)
    t = gps.t_s[ok]
    c = np.radians(gps.course_deg[ok])
    legs: list[GpsLeg] = []
    # Greedy segmentation; the number of fixes is small (1 Hz), so a loop over fixes is fine here.
    start = 0
    sum_c = sum_s = 0.0
    for i in range(t.size + 1):
        if i < t.size:
            if i > start:
                mean = np.arctan2(sum_s, sum_c)
                dev = abs(float(wrap_pi_lower(c[i] - mean)))
                gap = t[i] - t[i - 1]
            else:
                dev, gap = 0.0, 0.0
            if i == start or (dev <= max_deviation_rad and gap <= max_gap_s):
                sum_c += np.cos(c[i])
                sum_s += np.sin(c[i])
                continue
        # close the leg [start, i)
        if i > start and t[i - 1] - t[start] >= min_leg_s:
            a, b = t[start] + trim_s, t[i - 1] - trim_s
            sel = (t >= a) & (t <= b)
            sel[:start] = False
            sel[i:] = False
            if np.count_nonzero(sel) >= 2:
                mean, std = circular_mean_std(c[sel])
                legs.append(GpsLeg(float(a), float(b), mean, int(np.count_nonzero(sel)), std))
        if i < t.size:
            start = i
            sum_c, sum_s = np.cos(c[i]), np.sin(c[i])
    return legs


def utm_to_geodetic(east_m, north_m, zone: str):
    """UTM grid coordinates to WGS-84 latitude/longitude, degrees.

    Krüger's series to third order in the third flattening (sub-millimetre within a zone).

    Parameters
    ----------
    east_m, north_m : array_like, shape (n,)
        UTM easting and northing, metres (false easting 500 km; false northing 10,000 km south).
    zone : str
        Zone number and hemisphere letter, e.g. ``"32N"`` (``N``/``S``, or a latitude band letter:
        ``N`` and later are north).

    Returns
    -------
    lat_deg, lon_deg : ndarray, shape (n,)
        WGS-84 latitude and longitude, degrees.
    """
    z = str(zone).strip().upper()
    num = "".join(ch for ch in z if ch.isdigit())
    letter = z[len(num):]
    if not num or not (1 <= int(num) <= 60) or len(letter) != 1 or not ("C" <= letter <= "X"):
        # no letter, no hemisphere: the northings of the two differ by 10,000 km
        raise PdrkitError(f"'zone' must be a zone number and a hemisphere or band letter, e.g. '32N' or '55S'; got {zone!r}")
    south = letter == "S" if letter in ("N", "S") else letter < "N"
    a, f, k0 = 6378137.0, 1 / 298.257223563, 0.9996
    n = f / (2 - f)
    A = a / (1 + n) * (1 + n**2 / 4 + n**4 / 64)
    beta = (n / 2 - 2 * n**2 / 3 + 37 * n**3 / 96, n**2 / 48 + n**3 / 15, 17 * n**3 / 480)
    delta = (2 * n - 2 * n**2 / 3 - 2 * n**3, 7 * n**2 / 3 - 8 * n**3 / 5, 56 * n**3 / 15)
    xi = (np.asarray(north_m, float) - (10_000_000.0 if south else 0.0)) / (k0 * A)
    eta = (np.asarray(east_m, float) - 500_000.0) / (k0 * A)
    xp, ep = xi.copy(), eta.copy()
    for j, b in enumerate(beta, start=1):
        xp -= b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        ep -= b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    chi = np.arcsin(np.sin(xp) / np.cosh(ep))
    lat = chi.copy()
    for j, d in enumerate(delta, start=1):
        lat += d * np.sin(2 * j * chi)
    lon0 = np.radians(int(num) * 6 - 183)
    lon = lon0 + np.arctan2(np.sinh(ep), np.cos(xp))
    return np.degrees(lat), np.degrees(lon)
