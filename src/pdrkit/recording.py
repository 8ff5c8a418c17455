"""The one data type every reader returns and every algorithm consumes.

Conventions (the whole package follows them):

* ``t_s`` is seconds since the recording's first sample of *any* sensor.
* Device axes are Android's: x to the right of the screen, y up the screen, z out of the screen.
* ``accelerometer`` is specific force **including** gravity, m/s^2 (+9.81 on z when the phone lies
  face up).  ``gyroscope`` is rad/s, right-handed about the device axes.  ``magnetometer`` is uT.
* ``orientation`` holds the phone's own attitude estimate as (azimuth, pitch, roll) in radians, with
  azimuth clockwise from north; ``Recording.metadata["orientation_reference"]`` says which north
  (``"magnetic"`` or ``"true"``).
"""

from __future__ import annotations

import dataclasses
import functools
import datetime as _dt
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import PdrkitError, RecordingError
from .sanity import MAX_ABS_VALUE, clean_gps, clean_stream, clean_times, shift_actions

__all__ = ["Stream", "GpsFixes", "Recording", "STREAM_UNITS", "build_recording"]

#: Canonical stream names and their units.
STREAM_UNITS: dict[str, str] = {
    "accelerometer": "m/s^2",
    "gyroscope": "rad/s",
    "magnetometer": "uT",
    "orientation": "rad",
    "gravity": "m/s^2",
    "linear_acceleration": "m/s^2",
    "pressure": "Pa",
    "step_counter": "steps",
}


@dataclass(frozen=True)
class Stream:
    """One sensor's samples.

    Parameters
    ----------
    name : str
        Canonical name (see :data:`STREAM_UNITS`).
    t_s : array_like, shape (n,)
        Sample times, s since the recording's first sample of any sensor; stored as a float
        ndarray.  Finite and non-decreasing (checked: :func:`build_recording`, which every reader
        uses, sorts, repairs and says what it did to times that are not).
    values : array_like, shape (n, k) or (n,)
        Samples in ``unit``, stored as a float ndarray of shape (n, k); a 1-D input becomes (n, 1).
        k = 3 for the vector sensors (device axes x, y, z) and for ``orientation`` (azimuth, pitch,
        roll); k = 1 for ``pressure`` and ``step_counter``.
    unit : str
        Unit of ``values``: for a name of :data:`STREAM_UNITS`, that unit (or empty, which means it);
        any other is refused, since nothing converts it (an accelerometer labelled ``"g"`` would be
        read as m/s^2).  Empty for a name not listed there.

    Raises
    ------
    PdrkitError
        (a ``ValueError``) ``t_s`` is not 1-D or not finite and non-decreasing, ``values`` does not
        have one row per time, or ``unit`` is not the stream's package unit.
    """

    name: str
    t_s: np.ndarray
    values: np.ndarray
    unit: str

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t_s, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if v.ndim == 1:
            v = v[:, None]
        if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.shape[0]:
            raise PdrkitError(
                f"stream {self.name!r}: 't_s' must be (n,) and 'values' (n, k); got {t.shape} and {v.shape}"
            )
        unit = STREAM_UNITS.get(self.name)
        if unit is not None and self.unit not in ("", unit):
            raise PdrkitError(f"stream {self.name!r}: 'unit' must be {unit!r} (the package's unit; convert the values "
                              f"first, e.g. g x 9.80665, deg/s x pi/180); got {self.unit!r}")
        if t.size and not (np.isfinite(t[0]) and np.isfinite(t[-1]) and np.all(t[1:] >= t[:-1])):
            raise PdrkitError(f"stream {self.name!r}: 't_s' must be finite and non-decreasing (pdrkit.build_recording "
                              "sorts and repairs raw times, and says what it did)")
        if unit is not None and not self.unit:
            object.__setattr__(self, "unit", unit)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "values", np.ascontiguousarray(v))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @functools.cached_property
    def rate_hz(self) -> float:
        """Median sampling rate in Hz (nan with fewer than two distinct times); computed once per
        stream (streams are immutable: ``shifted``/``sliced`` make new ones)."""
        if len(self) < 2:
            return float("nan")
        dt = np.diff(self.t_s)
        dt = dt[dt > 0]
        return float(1.0 / np.median(dt)) if dt.size else float("nan")

    @property
    def span_s(self) -> float:
        """Time from the first to the last sample, s (0 for an empty stream)."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    def shifted(self, offset_s: float) -> "Stream":
        """A copy with ``offset_s`` (s) subtracted from every time.

        Parameters
        ----------
        offset_s : float
            Time to subtract, s (e.g. a clock offset), finite.

        Returns
        -------
        Stream
            Same name, values and unit; ``t_s - offset_s``.

        Raises
        ------
        PdrkitError
            ``offset_s`` makes the times non-finite (nan or infinite).
        """
        return dataclasses.replace(self, t_s=self.t_s - offset_s)

    def sliced(self, t0_s: float, t1_s: float) -> "Stream":
        """A copy holding the samples with ``t0_s <= t_s <= t1_s`` (s, both ends included).

        Parameters
        ----------
        t0_s, t1_s : float
            Start and end of the kept span, s, on the stream's clock.

        Returns
        -------
        Stream
            Same name and unit, the samples in the span (possibly none); times are not shifted.
        """
        m = (self.t_s >= t0_s) & (self.t_s <= t1_s)
        return dataclasses.replace(self, t_s=self.t_s[m], values=self.values[m])


@dataclass(frozen=True)
class GpsFixes:
    """GNSS fixes, one row per fix.

    Every attribute is a float ndarray of shape (n,) (inputs are flattened and must all have n
    values); a value the file does not give is nan.  Readers (through :func:`build_recording`)
    sort the fixes by time and drop those without a finite latitude and longitude or at exactly
    (0, 0).

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Fix times, s since the recording's first sample of any *sensor stream* (the GPS is not used
        to find that origin, so a fix logged before the first sensor sample has a negative time).
    lat_deg, lon_deg : ndarray, shape (n,)
        Latitude and longitude, deg, WGS84 as the phone reports them (a longitude given as 0..360 is
        wrapped to -180..180 by :func:`build_recording`'s sanity pass, :func:`pdrkit.sanity.clean_gps`).
    alt_m : ndarray, shape (n,)
        Altitude, m, as the file gives it (ellipsoidal or above mean sea level, depending on the
        app and phone).
    speed_mps : ndarray, shape (n,)
        Ground speed, m/s.
    course_deg : ndarray, shape (n,)
        Course over ground, deg clockwise from true north.
    accuracy_m : ndarray, shape (n,)
        The reported horizontal accuracy, m (roughly 1 sigma, as the phone says).

    Raises
    ------
    ValueError
        A field does not have as many values as ``t_s``.
    """

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_mps: np.ndarray
    course_deg: np.ndarray
    accuracy_m: np.ndarray

    def __post_init__(self) -> None:
        n = np.asarray(self.t_s).shape[0]
        for f in dataclasses.fields(self):
            a = np.asarray(getattr(self, f.name), dtype=float).reshape(-1)
            if a.shape[0] != n:
                raise ValueError(f"GPS field {f.name!r} has {a.shape[0]} values, expected {n}")
            object.__setattr__(self, f.name, a)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @classmethod
    def from_columns(cls, t_s, lat_deg, lon_deg, **optional) -> "GpsFixes":
        """Fixes from columns; ``alt_m``, ``speed_mps``, ``course_deg``, ``accuracy_m`` are
        optional keywords (absent or None: all nan), in the units of the attributes.

        Parameters
        ----------
        t_s : array_like, shape (n,)
            Fix times, s.
        lat_deg, lon_deg : array_like, shape (n,)
            Latitude and longitude, degrees.
        **optional : array_like, shape (n,), or None
            ``alt_m`` (m), ``speed_mps`` (m/s), ``course_deg`` (degrees clockwise from true north),
            ``accuracy_m`` (m); any other keyword is ignored.

        Returns
        -------
        GpsFixes
            The columns as given: not sorted or cleaned (:func:`build_recording` does that).

        Raises
        ------
        ValueError
            A column does not have n values.
        """
        n = len(np.asarray(t_s))
        nan = np.full(n, np.nan)
        kw = {k: optional.get(k, nan) for k in ("alt_m", "speed_mps", "course_deg", "accuracy_m")}
        kw = {k: (nan if v is None else v) for k, v in kw.items()}
        return cls(t_s=t_s, lat_deg=lat_deg, lon_deg=lon_deg, **kw)

    def shifted(self, offset_s: float) -> "GpsFixes":
        """A copy with ``offset_s`` (s) subtracted from every fix time.

        Parameters
        ----------
        offset_s : float
            Time to subtract, s.

        Returns
        -------
        GpsFixes
            The same fixes with ``t_s - offset_s``.
        """
        return dataclasses.replace(self, t_s=self.t_s - offset_s)


@dataclass
class Recording:
    """A phone recording: named sensor streams on one clock, GPS, reference data and metadata.

    Parameters
    ----------
    streams : dict of str to Stream
        Keyed by canonical name (see :data:`STREAM_UNITS`: ``accelerometer``, ``gyroscope``,
        ``magnetometer``, ``orientation``...), all on one ``t_s`` base (s since the first sample of
        any stream).  A stream may be present but empty; :meth:`get`, ``in`` and the properties
        treat an empty stream as absent.
    gps : GpsFixes or None
        The phone's GNSS fixes, if any.
    source : str
        Path the recording was read from (the zip's path for a zip).
    format : str
        ``NAME`` of the reader that produced it (``matlab-mobile``, ``sensorlogger``,
        ``generic-csv``...).
    start_time : datetime or None
        Wall-clock time of ``t_s == 0`` when the file says it; ``metadata["time_zone"]`` says which
        clock (UTC, local...) when the reader knows.
    reference : dict
        Reference data found inside the file (e.g. ``"landmarks"``: a pandas DataFrame of GetSensorData
        POSI lines, ``"waypoints"``).  Never used by the estimators.
    metadata : dict
        Anything else worth keeping: ``clock_offset_s`` (the file-clock time of ``t_s == 0``, s; set
        by :func:`build_recording`), ``notes`` (list of str: what the reader could not read or
        ignored), ``sanity`` (tuple of :class:`pdrkit.sanity.SanityAction`: what the sanity layer
        found and did; rendered into the run's notes), ``time_zone``, ``orientation_reference``
        (``"magnetic"`` or ``"true"``), device...
    """

    streams: dict[str, Stream]
    gps: GpsFixes | None = None
    source: str = ""
    format: str = ""
    start_time: _dt.datetime | None = None
    reference: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    def __contains__(self, name: str) -> bool:
        return name in self.streams and len(self.streams[name]) > 0

    def __getitem__(self, name: str) -> Stream:
        return self.streams[name]

    def get(self, name: str) -> Stream | None:
        """The stream called ``name``, or None when it is absent or empty.

        Parameters
        ----------
        name : str
            Stream name, e.g. ``"accelerometer"`` (see :data:`STREAM_UNITS`).

        Returns
        -------
        Stream or None
        """
        s = self.streams.get(name)
        return s if s is not None and len(s) else None

    @property
    def accelerometer(self) -> Stream | None:
        """``get("accelerometer")``: specific force including gravity, m/s^2, (n, 3), or None."""
        return self.get("accelerometer")

    @property
    def gyroscope(self) -> Stream | None:
        """``get("gyroscope")``: rad/s, (n, 3), or None."""
        return self.get("gyroscope")

    @property
    def magnetometer(self) -> Stream | None:
        """``get("magnetometer")``: uT, (n, 3), or None."""
        return self.get("magnetometer")

    @property
    def orientation(self) -> Stream | None:
        """``get("orientation")``: (azimuth, pitch, roll), rad, (n, 3), or None."""
        return self.get("orientation")

    @property
    def duration_s(self) -> float:
        """Time of the last sample of any stream, s (GPS not counted; 0 when there are no samples)."""
        ends = [s.t_s[-1] for s in self.streams.values() if len(s)]
        return float(max(ends)) if ends else 0.0

    def summary(self) -> dict:
        """Plain-dict description: streams with samples, rate and span; GPS; duration."""
        out = {
            "source": self.source,
            "format": self.format,
            "duration_s": round(self.duration_s, 3),
            "start_time": self.start_time.isoformat() if self.start_time else None,
            "streams": [
                {
                    "name": s.name,
                    "samples": len(s),
                    "rate_hz": None if not np.isfinite(s.rate_hz) else round(s.rate_hz, 2),
                    "unit": s.unit,
                    "t0_s": round(float(s.t_s[0]), 3) if len(s) else None,
                    "t1_s": round(float(s.t_s[-1]), 3) if len(s) else None,
                }
                for s in self.streams.values()
            ],
        }
        if self.gps is not None and len(self.gps):
            out["gps"] = {
                "fixes": len(self.gps),
                "median_accuracy_m": None
                if np.all(np.isnan(self.gps.accuracy_m))
                else round(float(np.nanmedian(self.gps.accuracy_m)), 2),
            }
        if self.reference:
            out["reference"] = {k: _describe(v) for k, v in self.reference.items()}
        notes = [str(n) for n in self.metadata.get("notes") or []]
        notes += [a.render() for a in self.metadata.get("sanity", ())]
        if notes:
            out["notes"] = notes
        return out


def _describe(value) -> str:
    n = getattr(value, "__len__", None)
    return f"{len(value)} rows" if n is not None else type(value).__name__



def _shifted_times(cleaned: dict, t0: float) -> dict:
    """``{name: (cleaned stream, its times - t0)}``, streams with equal times sharing one array
    (a generic CSV's streams often share every row: ten hours at 100 Hz hold 29 MB per copy)."""
    out, done = {}, []
    for name, c in cleaned.items():
        shared = next((t for raw, t in done if raw.shape == c.t.shape and np.array_equal(raw, c.t)), None)
        if shared is None:
            shared = c.t - t0
            done.append((c.t, shared))
        out[name] = (c, shared)
    return out


def build_recording(
    raw_streams: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    gps: Mapping[str, np.ndarray] | None = None,
    source: str = "",
    format: str = "",
    clock_origin: _dt.datetime | None = None,
    reference: dict | None = None,
    metadata: dict | None = None,
    extra_times: list[np.ndarray] | None = None,
) -> Recording:
    """Assemble a :class:`Recording` from streams on any common absolute clock (seconds).

    Readers use this so every format gets the same time base: ``t_s = 0`` at the earliest sample of
    any stream or of ``extra_times`` (GPS excluded, since phones often timestamp fixes with the
    satellite clock).  Each stream first passes :func:`pdrkit.sanity.clean_stream` (non-finite times
    and values outside the sensor's physical range dropped, duplicate rows dropped, time outliers
    and parts beyond long gaps dropped, clock jumps re-stitched, frozen-clock runs spread), so each
    stream's ``t_s`` is strictly increasing; the fixes pass :func:`pdrkit.sanity.clean_gps`, are
    sorted by time, and those without a finite latitude and longitude or at exactly (0, 0) are
    dropped.  What was changed is recorded in ``metadata["sanity"]`` (a tuple of
    :class:`~pdrkit.sanity.SanityAction`, times in ``t_s``).  ``metadata["clock_offset_s"]`` is set
    (unless given) to the
    file-clock time of ``t_s = 0``.

    Parameters
    ----------
    raw_streams : mapping of name to (t, values)
        ``t`` in seconds on the file's clock, shape (n,); ``values`` shape (n, k) in package units.
    gps : mapping or None
        Keys ``t`` (same clock), ``lat_deg``, ``lon_deg`` and optionally ``alt_m``, ``speed_mps``,
        ``course_deg``, ``accuracy_m``.
    source, format : str
        Stored as :attr:`Recording.source` and :attr:`Recording.format`.
    clock_origin : datetime or None
        Wall-clock time of file-clock zero (``t = 0``), used to set ``start_time``.
    reference, metadata : dict or None
        Stored (copied) as :attr:`Recording.reference` and :attr:`Recording.metadata`.
    extra_times : list of ndarray
        Other times on the same clock to include when finding the origin.

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        No stream (nor ``extra_times``) holds a sample.

    Notes
    -----
    A stream with no sample left (none in the file, or none after cleaning) is left out of the
    Recording, and ``metadata["notes"]`` says so: readers need not check for empty streams.
    """
    cleaned = {name: clean_stream(name, t, v) for name, (t, v) in raw_streams.items()}
    # every stream's actions, those of a stream emptied by them too (its values all out of range: the
    # note must say why there is no stream, not only that there is none)
    actions = [a for c in cleaned.values() for a in c.actions]
    empty = {name: len(raw_streams[name][0]) for name, c in cleaned.items() if not len(c.t)}
    for name in empty:  # a header without rows, columns left empty, or every row dropped above
        del cleaned[name]
    firsts = [float(c.t[0]) for c in cleaned.values()]
    firsts += [float(np.min(x)) for x in map(clean_times, extra_times or []) if len(x)]
    if not firsts:
        raise RecordingError(source, "no sensor samples found")
    t0 = float(min(firsts))
    streams = {name: Stream(name, t, c.v, STREAM_UNITS.get(name, "")) for name, (c, t) in _shifted_times(cleaned, t0).items()}
    fixes = None
    if gps is not None and len(gps.get("t", [])):
        span = None
        if cleaned:  # the sensors' own first and last times (not other times the reader gave)
            span = (min(float(c.t[0]) for c in cleaned.values()), max(float(c.t[-1]) for c in cleaned.values()))
        g, gps_actions = clean_gps(gps, span=span)
        actions.extend(gps_actions)
        if len(g["t"]):
            fixes = GpsFixes.from_columns(g.pop("t") - t0, g.pop("lat_deg"), g.pop("lon_deg"), **g)
    start = None
    if clock_origin is not None:
        try:
            start = clock_origin + _dt.timedelta(seconds=t0)
        except (OverflowError, ValueError):  # a clock beyond year 1..9999: no wall-clock start
            start = None
    meta = dict(metadata or {})
    if empty:
        said = [f"{name}: no samples; the stream is left out" if not n else
                f"{name}: all {n} samples dropped by the sanity checks (noted); the stream is left out"
                for name, n in empty.items()]
        if isinstance(meta.get("notes"), list):
            meta["notes"].extend(said)  # the reader's own list: notes it adds after this call stay in it
        else:
            meta["notes"] = list(meta.get("notes") or []) + said
    meta.setdefault("clock_offset_s", t0)
    meta["sanity"] = tuple(meta.get("sanity", ())) + shift_actions(actions, t0)
    return Recording(
        streams=streams,
        gps=fixes,
        source=str(source),
        format=format,
        start_time=start,
        reference=dict(reference or {}),
        metadata=meta,
    )
