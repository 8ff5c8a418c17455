"""The streaming pipeline of one live session: steps, step lengths, a causal heading, the track.

Steps, in three tiers:

* *windowed*: the offline detector (:func:`pdrkit.steps.detect_steps`) is rerun on the last
  ``window_s`` seconds of gravity-inclusive acceleration after each batch.  A step it finds becomes
  *final* once it is ``window_s / 2`` old (the detector has then seen it with half a window of
  context on each side; the next final step must be ``min_step_gap_s`` later); the newer steps of
  the latest run, up to ``latency_s`` before the newest sample, are *provisional*.
* *early*: the first steps of a bout wait, in the offline rules, until the bout is
  ``StepSettings.min_sequence`` (5) steps long.  So the detector also runs on the last
  ``early_window_s`` with ``min_sequence = early_min_sequence`` (1; once the session has steps,
  at step frequencies within ``early_f0_factor`` of the session's): its peaks after the newest
  windowed step and up to ``latency_s`` before the newest sample are counted at once (provisional,
  ``LiveTrack.early_t_s``); the windowed run confirms them when the bout is long enough, and one
  it has not confirmed ``early_hold_s`` after it is retracted.
* *reconciled*: the offline detector's rules are not all local: the band-pass is centred on the
  recording's dominant step frequency, and a bout is dropped when it is weak and irregular next to
  the recording's typical step (handling the phone, a magnetometer calibration before the walk),
  which a window holding only that bout cannot tell.  So the detector is also rerun on the
  session's whole acceleration so far (at most ``history_s``) whenever it has grown by
  ``reconcile_growth`` of its span (and ``reconcile_min_s``) since the last such run: its steps up
  to ``window_s / 2`` before the end of that data replace the final steps there.  The cost stays
  proportional to the data (a geometric schedule), off the request path (the server runs this in
  its worker process).

The live count is final plus provisional plus early steps; it can go down when a later run drops
a provisional or early step or a reconciliation drops final ones.  Latency: a step is counted at
the first batch whose data reach ``latency_s`` past it, so within ``latency_s`` plus one batch
period of recording time; every step's first-counted data time and wall time are kept
(:meth:`StreamingPipeline.step_latencies`), and ``latency_summary`` counts the steps over the
stated bound ``bound_s`` (2 s): the first 2 s of a session (the detector needs 2 s of walking to
know the cadence) and steps only a later run finds.  At the end of a session
:meth:`StreamingPipeline.flush` runs the detector on the whole history and counts every step: the
count of the offline detector on the samples received (within ``history_s``).

Heading: on the same schedule as the reconciliation (and at the end), the heading estimator's
causal path (:func:`pdrkit.heading.estimate_heading` with ``HeadingSettings(smoother=None)``: the
Kalman filter with the calibrated, tilt-compensated compass's updates, as ``pdrkit run`` with that
setting) runs on the session's accelerometer, gyroscope and magnetometer so far; after the end of
that data, the heading is its last value plus the gyroscope's turn since, from a streaming
:class:`pdrkit.heading.kalman.HeadingKalman` on the gyroscope's rate about the vertical (the up
direction is the accelerometer low-passed causally, an exponential mean of time constant
``gravity_tau_s``; started at the first tilt-compensated compass heading, uncalibrated, before
the first run).  Reference: the estimator's: true north once the session has a GNSS fix
(:meth:`StreamingPipeline.add_fix`, the phone's pushed ``location``: the World Magnetic Model's
declination at the earliest fix, as ``pdrkit run`` takes it from the first GPS fix), magnetic with
a magnetometer and no fix, else relative.  The streaming heading is kept at most every
``heading_keep_s`` for ``history_s``, so a reconciled step is placed with the heading of its time.

Step lengths: ``pdrkit run``'s default model (:func:`pdrkit.step_length.step_lengths`, the default
:class:`~pdrkit.step_length.StepLengthProfile`) on the detection each step came from (the
whole-history run, else the windowed one; an early step takes the windowed run's median).

Track: each counted step moves its length along the heading at its time, from (0, 0), east/north
metres.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..attitude import carry_tilt_and_reference
from ..errors import PdrkitError
from ..geo import valid_coordinates
from ..heading import HeadingSettings, estimate_heading
from ..heading.compass import compass_heading
from ..heading.gyro import gyro_gaps, swing_axis_of_moment
from ..heading.kalman import HeadingKalman
from ..io.sensorlogger import gravity_sign
from ..recording import STREAM_UNITS, GpsFixes, Recording, Stream
from ..step_length import StepLengthProfile, step_lengths
from ..steps import StepSettings, detect_steps

#: Fewest seconds of acceleration before the detector is run.
MIN_SPAN_S = 2.0
_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
#: The heading estimator's causal path (the Kalman filter with compass updates, no smoother).
CAUSAL_HEADING = HeadingSettings(smoother=None)


@dataclass(frozen=True)
class StreamSettings:
    """Settings of the streaming pipeline.

    Parameters
    ----------
    window_s : float
        Acceleration rerun through the detector after each batch, s.
    latency_s : float
        A step is counted once the data reach this far past it, s: the detector's band-pass and
        peak test need the fall after a peak (half a step period: 0.28 s at 1.8 Hz, 0.42 s at
        1.2 Hz).
    early_window_s : float
        Acceleration run through the early detector (``early_min_sequence``) after each batch, s.
    early_min_sequence : int
        The early detector's ``StepSettings.min_sequence`` (1: a lone peak that passes the other
        tests is shown before its bout is long enough for the offline rule).
    early_hold_s : float
        An early step the offline rule has not confirmed this long after it is retracted, s
        (``min_sequence`` = 5 steps at a slow 1.25 Hz take 4 s).
    bound_s : float
        The stated bound on a step's latency in recording time (:class:`StepLatencies`), s:
        ``latency_s`` plus a 1 s batch period is within it; a step counted later (in the first
        2 s of a session, before the detector can run; found only by a later run or the
        whole-history rerun) is reported as late (:func:`latency_summary`).
    early_f0_factor : float
        Once the session has steps, the early detector looks for step frequencies within this
        factor of the session's (a short window holding more handling than walking can otherwise
        take the gait's second harmonic for its cadence).
    match_s : float
        Two step times closer than this are the same step (seen by two runs), s: for the latency
        records (:meth:`StreamingPipeline.step_latencies`).
    min_step_gap_s : float
        A detected step this close to the last counted one is the same step seen again, s.
    gravity_tau_s : float
        Time constant of the causal low-pass giving the up direction, s.
    reconcile_growth : float
        The detector reruns on the whole history when it has grown by this fraction of its span...
    reconcile_min_s : float
        ... and by at least this many seconds, s.
    history_s : float
        Acceleration and heading kept for the reconciliation and the track, s (a longer session
        is reconciled over its last ``history_s``).
    heading_keep_s : float
        The heading history keeps one value per this interval, s.
    """

    window_s: float = 60.0
    latency_s: float = 0.6
    early_window_s: float = 20.0
    early_min_sequence: int = 1
    early_hold_s: float = 4.0
    bound_s: float = 2.0
    early_f0_factor: float = 1.4
    min_step_gap_s: float = 0.25
    gravity_tau_s: float = 0.5
    reconcile_growth: float = 0.25
    reconcile_min_s: float = 10.0
    history_s: float = 3600.0
    heading_keep_s: float = 0.02
    match_s: float = 0.15

    def __post_init__(self):
        for name in ("window_s", "latency_s", "min_step_gap_s", "gravity_tau_s",
                     "reconcile_growth", "reconcile_min_s", "history_s", "heading_keep_s",
                     "early_window_s", "early_hold_s", "early_f0_factor", "match_s", "bound_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"StreamSettings.{name} must be finite and > 0; got {v!r}")
        if self.window_s < 4 * self.latency_s:
            raise ValueError("StreamSettings.window_s must be at least 4 * latency_s")
        if not (isinstance(self.early_min_sequence, int) and self.early_min_sequence >= 1):
            raise ValueError(f"StreamSettings.early_min_sequence must be an integer >= 1; got {self.early_min_sequence!r}")
        if self.early_f0_factor <= 1:
            raise ValueError(f"StreamSettings.early_f0_factor must be > 1; got {self.early_f0_factor!r}")
        if self.history_s < self.window_s:
            raise ValueError("StreamSettings.history_s must be at least window_s")


@dataclass
class LiveTrack:
    """What the live page shows of a session (mutable: it grows).

    ``step_t_s`` holds the final steps, ``provisional_t_s`` the newer steps of the latest windowed
    run (the offline rules), ``early_t_s`` the newer peaks only the early detector has (a bout
    too short yet for the offline rule); ``reconciled`` the number of reruns on the whole history.
    """

    step_t_s: list = field(default_factory=list)
    provisional_t_s: list = field(default_factory=list)
    early_t_s: list = field(default_factory=list)
    heading_reference: str = "relative"
    reconciled: int = 0


@dataclass(frozen=True)
class StepLatencies:
    """When each step of the live count was first counted.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        The steps (seconds since the session's first sample).
    data_s : ndarray, shape (n,)
        Latency in recording time: the newest sample time of the data the step was first counted
        with, minus the step's time, s.
    wall_unix_s : ndarray, shape (n,)
        Wall-clock time (``time.time()``, s since the epoch) at which the pipeline first counted it.
    """

    t_s: np.ndarray
    data_s: np.ndarray
    wall_unix_s: np.ndarray


#: The wall latency (:func:`latency_summary`) is shown only when its median lies in this range, s: a
#: sender in real time on the server's clock is within seconds (a little negative with clock skew).
WALL_LATENCY_PLAUSIBLE_S = (-60.0, 3600.0)


def latency_summary(lat: StepLatencies, bound_s: float, t0_unix_s: float | None = None) -> dict:
    """Median, 95th percentile and maximum of the step latencies, s, and the steps over ``bound_s``.

    Parameters
    ----------
    lat : StepLatencies
    bound_s : float
        The stated bound, s (recording time).
    t0_unix_s : float, optional
        Epoch time of the session's ``t_s = 0`` (its first sample's own time stamp): then also the
        wall latency, the pipeline's clock when it counted a step minus the step's time stamp
        (``wall_*``; meaningful when the sender's clock is the server's and it sends in real time:
        otherwise, a median outside :data:`WALL_LATENCY_PLAUSIBLE_S`, None with a ``wall_note``).

    Returns
    -------
    dict
        ``n``, ``median_s``, ``p95_s``, ``max_s``, ``over_bound`` (None values when no steps).
    """
    def stats(x, prefix=""):
        if x.size == 0:
            return {prefix + "median_s": None, prefix + "p95_s": None, prefix + "max_s": None}
        return {prefix + "median_s": round(float(np.median(x)), 3), prefix + "p95_s": round(float(np.percentile(x, 95)), 3),
                prefix + "max_s": round(float(np.max(x)), 3)}

    out = {"n": int(lat.t_s.size), **stats(lat.data_s), "over_bound": int(np.sum(lat.data_s > bound_s)),
           "bound_s": bound_s}
    if t0_unix_s is not None:
        wall = lat.wall_unix_s - (t0_unix_s + lat.t_s)
        if wall.size and not WALL_LATENCY_PLAUSIBLE_S[0] <= float(np.median(wall)) <= WALL_LATENCY_PLAUSIBLE_S[1]:
            # a replay of an old recording, or a sender whose clock is not the server's: 114 million s said nothing
            out.update(stats(wall[:0], "wall_"))
            out["wall_note"] = (f"not shown: the samples' own time stamps are {float(np.median(wall)):.0f} s from the "
                                "server's clock (a replay, or a sender whose clock is not the server's)")
        else:
            out.update(stats(wall, "wall_"))
    return out


def _nearest(table: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest entry of the sorted ``table`` to each of ``ts``, and its distance
    (inf for an empty table)."""
    if table.size == 0:
        return np.zeros(ts.size, dtype=int), np.full(ts.size, np.inf)
    i = np.clip(np.searchsorted(table, ts), 1, max(table.size - 1, 1))
    lo, hi = np.clip(i - 1, 0, table.size - 1), np.clip(i, 0, table.size - 1)
    pick = np.where(np.abs(table[lo] - ts) <= np.abs(table[hi] - ts), lo, hi)
    return pick, np.abs(table[pick] - ts)


class _FirstSeen:
    """Sorted step times with the data time and wall time each was first in the live count."""

    def __init__(self, match_s: float):
        self.match_s = match_s
        self.t = np.empty(0)
        self.data = np.empty(0)
        self.wall = np.empty(0)

    def _nearest(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest record of each time, and whether it is within ``match_s``."""
        pick, dist = _nearest(self.t, ts)
        return pick, dist <= self.match_s

    def note(self, ts, data_t: float) -> None:
        """Record the times not seen before (no record within ``match_s``)."""
        ts = np.asarray(ts, dtype=float)
        if ts.size == 0:
            return
        _, seen = self._nearest(ts)
        new = ts[~seen]
        if new.size:
            at = np.searchsorted(self.t, new)
            self.t = np.insert(self.t, at, new)
            self.data = np.insert(self.data, at, data_t)
            self.wall = np.insert(self.wall, at, time.time())

    def of(self, ts) -> StepLatencies:
        ts = np.asarray(ts, dtype=float)
        i, _ = self._nearest(ts)  # every counted step was noted when counted
        return StepLatencies(ts, self.data[i] - ts, self.wall[i]) if ts.size else \
            StepLatencies(ts, ts.copy(), ts.copy())


def valid_fix(lat_deg, lon_deg) -> bool:
    """A position to place the magnetic model at (:func:`pdrkit.geo.valid_coordinates`, the test
    the GPS calibration applies); None is not one.

    Parameters
    ----------
    lat_deg, lon_deg : float or None
        Latitude and longitude, degrees (anything ``float`` takes).

    Returns
    -------
    bool
        Both given, finite, within +-90 deg and +-180 deg, and not (0, 0).
    """
    if lat_deg is None or lon_deg is None:
        return False
    return bool(valid_coordinates(float(lat_deg), float(lon_deg)))


def rows_to_arrays(rows) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(time_ns, z, y, x)`` as times (int64 ns, shape (n,)) and values (shape (n, 3)).

    Parameters
    ----------
    rows : sequence of tuple
        ``(time_ns, z, y, x, ...)`` rows (UTC epoch ns, then the values); columns after the fourth
        are left out.

    Returns
    -------
    times_ns : ndarray of int64, shape (n,)
    zyx : ndarray of float, shape (n, 3)
        The values in the rows' order, ``z, y, x`` (not reordered).
    """
    return (np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows)),
            np.array([r[1:4] for r in rows], dtype=float).reshape(len(rows), 3))


class SampleHistory:
    """Time-ordered samples ``(t, values)`` kept as chunks (appending a batch copies nothing).

    A sample at a time already held is dropped (the first one kept); a batch older than the newest
    sample is merged in order.
    """

    def __init__(self):
        self._t: list = []
        self._v: list = []
        self.newest = -math.inf

    def __len__(self) -> int:
        return sum(len(t) for t in self._t)

    @property
    def oldest(self) -> float:
        return float(self._t[0][0]) if self._t else math.inf

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        """Add samples; ``t`` sorted (s), ``v`` shape (n, k).

        Parameters
        ----------
        t : ndarray, shape (n,)
            Sample times, sorted, s.  A batch starting at or before :attr:`newest` is merged with
            the samples held (stable sort); a sample at a time already held is dropped.
        v : ndarray, shape (n, k)
            Their values.
        """
        if len(t) == 0:
            return
        if t[0] <= self.newest:
            t, v = np.concatenate(self._t + [t]), np.concatenate(self._v + [v])
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
            self._t, self._v = [], []
        keep = np.concatenate([[True], np.diff(t) > 0])
        self._t.append(t[keep])
        self._v.append(v[keep])
        self.newest = float(self._t[-1][-1])

    def since(self, t_min: float) -> tuple[np.ndarray, np.ndarray]:
        """Samples at or after ``t_min``.

        Parameters
        ----------
        t_min : float
            Earliest time returned, s (``-inf``: every sample).

        Returns
        -------
        t : ndarray, shape (m,)
            Times, s, in order.
        v : ndarray, shape (m, k)
            Their values; shape (0, 3) when no samples are held.
        """
        if not self._t:
            return np.empty(0), np.empty((0, 3))
        k = len(self._t)
        while k > 0 and self._t[k - 1][0] > t_min:
            k -= 1
        k = max(k - 1, 0)  # the chunk that starts before t_min may hold samples after it
        t, v = np.concatenate(self._t[k:]), np.concatenate(self._v[k:])
        sel = t >= t_min
        return t[sel], v[sel]

    def compact(self, t_min: float) -> None:
        """Drop the samples before ``t_min`` and hold the rest as one chunk.

        Parameters
        ----------
        t_min : float
            Samples older than this are dropped, s.
        """
        if self._t:
            t, v = self.since(t_min)
            self._t, self._v = ([t], [v]) if len(t) else ([], [])


#: The push names whose rows the live pipeline uses, in the order one message's rows are fed: the
#: gravity-inclusive acceleration first (it decides whether the two below are summed), then Sensor
#: Logger's ``gravity`` and ``accelerometer`` (which excludes gravity), then the magnetometer, then
#: the gyroscope (the heading needs the vertical).
ACCELERATION_SUM = ("gravity", "accelerometer")
FED_SENSORS = ("totalacceleration", *ACCELERATION_SUM, "magnetometer", "gyroscope")


class _GravitySum:
    """Gravity-inclusive acceleration from Sensor Logger's ``accelerometer`` (gravity excluded) and
    ``gravity``, for a phone that sends no ``totalacceleration`` (an iPhone always; Android unless
    that sensor is switched on), as :mod:`pdrkit.io.sensorlogger` rebuilds it offline.

    Gravity is interpolated linearly onto the acceleration's times (they are the same times on
    iOS); acceleration newer than the newest gravity sample waits for the next one.  The sign is
    decided once, from gravity against the orientation quaternion's vertical when an orientation
    row has arrived by then (iOS with "Standardise Units & Frames" off, the app's default, has the
    opposite sign to Android: it is negated), else Android's sign is taken.
    """

    #: Gravity kept before the newest sample, s (older acceleration is summed with the oldest kept).
    KEEP_S = 10.0
    #: Orientation rows kept for the sign test.
    QUATERNIONS = 50

    def __init__(self):
        self._g = SampleHistory()
        self._t = np.empty(0)
        self._a = np.empty((0, 3))
        self._q = (np.empty(0), np.empty((0, 4)))
        self.sign: float | None = None

    def add_orientation(self, t: np.ndarray, q_wxyz: np.ndarray) -> None:
        """Quaternion rows ``(w, x, y, z)`` at times ``t`` (s); only the first few are kept."""
        qt, qv = self._q
        if self.sign is None and len(qt) < self.QUATERNIONS:
            self._q = (np.concatenate([qt, t])[: self.QUATERNIONS], np.concatenate([qv, q_wxyz])[: self.QUATERNIONS])

    def add(self, name: str, t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add ``gravity`` or ``accelerometer`` samples (``t`` sorted, s); returns the summed
        samples now complete, times (n,) and values (n, 3), m/s^2."""
        if name == "gravity":
            self._g.add(t, v)
        else:
            self._t, self._a = np.concatenate([self._t, t]), np.concatenate([self._a, v])
        if not len(self._g) or not len(self._t):
            return np.empty(0), np.empty((0, 3))
        ready = self._t <= self._g.newest
        t, a = self._t[ready], self._a[ready]
        self._t, self._a = self._t[~ready], self._a[~ready]
        gt, gv = self._g.since(-math.inf)
        g = np.column_stack([np.interp(t, gt, gv[:, k]) for k in range(3)])
        if self.sign is None:
            self.sign = self._sign(gt, gv)
        self._g.compact(self._g.newest - self.KEEP_S)
        order = np.argsort(t, kind="stable")
        return t[order], self.sign * (a + g)[order]

    def _sign(self, gt: np.ndarray, gv: np.ndarray) -> float:
        qt, q = self._q
        if not len(qt):
            return 1.0
        g = np.column_stack([np.interp(qt, gt, gv[:, k]) for k in range(3)])
        return -1.0 if gravity_sign(q, g) < 0 else 1.0


class StreamingPipeline:
    """Feeds a session's samples, in any order, through the live steps, heading and track.

    Parameters
    ----------
    settings : StreamSettings, optional

    Notes
    -----
    Times are kept as seconds since the first sample seen (``t0_ns``).  Samples older than the
    newest processed gyroscope sample are kept for the step detector but not for the heading
    (a late gyroscope sample cannot be undone in a causal filter).
    """

    def __init__(self, settings: StreamSettings | None = None):
        self.settings = settings or StreamSettings()
        self.t0_ns: int | None = None
        self._acc = SampleHistory()
        self._sum = _GravitySum()
        self._total_seen = False  # a ``totalacceleration`` row arrived: ``accelerometer + gravity`` is not used
        self._reconciled_to = -math.inf  # newest acceleration time of the last whole-history run
        self._settled_to = -math.inf  # ... and the end of the steps it settled
        self._early_settings = StepSettings(min_sequence=self.settings.early_min_sequence)
        self._first_seen = _FirstSeen(self.settings.match_s)
        self._f0 = math.nan  # the session's step frequency (the last whole-history run with steps)
        self._profile = StepLengthProfile()
        self._gyro_hist = SampleHistory()
        self._mag_hist = SampleHistory()
        self._fit = None  # (t, heading) of the last run of the causal heading filter on the history
        self._mag_cal = None  # (its magnetometer calibration, the span it was fitted on, s)
        self._fix = None  # the earliest valid GNSS fix: (time_ns, lat_deg, lon_deg, alt_m)
        self._lengths_hist = (np.empty(0), np.empty(0))  # (t, length) of the last whole-history run
        self._lengths_window = (np.empty(0), np.empty(0))  # ... and of the last windowed run
        self._up = None
        self._up_t = -math.inf
        self._upright = None  # while the phone is upright: (t, up, reference, x-z rate moment) of the last sample
        self._kf = None
        self._gyro_t = None
        self._heading_t: list = []
        self._heading: list = []
        self.track = LiveTrack()

    @property
    def steps(self) -> int:
        """The live count: final, provisional and early steps."""
        return len(self.track.step_t_s) + len(self.track.provisional_t_s) + len(self.track.early_t_s)

    @property
    def newest_s(self) -> float:
        """Time of the newest acceleration sample received, s (-inf before the first)."""
        return self._acc.newest

    def step_times(self) -> list:
        """Times of the live count's steps (final, provisional, early), s."""
        return self.track.step_t_s + self.track.provisional_t_s + self.track.early_t_s

    def step_latencies(self) -> StepLatencies:
        """When each step of the live count was first counted (after :meth:`flush`: every step
        of the offline detector on the samples received)."""
        return self._first_seen.of(self.step_times())

    def step_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The live count's steps: times (s), headings (rad, :meth:`heading_at`) and lengths (m,
        :meth:`step_lengths_m`), each shape (steps,)."""
        ts = np.array(self.step_times(), dtype=float)
        return ts, self.heading_at(ts), self.step_lengths_m(ts)

    def positions(self, table: tuple | None = None) -> tuple[list, list]:
        """East and north, m, of the start, then each step of the live count: each step moves its
        length (:meth:`step_lengths_m`) along the heading at its time (:meth:`heading_at`);
        ``table``: :meth:`step_table`'s result, when the caller has it.

        Parameters
        ----------
        table : tuple of three ndarray, shape (steps,), optional
            ``(times_s, headings_rad, lengths_m)`` as :meth:`step_table` returns it (the times are
            not used); None: computed.

        Returns
        -------
        east_m, north_m : list of float, length steps + 1
            East and north, m, from (0, 0) at the start.
        """
        _, h, length = self.step_table() if table is None else table
        east = np.concatenate([[0.0], np.cumsum(length * np.sin(h))])
        north = np.concatenate([[0.0], np.cumsum(length * np.cos(h))])
        return east.tolist(), north.tolist()

    def heading_at(self, ts: np.ndarray) -> np.ndarray:
        """Heading at times ``ts`` (s), rad clockwise from ``track.heading_reference``'s north: the
        causal filter's (with compass updates) up to the end of its last run on the history, then
        that heading plus the gyroscope's turn since (the streaming filter's prediction).

        Parameters
        ----------
        ts : array_like, shape (n,)
            Times, s since the session's first sample (``t0_ns``).

        Returns
        -------
        ndarray, shape (n,)
            Heading, rad, continuous (not wrapped to one turn); held at the first or last value
            outside the span of the headings kept; all 0 before the session has any heading.
        """
        ts = np.asarray(ts, dtype=float)
        if self._heading_t:  # the history's lists made arrays once per call, not once per interpolation
            ht, hh = np.array(self._heading_t, dtype=float), np.array(self._heading, dtype=float)
            h = np.interp(ts, ht, hh)
        else:
            ht = hh = None
            h = np.zeros(ts.size)
        if self._fit is None:
            return h
        ft, fh = self._fit
        h_end = 0.0 if ht is None else np.interp(ft[-1], ht, hh)
        return np.where(ts <= ft[-1], np.interp(ts, ft, fh), fh[-1] + (h - h_end))

    def step_lengths_m(self, ts: np.ndarray) -> np.ndarray:
        """Length of the steps at times ``ts`` (s), m, by ``pdrkit run``'s default model
        (:func:`pdrkit.step_length.step_lengths`): from the last whole-history run for the steps
        it has, else from the last windowed run, else (an early step) the median of the latter.

        Parameters
        ----------
        ts : array_like, shape (n,)
            Step times, s since the session's first sample; a step of a run is one within
            ``settings.match_s`` of it.

        Returns
        -------
        ndarray, shape (n,)
            Step lengths, m; the default profile's ``fixed_length_m`` for a step of neither run
            when the last windowed run has no steps.
        """
        ts = np.asarray(ts, dtype=float)
        out = np.full(ts.size, np.nan)
        for tab_t, tab_l in (self._lengths_hist, self._lengths_window):
            j, dist = _nearest(tab_t, ts)
            ok = np.isnan(out) & (dist <= self.settings.match_s)
            out[ok] = tab_l[j[ok]]
        recent = self._lengths_window[1]
        fill = float(np.median(recent)) if recent.size else self._profile.fixed_length_m
        return np.where(np.isnan(out), fill, out)

    def _refit_heading(self, lo: float, ta: np.ndarray, acc: np.ndarray, final: bool = False) -> None:
        """Run the heading estimator's causal path on the history since ``lo``.

        Its magnetometer self-calibration (most of its cost) is fitted again only when the history
        has doubled since the last fit, and at the end (``final``: the estimator exactly as
        ``pdrkit run`` with ``smoother=None``); in between the last fit's calibration is given."""
        self._gyro_hist.compact(lo)
        self._mag_hist.compact(lo)
        streams = {"accelerometer": Stream("accelerometer", ta, acc, STREAM_UNITS["accelerometer"])}
        for name, hist in (("gyroscope", self._gyro_hist), ("magnetometer", self._mag_hist)):
            t, v = hist.since(lo)
            if len(t) >= 2:
                streams[name] = Stream(name, t, v, STREAM_UNITS[name])
        if len(streams) == 1:
            return
        gps = None
        if self._fix is not None:
            tn, lat, lon, alt = self._fix
            gps = GpsFixes.from_columns(np.array([(tn - self.t0_ns) / 1e9]), np.array([lat]), np.array([lon]),
                                        alt_m=np.array([alt]))
        start = _EPOCH + _dt.timedelta(microseconds=self.t0_ns // 1000)
        span = float(ta[-1] - ta[0])
        cal = None if final or self._mag_cal is None or span >= 2 * self._mag_cal[1] else self._mag_cal[0]
        try:
            est = estimate_heading(Recording(streams, gps=gps, source="live session", start_time=start),
                                   settings=CAUSAL_HEADING, mag_calibration=cal)
        except PdrkitError:  # too little to estimate yet: the streaming filter's heading stays
            return
        if cal is None and est.mag_calibration is not None:
            self._mag_cal = (est.mag_calibration, span)
        self._fit = (np.asarray(est.t_s, dtype=float), np.asarray(est.fused_rad, dtype=float))
        self.track.heading_reference = est.reference

    def add_fix(self, time_ns: int, lat_deg: float, lon_deg: float, alt_m: float = math.nan) -> None:
        """A GNSS fix (UTC epoch ns; deg; m).  The earliest valid one places the World Magnetic
        Model, as the first GPS fix does in ``pdrkit run``: from the next heading run on, the
        heading is referred to true north (the declination there and then) and the compass's
        expected field (its self-calibration's and its screening's) is the model's.  Fixes that
        are not :func:`valid_fix` are ignored.

        Parameters
        ----------
        time_ns : int
            Time of the fix, UTC epoch ns.  Only a fix earlier than the one held (or the first)
            replaces it; a later one changes nothing.
        lat_deg, lon_deg : float
            Latitude and longitude, degrees.
        alt_m : float, optional
            Altitude, m; None or nan: unknown.
        """
        if not valid_fix(lat_deg, lon_deg):
            return
        alt = float(alt_m) if alt_m is not None else math.nan
        if self._fix is None or int(time_ns) < self._fix[0]:
            self._fix = (int(time_ns), float(lat_deg), float(lon_deg), alt)
            # the self-calibration fits the model's field strength: fitted again at the next run
            self._mag_cal = None

    def flush(self) -> None:
        """Count every step of a run on the whole history (the session has ended: no latency needed)."""
        if len(self._acc):
            self._reconcile(final=True)

    def _rel(self, times_ns) -> np.ndarray:
        if self.t0_ns is None:
            self.t0_ns = int(np.min(times_ns))
        return (np.asarray(times_ns, dtype=np.int64) - self.t0_ns) / 1e9

    def add(self, name: str, rows) -> None:
        """Add rows ``(time_ns, z, y, x)`` of ``totalacceleration``, ``gravity``, ``accelerometer``
        (Sensor Logger's, gravity excluded), ``gyroscope`` or ``magnetometer`` (other sensors are
        ignored).

        Parameters
        ----------
        name : str
            The Sensor Logger push name (:data:`FED_SENSORS`).
        rows : sequence of tuple or None
            ``(time_ns, z, y, x)`` rows, UTC epoch ns; None or empty: nothing.
        """
        if rows:
            self.add_arrays(name, *rows_to_arrays(rows))

    def add_payload(self, payload) -> None:
        """Add the entries of one Sensor Logger push message's ``payload`` (dicts with ``name``,
        ``time`` in UTC epoch ns and ``values`` ``{x, y, z}``, or the orientation's ``{qw, qx, qy,
        qz, ...}``); other entries are ignored but ``location``'s fixes (:meth:`add_fix`).  Per
        message, in the order of :data:`FED_SENSORS`.

        Parameters
        ----------
        payload : list of dict
            The message's ``payload`` entries, each with ``name``, ``time`` (UTC epoch ns) and
            ``values``.  Entries whose ``values`` have ``x`` are taken as ``(z, y, x)`` rows; the
            fixes are added first, then the quaternions (:meth:`add_orientation`), then the rows.
        """
        by: dict = {}
        quaternions = []
        for e in payload:
            v = e["values"]
            if "x" in v:
                by.setdefault(e["name"], []).append((e["time"], v["z"], v["y"], v["x"]))
            elif e["name"] == "orientation" and {"qw", "qx", "qy", "qz"} <= set(v):
                quaternions.append((e["time"], v["qw"], v["qx"], v["qy"], v["qz"]))
            elif e["name"] == "location" and "latitude" in v and "longitude" in v:
                self.add_fix(e["time"], v["latitude"], v["longitude"], v.get("altitude", math.nan))
        if quaternions:
            q = np.array(quaternions, dtype=float)
            self.add_orientation(q[:, 0].astype(np.int64), q[:, 1:])
        for name in FED_SENSORS:
            self.add(name, by.get(name))

    def add_orientation(self, times_ns: np.ndarray, q_wxyz: np.ndarray) -> None:
        """Orientation quaternions ``(w, x, y, z)``, shape (n, 4): only the sign test of Sensor
        Logger's ``accelerometer + gravity`` uses them (:class:`_GravitySum`).

        Parameters
        ----------
        times_ns : ndarray of int, shape (n,)
            UTC epoch ns.
        q_wxyz : array_like, shape (n, 4)
            The quaternions.  Ignored once the sign has been decided (the first few rows are kept
            for it).
        """
        if len(times_ns) and self._sum.sign is None:
            self._sum.add_orientation(self._rel(times_ns), np.asarray(q_wxyz, dtype=float).reshape(-1, 4))

    def add_arrays(self, name: str, times_ns: np.ndarray, zyx: np.ndarray) -> None:
        """:meth:`add` with the rows as arrays (:func:`rows_to_arrays`).

        Parameters
        ----------
        name : str
            The Sensor Logger push name; names not in :data:`FED_SENSORS` are ignored, and
            ``gravity`` and ``accelerometer`` once a ``totalacceleration`` row has arrived.
        times_ns : ndarray of int64, shape (n,)
            UTC epoch ns, in any order (sorted here).
        zyx : array_like, shape (n, 3)
            Values in ``z, y, x`` order, used as given (no unit conversion): m/s^2 for the
            accelerations, rad/s for the gyroscope, uT for the magnetometer.
        """
        if not len(times_ns) or name not in FED_SENSORS:
            return
        arr = np.asarray(zyx, dtype=float)[:, ::-1]  # z, y, x -> x, y, z
        t = self._rel(times_ns)
        order = np.argsort(t, kind="stable")
        t, arr = t[order], arr[order]
        if name in ACCELERATION_SUM:
            if not self._total_seen:
                t, arr = self._sum.add(name, t, arr)
                if len(t):
                    self._add_acc(t, arr)
        elif name == "totalacceleration":
            self._total_seen = True
            self._add_acc(t, arr)
        elif name == "gyroscope":
            self._add_gyro(t, arr)
        else:
            self._mag_hist.add(t, arr)
            if self._kf is None and self._up is not None:
                self._start_heading(float(compass_heading(arr[:1], self._up)[0]), "magnetic")

    def _add_acc(self, t, acc) -> None:
        s = self.settings
        up = None if self._up is None else tuple(self._up.tolist())
        up_t, tau = self._up_t, s.gravity_tau_s
        for ti, (ax, ay, az) in zip(t.tolist(), acc.tolist()):  # Python floats: 3-vectors, per sample
            if ti <= up_t:
                continue
            na = max(math.sqrt(ax * ax + ay * ay + az * az), 1e-9)
            if up is None:
                up = (ax / na, ay / na, az / na)
            else:
                a = 1.0 - math.exp(-(ti - up_t) / tau)
                vx, vy, vz = (1 - a) * up[0] + a * ax / na, (1 - a) * up[1] + a * ay / na, (1 - a) * up[2] + a * az / na
                nv = max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-9)
                up = (vx / nv, vy / nv, vz / nv)
            up_t = ti
        if up is not None:
            self._up = np.array(up)
        self._up_t = up_t
        self._acc.add(t, acc)
        self._count_steps()
        span = self._acc.newest - max(self._acc.oldest, self._acc.newest - s.history_s)
        if self._acc.newest - self._reconciled_to >= max(s.reconcile_min_s, s.reconcile_growth * span):
            self._reconcile()

    def _start_heading(self, heading0: float, reference: str) -> None:
        self._kf = HeadingKalman(initial_heading_rad=heading0)
        self.track.heading_reference = reference

    def _add_gyro(self, t, w) -> None:
        self._gyro_hist.add(t, w)
        if self._up is None:
            return
        if self._kf is None:
            self._start_heading(0.0, "relative")
        keep = self.settings.heading_keep_s
        yaw_rates = self._upright_rates(t, w, -(w @ self._up))  # counter-clockwise about up -> heading decreases
        for ti, yaw_rate in zip(t.tolist(), yaw_rates.tolist()):
            if self._gyro_t is not None and ti <= self._gyro_t:
                continue
            dt = 0.0 if self._gyro_t is None else ti - self._gyro_t
            h = self._kf.update(yaw_rate, dt)
            if len(self._heading_t) >= 2 and ti - self._heading_t[-2] < keep:
                self._heading_t[-1], self._heading[-1] = ti, h  # the newest sample of its interval
            else:
                self._heading_t.append(ti)
                self._heading.append(h)
            self._gyro_t = ti
        horizon = self._heading_t[-1] - self.settings.history_s
        if len(self._heading_t) > 2 and self._heading_t[1] < horizon:
            k = int(np.searchsorted(self._heading_t, horizon))
            del self._heading_t[:k - 1], self._heading[:k - 1]

    def _upright_rates(self, t, w, rates):
        """While the phone is upright (the causal up's y axis more than ``max_upright_rad`` from the
        horizontal: the refits' angle, but from the first upright batch on, without their 5 s
        minimum), the clockwise rate of the azimuth of the axis it swings about, as the refits take
        it (:func:`pdrkit.heading.gyro.gyro_heading_upright`), causal: the swing axis from the x-z
        rate's moment since the phone became upright, the tilt (pulled towards the causal up, held
        over each batch) and the reference carried from batch to batch
        (:func:`pdrkit.attitude.carry_tilt_and_reference`); elsewhere,
        across a gap (:func:`pdrkit.heading.gyro.gyro_gaps`, the run's test, judged within the
        batch and its last sample before) and at an upright stretch's first sample, ``rates`` (the
        rate about the vertical)."""
        h = CAUSAL_HEADING
        if not h.upright_swing_heading or abs(float(self._up[1])) <= math.sin(h.max_upright_rad):
            self._upright = None
            return rates
        new = np.flatnonzero(t > (-math.inf if self._gyro_t is None else self._gyro_t))
        if new.size == 0:
            return rates
        tn, wn = t[new], w[new]
        if self._upright is None:
            e = np.array([1.0, 0.0, 0.0])
            n0 = e - (e @ self._up) * self._up
            self._upright = (float(tn[0]), self._up.copy(), n0 / np.linalg.norm(n0), np.zeros((2, 2)))
        t_prev, tilt_prev, n_prev, moment = self._upright
        dt = np.diff(np.r_[t_prev, tn])
        ok = (dt > 0) & ~gyro_gaps(np.r_[t_prev, tn])
        step = np.where(ok, dt, 0.0)  # across a gap, the state is not turned by a rate held over it
        tilt, n = carry_tilt_and_reference(step, wn, self._up, tilt_prev, n_prev)
        moment = moment + wn[:, [0, 2]].T @ wn[:, [0, 2]]
        axis = swing_axis_of_moment(moment)
        u = np.vstack([tilt_prev, tilt])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        nn = np.vstack([n_prev, n])
        az = np.unwrap(np.arctan2(np.cross(nn, u) @ axis, nn @ axis))
        out = np.array(rates, dtype=float, copy=True)
        out[new[ok]] = np.diff(az)[ok] / dt[ok]
        self._upright = (float(tn[-1]), tilt[-1], n[-1], moment)
        return out

    def _reconcile(self, final: bool = False) -> None:
        """Rerun the detector on the whole history; its steps replace the final ones up to half a
        window before its end (all of them when ``final``)."""
        s = self.settings
        lo = self._acc.newest - s.history_s
        self._acc.compact(lo)
        t, a = self._acc.since(lo)
        self._reconciled_to = self._acc.newest
        self.track.reconciled += 1
        if len(t) < 16 or t[-1] - t[0] < MIN_SPAN_S:
            return
        found = detect_steps(t, a)
        det = found.t_s
        if found.count:
            self._f0 = found.step_frequency_hz
        self._lengths_hist = (found.t_s, step_lengths(found, self._profile))
        self._refit_heading(lo, t, a, final)
        hi = math.inf if final else t[-1] - s.window_s / 2
        old = self.track.step_t_s
        before = [x for x in old if x < t[0]]  # older than the history kept
        after = [] if final else [x for x in old if x > hi]
        mid = [float(x) for x in det if t[0] <= x <= hi]
        if after and mid:
            after = [x for x in after if x > mid[-1] + s.min_step_gap_s]
        self.track.step_t_s = before + mid + after
        self._settled_to = hi
        if final:
            self.track.provisional_t_s = []
            self.track.early_t_s = []
        self._first_seen.note(self.track.step_t_s, self._acc.newest)

    def _count_steps(self) -> None:
        """The windowed run (final and provisional steps) and the early run (``early_t_s``)."""
        s = self.settings
        newest = self._acc.newest
        t, a = self._acc.since(newest - s.window_s)
        if len(t) < 16 or t[-1] - t[0] < MIN_SPAN_S:
            return
        det = detect_steps(t, a)
        if det.count and not math.isfinite(self._f0):
            self._f0 = det.step_frequency_hz
        self._lengths_window = (det.t_s, step_lengths(det, self._profile))
        settle = t[-1] - s.window_s / 2
        hi = t[-1] - s.latency_s
        provisional = []
        for ts in det.t_s.tolist():
            last = self.track.step_t_s[-1] if self.track.step_t_s else -math.inf
            if ts <= last + s.min_step_gap_s or ts <= self._settled_to or ts > hi:
                continue
            if ts <= settle:
                self.track.step_t_s.append(float(ts))
            else:
                provisional.append(ts)
        self.track.provisional_t_s = provisional
        self.track.early_t_s = self._early_steps(hi)
        self._first_seen.note(self.step_times(), newest)

    def _early_steps(self, hi: float) -> list:
        """Peaks of the early detector after the newest step of the offline rules, at most
        ``early_hold_s`` old, up to ``hi``; none while the windowed run's newest step is within
        1.5 of the session's step periods of ``hi`` (a walk going on: the windowed run is current,
        and the early run's cost is saved)."""
        s = self.settings
        newest = self._acc.newest
        counted = self.track.provisional_t_s or self.track.step_t_s
        newest_step = counted[-1] if counted else -math.inf
        if math.isfinite(self._f0) and newest_step + 1.5 / self._f0 >= hi:
            return []
        last = max(newest_step, newest - s.early_hold_s)
        if last + s.min_step_gap_s >= hi:
            return []
        t, a = self._acc.since(newest - s.early_window_s)
        if len(t) < 16 or t[-1] - t[0] < MIN_SPAN_S:
            return []
        settings = self._early_settings
        if math.isfinite(self._f0):  # the session's cadence, not a harmonic of a short window
            settings = replace(settings, min_step_hz=max(settings.min_step_hz, self._f0 / s.early_f0_factor),
                               max_step_hz=min(settings.max_step_hz, self._f0 * s.early_f0_factor))
        det = detect_steps(t, a, settings=settings)
        return [float(x) for x in det.t_s if last + s.min_step_gap_s < x <= hi]
