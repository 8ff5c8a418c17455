"""Sanity checks between reading and computing: damaged timestamps and impossible values.

Every reader builds its :class:`~pdrkit.recording.Recording` through
:func:`~pdrkit.recording.build_recording`, which passes each raw stream (times on the file's own
clock, in file order) through :func:`clean_stream` and the GPS fixes through :func:`clean_gps`.
Each check resolves what it finds by one documented rule and records it as a
:class:`SanityAction`; the actions are kept in ``Recording.metadata["sanity"]`` and rendered into
the run's ``notes`` (:func:`notes`).  Undamaged files produce no action.

The rules, in the order they are applied to one stream:

1. **Non-finite time** (nan, inf, an unparsable cell): the row is dropped.
2. **Value out of physical range** (see :data:`PHYSICAL_RANGES`; also nan or inf): the row is
   dropped.  The ranges are an order of magnitude beyond what phone sensors saturate at.
3. **Exact duplicate rows** (same time and same values, e.g. a repeated block of lines): dropped.
4. **Time outliers and long gaps**: the sorted times are cut at every gap longer than
   ``split_gap_s``; the part holding the most samples is kept and the others dropped.  One absurd
   timestamp (1900, 0, +1 year, -1e300) is such a part of one sample.
5. **Time spikes and backward jumps** (in file order, when at most 5 % of the steps go back;
   more disordered rows are only sorted): a sample more than ``jump_back_s`` from the median
   time of the 5 around it is dropped; a step back by more than ``jump_back_s`` after which the
   clock runs on smoothly (the next 10 steps forward and under ``jump_back_s``) is a clock jump;
   the samples after it are shifted to continue the clock one median sample period after the
   sample before the jump (the rows keep their order).  Other steps back (delivery jitter,
   shuffled rows) are sorted.
6. **Repeated times**: a run of at least ``min_repeated_run`` samples sharing one time (with
   different values: a frozen clock) is spread evenly up to the next distinct time; of shorter
   runs only the first sample is kept (so ``t_s`` is strictly increasing) and the others counted.
   Before that, **batched delivery**: when at least a third of the steps are under a quarter of the
   stream's period (the median, over windows of 64 samples, of their mean step) and under 2 ms, in
   runs of at most 32, the samples came in bursts of up to 33 stamped on arrival microseconds apart
   (a logger stamping each sample as it is handed a batch; a clock of 1 ms resolution stamps them
   0-1 ms apart, equal times included); those steps join a burst, and each burst's
   samples are spread evenly from its first time towards the next burst's (over at most its
   samples times the period).  Without this a stream delivered so looked mostly gaps (rule 8:
   its median step is the burst's) and was not used.
7. **Gaps** longer than ``gap_s`` (and than 3 median sample periods, so a 1 Hz barometer's ticks
   are not gaps) that remain are reported, not changed.
8. **Mostly gaps**: a stream whose span (over ``split_gap_s``) is more than 16 times its samples
   times their median period is not used (all its samples dropped, the note says why).

Memory and time are O(n log n) in the number of samples, never in the time span.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np

from .arrays import true_runs

__all__ = ["PHYSICAL_RANGES", "REMOVING_KINDS", "ALL_KINDS", "SanitySettings", "SanityAction", "clean_stream", "clean_gps",
           "clean_times", "main_part_mask", "notes", "rows_dropped", "cut_lines", "unreadable_entries"]

#: Accepted range of every component, per stream, in package units (m/s^2, rad/s, uT, rad, Pa,
#: steps).  Phones saturate near 160 m/s^2, 35 rad/s and 5,000 uT; sea-level pressure is ~1e5 Pa.
PHYSICAL_RANGES: dict[str, tuple[float, float]] = {
    "accelerometer": (-2000.0, 2000.0),
    "gravity": (-2000.0, 2000.0),
    "linear_acceleration": (-2000.0, 2000.0),
    "gyroscope": (-350.0, 350.0),
    "magnetometer": (-1e5, 1e5),
    "orientation": (-20.0, 20.0),
    "pressure": (0.0, 2e6),
    "step_counter": (0.0, 1e9),
}

#: Kinds of :class:`SanityAction` whose ``count`` is samples removed from a stream.
REMOVING_KINDS = ("non-finite time", "out of range", "duplicate rows", "outside the main part",
                  "outside the sensors' span", "time spikes",
                  "same-time samples", "samples dropped", "rows dropped")

#: Every kind of :class:`SanityAction`.
ALL_KINDS = REMOVING_KINDS + ("clock jump back", "out of order", "repeated times", "batched samples", "gap", "gaps",
                              "cut line", "damaged member", "unreadable file")

#: Accepted GPS ranges: latitude, longitude (some files give 0..360), altitude, accuracy, speed.
GPS_RANGES: dict[str, tuple[float, float]] = {
    "lat_deg": (-90.0, 90.0),
    "lon_deg": (-180.0, 360.0),
    "alt_m": (-1e5, 1e6),
    "accuracy_m": (0.0, 1e6),
    "speed_mps": (-1e4, 1e4),
    "course_deg": (-720.0, 720.0),
}

#: A stream whose span is more than this many times ``samples x median period`` is mostly gaps and
#: is not used (rule 8); it keeps every grid built on it within :data:`pdrkit.bounds.MAX_GRID_PER_SAMPLE`.
MAX_SPAN_PER_COVERED = 16.0

#: Largest magnitude for a stream without a listed range (as build_recording always did).
MAX_ABS_VALUE = 1e9


@dataclass(frozen=True)
class SanitySettings:
    """How damaged timestamps are resolved.

    Parameters
    ----------
    gap_s : float
        Gaps longer than this, s, are reported in the notes.
    split_gap_s : float
        Gaps longer than this, s, cut the stream; the part with most samples is kept.
    jump_back_s : float
        A step back in time longer than this, s, is a clock jump (re-stitched); shorter ones are
        sorted.
    min_repeated_run : int
        Runs of at least this many equal times are spread evenly (a frozen clock); shorter runs
        keep their first sample.
    """

    gap_s: float = 1.0
    split_gap_s: float = 60.0
    jump_back_s: float = 1.0
    min_repeated_run: int = 3

    def __post_init__(self):
        for name in ("gap_s", "split_gap_s", "jump_back_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name!r} must be a positive number of seconds, got {v!r}")
        if self.split_gap_s < self.gap_s:
            raise ValueError("'split_gap_s' must be at least 'gap_s'")
        if int(self.min_repeated_run) < 2:
            raise ValueError(f"'min_repeated_run' must be 2 or more, got {self.min_repeated_run!r}")


@dataclass(frozen=True)
class SanityAction:
    """One thing a sanity check found and did.

    Attributes
    ----------
    stream : str
        Stream name (``gps`` for the fixes, ``file`` for the file itself).
    kind : str
        Samples removed: ``"non-finite time"``, ``"out of range"``, ``"duplicate rows"``,
        ``"outside the main part"``, ``"time spikes"``, ``"same-time samples"``, ``"samples
        dropped"``, ``"rows dropped"``, ``"no position"`` (GPS); samples changed: ``"clock jump back"``, ``"out of
        order"``, ``"repeated times"``, ``"batched samples"``; reported only: ``"gap"``/``"gaps"``; file level: ``"cut
        line"``, ``"damaged member"``.
    count : int
        Samples (or gaps, for ``gap``) concerned.
    t_s : float
        Time of the first concerned sample, s since the recording's origin (nan when unknown).
    detail : str
        What was done, in words (with the longest gap or jump where it matters).
    """

    stream: str
    kind: str
    count: int
    t_s: float = float("nan")
    detail: str = ""

    def render(self) -> str:
        """The note line: ``"<stream>: <count> <kind> (from t_s=<t> s): <detail>"``."""
        at = f" from t_s={self.t_s:.2f} s" if np.isfinite(self.t_s) and abs(self.t_s) < 1e7 else ""
        return f"{self.stream}: {self.count} {self.kind}{at}" + (f": {self.detail}" if self.detail else "")


@dataclass(frozen=True)
class _Cleaned:
    t: np.ndarray
    v: np.ndarray
    actions: tuple = field(default_factory=tuple)


def _range_mask(name: str, v: np.ndarray) -> np.ndarray:
    lo, hi = PHYSICAL_RANGES.get(name, (-MAX_ABS_VALUE, MAX_ABS_VALUE))
    with np.errstate(invalid="ignore"):
        return np.all((v >= lo) & (v <= hi), axis=1)


def _first(t: np.ndarray, bad: np.ndarray) -> float:
    tb = t[bad]
    tb = tb[np.isfinite(tb)]
    return float(tb.min()) if tb.size else float("nan")


def _main_part(ts: np.ndarray, split_gap_s: float) -> tuple[float, float, int]:
    """(start, end, parts) of the part of sorted times ``ts`` with most samples between gaps."""
    cut = np.flatnonzero(np.diff(ts) > split_gap_s)
    starts = np.r_[0, cut + 1]
    ends = np.r_[cut, ts.size - 1]
    k = int(np.argmax(ends - starts))
    return float(ts[starts[k]]), float(ts[ends[k]]), int(starts.size)


def _sorted(t: np.ndarray) -> bool:
    """Whether ``t`` is non-decreasing (then sorting it is a no-op: the fast paths below)."""
    return bool(np.all(t[1:] >= t[:-1]))


def _median_dt(t: np.ndarray) -> float:
    return _median_step(np.diff(t if _sorted(t) else np.sort(t)))


#: Largest fraction of backward steps for which time spikes and clock jumps are looked for; rows
#: more disordered than this (shuffled) are only sorted.
_MAX_DISORDER = 0.05

#: Steps after a jump back that must all be small and forward for it to count as a clock jump.
_SMOOTH_STEPS = 10


def _restitch(t: np.ndarray, jump_back_s: float, dt: float) -> tuple[np.ndarray, int, float, float]:
    """Shift the samples after each step back longer than ``jump_back_s`` to continue the clock."""
    d = np.diff(t)
    jumps = np.flatnonzero(d < -jump_back_s)
    if not jumps.size:
        return t, 0, 0.0, float("nan")
    # A clock jump is followed by a clock that runs on smoothly; shuffled rows are not (sorted).
    smooth = np.r_[0, np.cumsum((d >= 0) & (d <= jump_back_s))]
    after = np.minimum(jumps + 1 + _SMOOTH_STEPS, d.size)
    jumps = jumps[(after > jumps + 1) & (smooth[after] - smooth[jumps + 1] == after - jumps - 1)]
    if not jumps.size:
        return t, 0, 0.0, float("nan")
    shift = np.zeros(t.size)
    shift[jumps + 1] = -d[jumps] + dt
    t = t + np.cumsum(shift)
    return t, int(jumps.size), float(np.max(-d[jumps])), float(t[jumps[0]])


def _spread_runs(t: np.ndarray, min_run: int) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Sorted ``t`` with runs of >= ``min_run`` equal times spread up to the next distinct time.

    Returns the new times, the keep mask (first of shorter runs; all of a spread run), the
    number of samples spread and the time of the first spread run.  Vectorised: O(n).
    """
    new = np.r_[True, np.diff(t) > 0]
    starts = np.flatnonzero(new)
    lengths = np.diff(np.r_[starts, t.size])
    nxt = np.r_[t[starts[1:]], t[-1] + lengths[-1] * _median_dt(t)]
    spread = (lengths >= min_run) & (nxt > t[starts])  # the last run needs a sample period
    if not spread.any():
        return t, new, 0, float("nan")
    run = np.repeat(np.arange(starts.size), lengths)
    pos = np.arange(t.size) - starts[run]
    on = spread[run]
    t = t.copy()
    t[on] = t[on] + (nxt[run] - t[starts[run]])[on] * pos[on] / lengths[run][on]
    keep = new | on
    # Where the gap is too small to hold the run (a few ulps), rounding gives spread times equal to
    # their neighbour's: those are same-time samples after all (the spread times never decrease).
    kept = np.flatnonzero(keep)
    tied = np.diff(t[kept]) <= 0
    if tied.any():
        keep[kept[1:][tied]] = False
    return t, keep, int(lengths[spread].sum()), float(t[starts[np.argmax(spread)]])


#: Rule 6's batched delivery: a step under this fraction of the stream's period, and under
#: ``_BURST_MAX_STEP_S`` (no phone sensor samples faster than 500 Hz: a dense stretch of a stream
#: that is mostly gaps is not a burst), is inside a burst; the rule applies when at least
#: ``_BURST_SHARE`` of the steps are.
_BURST_FRACTION = 0.25
_BURST_MAX_STEP_S = 0.002
_BURST_SHARE = 1.0 / 3.0
#: A run of more short steps than this in a row is a stretch sampled faster, not a burst (12 s at
#: 1 kHz in a 100 Hz stream was re-timed over 32 s).
_BURST_MAX_STEPS = 32
#: Samples per window of the period estimate (a burst shorter than half of it does not move it).
_PERIOD_WINDOW = 64


def _period(t: np.ndarray) -> float:
    """The sample period of sorted ``t``: the median over windows of
    ``_PERIOD_WINDOW`` samples of their mean step (a burst of samples stamped together does not
    move it, as it moves the median step)."""
    m = min(_PERIOD_WINDOW, (t.size - 1) // 2)
    if m < 1:
        return 0.0
    return float(np.median(t[m:] - t[:-m])) / m


def _burst_step(period: float) -> float:
    """Steps under this are inside a burst of a stream of period ``period``, s (rule 6)."""
    return min(_BURST_FRACTION * period, _BURST_MAX_STEP_S)


def _burst_steps(d: np.ndarray, period: float) -> np.ndarray:
    """Which steps ``d`` (of sorted times) are inside a burst of a stream of period ``period``:
    under :func:`_burst_step`, in runs of at most ``_BURST_MAX_STEPS``."""
    short = d < _burst_step(period)
    starts, ends = true_runs(short)
    long = ends - starts > _BURST_MAX_STEPS
    for a, b in zip(starts[long], ends[long]):
        short[a:b] = False
    return short


def _spread_bursts(t: np.ndarray) -> tuple[np.ndarray, int, int, float]:
    """Sorted ``t`` with the bursts of batched delivery spread evenly (rule 6); strictly increasing
    where it is batched (equal times inside a burst are spread with the others).

    Returns the new times (``t`` itself when the stream is not batched), the samples re-timed,
    the number of bursts and the time of the first.  O(n).
    """
    if t.size < 8:
        return t, 0, 0, float("nan")
    period = _period(t)
    inside = _burst_steps(np.diff(t), period)  # none when the period is 0
    if np.count_nonzero(inside) < _BURST_SHARE * inside.size:  # not batched delivery
        return t, 0, 0, float("nan")
    starts = np.flatnonzero(np.r_[True, ~inside])
    lengths = np.diff(np.r_[starts, t.size])
    t0 = t[starts]
    span = np.minimum(np.r_[t0[1:], np.inf] - t0, lengths * period)
    run = np.repeat(np.arange(starts.size), lengths)
    pos = np.arange(t.size) - starts[run]
    new = t0[run] + span[run] * pos / lengths[run]
    burst = lengths > 1
    return new, int(lengths[burst].sum()), int(burst.sum()), float(t0[np.argmax(burst)])


def clean_stream(name: str, t, v, settings: SanitySettings | None = None) -> _Cleaned:
    """Apply rules 1-7 of the module docstring to one stream.

    Parameters
    ----------
    name : str
        Canonical stream name (selects the physical range).
    t : array_like, shape (n,)
        Times, s, on the file's clock, in file order.
    v : array_like, shape (n, k)
        Values in package units.
    settings : SanitySettings, optional

    Returns
    -------
    object with ``t`` (strictly increasing, shape (m,)), ``v`` (m, k) and ``actions`` (tuple of
    :class:`SanityAction`, times still on the file's clock).
    """
    s = settings or SanitySettings()
    t = np.asarray(t, dtype=float).reshape(-1)
    v = np.asarray(v, dtype=float)
    v = v[:, None] if v.ndim == 1 else v
    fast = _clean_in_order(name, t, v, s)
    if fast is not None:
        return fast
    acts = []
    ok_t = np.isfinite(t)
    if not ok_t.all():
        acts.append(SanityAction(name, "non-finite time", int((~ok_t).sum()), float("nan"), "rows dropped"))
    ok_v = _range_mask(name, v)
    bad_v = ok_t & ~ok_v
    if bad_v.any():
        acts.append(SanityAction(name, "out of range", int(bad_v.sum()), _first(t, bad_v),
                                 "values non-finite or outside the physical range, rows dropped"))
    keep = ok_t & ok_v
    t, v = t[keep], v[keep]
    if t.size < 2:
        return _Cleaned(t, v, tuple(acts))
    t, v, acts = _drop_duplicates(name, t, v, acts)
    t, v, acts = _keep_main_part(name, t, v, acts, s)
    # Spikes and clock jumps only mean something in rows that are mostly in time order.
    if t.size >= 2 and np.mean(np.diff(t) < 0) <= _MAX_DISORDER:
        t, v, acts = _drop_spikes(name, t, v, acts, s.jump_back_s)
        t, n_jumps, biggest, t_jump = _restitch(t, s.jump_back_s, _median_dt(t))
    else:
        n_jumps = 0
    if n_jumps:
        acts.append(SanityAction(name, "clock jump back", n_jumps, t_jump,
                                 f"largest {biggest:.3g} s; later samples shifted to continue the clock"))
    back = int(np.sum(np.diff(t) < 0))
    if back:
        order = np.argsort(t, kind="stable")
        acts.append(SanityAction(name, "out of order", back, float("nan"), "samples sorted by time"))
        t, v = t[order], v[order]
    t, n_burst, bursts, t_burst = _spread_bursts(t)
    if n_burst:
        acts.append(SanityAction(name, "batched samples", n_burst, t_burst,
                                 f"{bursts} bursts stamped together on arrival, spread evenly over the period"))
    t, keep, spread, t_spread = _spread_runs(t, s.min_repeated_run)
    if spread:
        acts.append(SanityAction(name, "repeated times", spread, t_spread,
                                 "frozen-clock runs spread evenly to the next time"))
    if not keep.all():
        acts.append(SanityAction(name, "same-time samples", int((~keep).sum()), float(t[~keep][0]),
                                 "samples sharing a time with the one before, dropped"))
        t, v = t[keep], v[keep]
    if t.size > 1:
        d = np.diff(t)
        dt = _median_step(d)
    else:
        d, dt = None, 0.0
    return _gaps_and_span(name, t, v, acts, d, dt, s)


def _median_step(d: np.ndarray) -> float:
    """Median of the positive steps ``d`` of sorted times (0 when there is none)."""
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.0


def _gaps_and_span(name, t, v, acts, d, dt, s) -> _Cleaned:
    """Rules 7 and 8 on strictly increasing times ``t`` with steps ``d`` (None for one sample) and
    median step ``dt``."""
    acts = list(acts)
    if d is not None:
        acts.extend(_gaps(name, t, s.gap_s, d, dt))
    span, covered = (float(t[-1] - t[0]), t.size * dt) if t.size > 1 else (0.0, 0.0)
    if span > s.split_gap_s and span > MAX_SPAN_PER_COVERED * covered:
        acts.append(SanityAction(name, "samples dropped", int(t.size), float(t[0]),
                                 f"the stream's {t.size} samples are spread over {span:.3g} s, mostly gaps "
                                 f"(more than {MAX_SPAN_PER_COVERED:g} times the time they cover): stream not used"))
        t, v = t[:0], v[:0]
    return _Cleaned(t, v, tuple(acts))


def _clean_in_order(name, t, v, s) -> _Cleaned | None:
    """Rules 1-8 for a stream that needs none of rules 1-6, or None when it may need one.

    The usual stream: finite, strictly increasing times with no step over ``split_gap_s`` and every
    value finite and in range.  Rules 1-6 then change nothing (each checks exactly these conditions
    first), so only the gaps and the span are looked at, from one ``diff`` and one median step, and
    the arrays are returned without copies.
    """
    if t.size < 2 or v.shape[0] != t.size or v.size == 0:
        return None
    if not (np.isfinite(t[0]) and np.isfinite(t[-1])):
        return None
    with np.errstate(invalid="ignore"):  # inf - inf inside is nan: the test below fails on it
        d = np.diff(t)
    lo, hi = PHYSICAL_RANGES.get(name, (-MAX_ABS_VALUE, MAX_ABS_VALUE))
    # nan anywhere makes a min or max nan and the comparison False: the full path handles it.
    if not (d.min() > 0 and d.max() <= s.split_gap_s and v.min() >= lo and v.max() <= hi):
        return None
    # batched delivery needs a third of the steps under 2 ms (whatever the period): the full path looks
    if np.count_nonzero(d < _BURST_MAX_STEP_S) >= _BURST_SHARE * d.size:
        return None
    # Own, C-ordered, writable arrays, as the boolean indexing of the full path returns.
    t, v = (x if x.flags.c_contiguous and x.flags.writeable and x.base is None else x.copy() for x in (t, v))
    return _gaps_and_span(name, t, v, [], d, float(np.median(d)), s)


def _repeats(rows: np.ndarray) -> np.ndarray:
    """Which rows of ``rows`` (n, k) repeat an earlier row in every column (nan equal to nan): True
    on each repeat after its first occurrence.  A stable sort of the rows puts repeats side by side
    in their order."""
    order = np.lexsort(rows.T[::-1])
    r = rows[order]
    same = np.all((r[1:] == r[:-1]) | (np.isnan(r[1:]) & np.isnan(r[:-1])), axis=1)
    dup = np.zeros(rows.shape[0], bool)
    dup[order[1:][same]] = True
    return dup


def _drop_duplicates(name, t, v, acts):
    if bool(np.all(t[1:] > t[:-1])):  # strictly increasing times: no two rows are equal
        return t, v, acts
    dup = _repeats(np.column_stack([t, v]))
    if not dup.any():
        return t, v, acts
    acts = acts + [SanityAction(name, "duplicate rows", int(dup.sum()), _first(t, dup), "repeated rows dropped")]
    return t[~dup], v[~dup], acts


def _drop_spikes(name, t, v, acts, jump_s):
    """Drop samples whose time is more than ``jump_s`` from the median of the 5 around them."""
    if t.size < 5 or _sorted(t):  # sorted: the median of 5 around each sample is the sample itself
        return t, v, acts
    pad = np.r_[t[:1], t[:1], t, t[-1:], t[-1:]]
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 5), axis=1)
    bad = np.abs(t - med) > jump_s + 2 * _median_dt(t)
    if not bad.any():
        return t, v, acts
    acts = acts + [SanityAction(name, "time spikes", int(bad.sum()), float(med[bad][0]),
                                "samples whose time is far from their neighbours', dropped")]
    return t[~bad], v[~bad], acts


def _keep_main_part(name, t, v, acts, s):
    lo, hi, parts = _main_part(t if _sorted(t) else np.sort(t), s.split_gap_s)
    if parts == 1:
        return t, v, acts
    m = (t >= lo) & (t <= hi)
    acts = acts + [SanityAction(name, "outside the main part", int((~m).sum()), float("nan"),
                                f"the times fall in {parts} parts separated by gaps over {s.split_gap_s:g} s; "
                                f"kept the largest ({int(m.sum())} samples)")]
    return t[m], v[m], acts


def _gaps(name: str, t: np.ndarray, gap_s: float, d: np.ndarray, dt: float) -> list:
    """Gap actions of strictly increasing times ``t`` with steps ``d`` and median step ``dt``."""
    g = np.flatnonzero((d > gap_s) & (d > 3.0 * dt))
    if not g.size:
        return []
    k = g[np.argmax(d[g])]
    return [SanityAction(name, "gap" if g.size == 1 else "gaps", int(g.size), float(t[g[0]]),
                         f"longest {d[k]:.3g} s; no samples there")]


def main_part_mask(t, settings: SanitySettings | None = None) -> np.ndarray:
    """Which of the times ``t`` (any order) are finite and in the main part (rule 4).

    Parameters
    ----------
    t : array_like, shape (n,)
        Times, s, any clock and order (flattened to 1-D).
    settings : SanitySettings, optional
        ``split_gap_s`` (s) cuts the sorted times into parts.

    Returns
    -------
    ndarray of bool, shape (n,)
        True for finite times inside the part holding the most samples; with fewer than two finite
        times, every finite one.
    """
    s = settings or SanitySettings()
    t = np.asarray(t, dtype=float).reshape(-1)
    ok = np.isfinite(t)
    if ok.sum() < 2:
        return ok
    lo, hi, _ = _main_part(np.sort(t[ok]), s.split_gap_s)
    with np.errstate(invalid="ignore"):
        return ok & (t >= lo) & (t <= hi)


def clean_times(t, settings: SanitySettings | None = None) -> np.ndarray:
    """Finite times of the main part (rule 4) of an auxiliary time list (e.g. for the origin).

    Parameters
    ----------
    t : array_like, shape (n,)
        Times, s, any clock and order (flattened to 1-D).
    settings : SanitySettings, optional
        ``split_gap_s`` (s) cuts the sorted times into parts.

    Returns
    -------
    ndarray, shape (m,)
        The kept times in their input order (not sorted); with fewer than two finite times, the
        finite ones.
    """
    s = settings or SanitySettings()
    t = np.asarray(t, dtype=float).reshape(-1)
    t = t[np.isfinite(t)]
    if t.size < 2:
        return t
    lo, hi, _ = _main_part(np.sort(t), s.split_gap_s)
    return t[(t >= lo) & (t <= hi)]


#: GPS fixes more than this before the sensors' first sample or after their last are not the
#: walk's (a phone's cached last-known location, handed to the app when it starts), s.
GPS_SPAN_MARGIN_S = 5.0


def clean_gps(g: Mapping[str, np.ndarray], span: tuple[float, float] | None = None) -> tuple[dict, tuple]:
    """GPS columns with rows of non-finite time or out-of-range fields dropped, sorted by time.

    Latitude and longitude must be finite, in range and not both 0 (a receiver's "no fix yet"); a
    longitude given as 0..360 is wrapped to -180..180; the other fields, when out of range, are set
    to nan (the fix is kept).  Fixes out of time order are sorted and a fix repeated with every field
    equal is kept once, each noted.  With ``span`` (the sensors' first and last times, on the fixes'
    clock), fixes more than :data:`GPS_SPAN_MARGIN_S` outside it are dropped: before, a cached fix
    from a minute earlier and 5 km away became the origin of every geo-referenced output.  Returns
    the cleaned columns and the actions.

    Fix times more than 1 h from the others (rule 4 with a 3600 s split) are dropped too.

    Parameters
    ----------
    g : mapping of str to array_like, shape (n,) each
        ``"t"`` (fix times, s, on the file's clock), ``"lat_deg"``, ``"lon_deg"`` (degrees) and any
        of ``"alt_m"`` (m), ``"accuracy_m"`` (m), ``"speed_mps"`` (m/s), ``"course_deg"`` (degrees)
        (checked against :data:`GPS_RANGES`); other columns are filtered and sorted with the rows.
    span : (float, float) or None
        The sensors' first and last times, s, on the same clock as ``"t"``.

    Returns
    -------
    columns : dict of str to ndarray, shape (m,) each
        The same keys, float, the kept fixes sorted by time.
    actions : tuple of SanityAction
        What was found and done (stream ``"gps"``), times on the file's clock.
    """
    g = {k: np.asarray(val, dtype=float).reshape(-1) for k, val in g.items()}
    acts = []
    ok = np.isfinite(g["t"])
    if not ok.all():
        acts.append(SanityAction("gps", "non-finite time", int((~ok).sum()), float("nan"), "fixes dropped"))
    for key in ("lat_deg", "lon_deg"):
        lo, hi = GPS_RANGES[key]
        with np.errstate(invalid="ignore"):
            bad = ok & np.isfinite(g[key]) & ~((g[key] >= lo) & (g[key] <= hi))
        if bad.any():
            acts.append(SanityAction("gps", "out of range", int(bad.sum()), _first(g["t"], bad),
                                     f"{key} outside [{lo:g}, {hi:g}], fixes dropped"))
            ok &= ~bad
    nopos = ok & ~(np.isfinite(g["lat_deg"]) & np.isfinite(g["lon_deg"]))
    if nopos.any():
        acts.append(SanityAction("gps", "no position", int(nopos.sum()), _first(g["t"], nopos),
                                 "latitude or longitude not a number, fixes dropped"))
        ok &= ~nopos
    null = ok & (g["lat_deg"] == 0) & (g["lon_deg"] == 0)
    if null.any():  # what receivers and apps write before their first fix
        acts.append(SanityAction("gps", "no position", int(null.sum()), _first(g["t"], null),
                                 "latitude and longitude both 0 (no fix yet), fixes dropped"))
        ok &= ~null
    g = {k: val[ok] for k, val in g.items()}
    back = np.flatnonzero(np.diff(g["t"]) < 0) if len(g["t"]) > 1 else []
    if len(back):  # counted as the stream's are: the steps back in time (one late fix is one)
        acts.append(SanityAction("gps", "out of order", int(len(back)), float(g["t"][back[0] + 1]),
                                 "fixes sorted by time"))
        order = np.argsort(g["t"], kind="stable")
        g = {k: val[order] for k, val in g.items()}
    if len(g["t"]) > 1:
        dup = _repeats(np.column_stack([g[k] for k in sorted(g)]))
        if dup.any():  # the same fix logged twice (an app that writes on every listener call)
            acts.append(SanityAction("gps", "duplicate rows", int(dup.sum()), _first(g["t"], dup),
                                     "fixes repeated with every field equal, repeats dropped"))
            g = {k: val[~dup] for k, val in g.items()}
    lon = g["lon_deg"]
    with np.errstate(invalid="ignore"):
        east = (lon < -180.0) | (lon >= 180.0)  # 0..360, which GPS_RANGES accepts
    if east.any():
        g["lon_deg"] = np.where(east, (lon + 180.0) % 360.0 - 180.0, lon)
    for key, (lo, hi) in GPS_RANGES.items():
        if key in ("lat_deg", "lon_deg") or key not in g:
            continue
        with np.errstate(invalid="ignore"):
            bad = ~np.isnan(g[key]) & ~((g[key] >= lo) & (g[key] <= hi))
        if bad.any():
            g[key] = np.where(bad, np.nan, g[key])
            acts.append(SanityAction("gps", "out of range", int(bad.sum()), _first(g["t"], bad),
                                     f"{key} outside [{lo:g}, {hi:g}], set to nan"))
    if len(g["t"]) > 1:
        lo, hi, parts = _main_part(np.sort(g["t"]), 3600.0)
        m = (g["t"] >= lo) & (g["t"] <= hi)
        if not m.all():
            acts.append(SanityAction("gps", "outside the main part", int((~m).sum()), float("nan"),
                                     "fix times more than 1 h from the others, fixes dropped"))
            g = {k: val[m] for k, val in g.items()}
    if span is not None and len(g["t"]):
        lo, hi = span[0] - GPS_SPAN_MARGIN_S, span[1] + GPS_SPAN_MARGIN_S
        m = (g["t"] >= lo) & (g["t"] <= hi)
        if not m.all():
            acts.append(SanityAction("gps", "outside the sensors' span", int((~m).sum()), _first(g["t"], ~m),
                                     f"fixes more than {GPS_SPAN_MARGIN_S:g} s before the sensors' first sample or "
                                     "after their last (a cached location), dropped"))
            g = {k: val[m] for k, val in g.items()}
    return g, tuple(acts)


def shift_actions(actions, offset_s: float) -> tuple:
    """The actions with their times moved from the file clock to ``t_s`` (``offset_s`` subtracted).

    Parameters
    ----------
    actions : iterable of SanityAction
    offset_s : float
        File-clock time of ``t_s == 0``, s (``Recording.metadata["clock_offset_s"]``).

    Returns
    -------
    tuple of SanityAction
        New actions; nan times stay nan.
    """
    return tuple(replace(a, t_s=a.t_s - offset_s) for a in actions)


def notes(rec) -> list[str]:
    """The rendered sanity actions of a recording (``metadata["sanity"]``), one note each.

    Parameters
    ----------
    rec : Recording

    Returns
    -------
    list of str
        :meth:`SanityAction.render` of each action, in order; empty for an undamaged file.
    """
    return [a.render() for a in rec.metadata.get("sanity", ())]


def reader_notes(rec) -> list[str]:
    """What the reader noted while translating the file (``metadata["notes"]``: rows it dropped,
    tables it left out, clocks it shifted, conventions it assumed), one note each.

    Parameters
    ----------
    rec : Recording

    Returns
    -------
    list of str
        The notes as strings, in order; empty when there are none.
    """
    return [str(n) for n in rec.metadata.get("notes") or ()]


#: Text files checked for a cut last line (by suffix); notes such as README are not data.
_TEXT_SUFFIXES = (".csv", ".txt", ".tsv", ".log")
_NOT_DATA = ("readme", "description", "metadata")


def cut_line(path, strict: bool = True) -> SanityAction | None:
    """A ``cut line`` action when a text data file's last line looks cut, else None.

    Rule: the file (of at least 3 lines) does not end with a newline and, with ``strict`` (for
    formats whose writers always end files with one), that is all; without ``strict`` its last
    line must also have fewer fields (commas, semicolons, tabs or spaces: the separator most
    frequent in the line before) than the line before it, or its last field must be shorter than
    the last field of each of the 20 lines before (phyphox never ends its files with a newline,
    so there a missing newline alone is not damage).  A cut exactly at a line end cannot be
    detected.

    Only the last 8192 bytes are read.

    Parameters
    ----------
    path : str or path-like
        A text data file.
    strict : bool
        A missing final newline alone is a cut.

    Returns
    -------
    SanityAction or None
        Stream ``"file"``, kind ``"cut line"``, count 1; None also when the file cannot be read
        (the reader then says why).
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            fh.seek(max(size - 8192, 0))
            tail = fh.read()
    except OSError:
        return None
    if not tail or tail.endswith((b"\n", b"\r")):
        return None
    lines = tail.decode("utf-8", "replace").splitlines()
    if size > 8192:
        lines = lines[1:]
    if len(lines) < 3:
        return None
    last, before = lines[-1], lines[-21:-1]
    sep = max(",;\t ", key=before[-1].count)
    n_last, n_before = len(last.split(sep)), len(before[-1].split(sep))
    shortest = min(len(x.split(sep)[-1]) for x in before)
    if strict or n_last < n_before or (n_last == n_before and len(last.split(sep)[-1]) < shortest):
        return SanityAction("file", "cut line", 1, float("nan"),
                            f"{p.name}: the last line is cut ({last[-30:]!r}); its values may be wrong")
    return None


def cut_lines(path, strict: bool = True) -> tuple:
    """:func:`cut_line` over a recording file or every text data file under a folder.

    Text data files are ``.csv``, ``.txt``, ``.tsv`` and ``.log`` files whose names do not start
    with ``readme``, ``description`` or ``metadata``.

    Parameters
    ----------
    path : str or path-like
        A recording file, or a folder searched recursively.
    strict : bool
        As in :func:`cut_line`.

    Returns
    -------
    tuple of SanityAction
        One ``cut line`` action per cut file, in sorted path order.
    """
    p = Path(path)
    files = [p] if p.is_file() else sorted(x for x in p.rglob("*") if x.is_file())
    out = []
    for f in files:
        if f.suffix.lower() in _TEXT_SUFFIXES and not f.name.lower().startswith(_NOT_DATA):
            a = cut_line(f, strict)
            if a is not None:
                out.append(a)
    return tuple(out)


def rows_dropped(stream: str, count: int, why: str) -> SanityAction:
    """The action a reader records for rows it could not use (``why``: e.g. "unreadable time").

    Parameters
    ----------
    stream : str
        Stream name (e.g. ``"accelerometer"``).
    count : int
        Rows dropped.
    why : str
        The action's ``detail``.

    Returns
    -------
    SanityAction
        Kind ``"rows dropped"``, time unknown (nan).
    """
    return SanityAction(stream, "rows dropped", int(count), float("nan"), why)


def unreadable_entries(path) -> tuple:
    """``unreadable file`` actions for the entries of a recording folder that look like data files
    but cannot be read: broken symbolic links, and folders named like ``*.csv``/``*.txt``.

    Parameters
    ----------
    path : str or path-like
        The recording's path; searched recursively when it is a folder.

    Returns
    -------
    tuple of SanityAction
        Stream ``"file"``, kind ``"unreadable file"``, in sorted path order; empty when ``path``
        is not a folder.
    """
    p = Path(path)
    if not p.is_dir():
        return ()
    out = []
    for x in sorted(p.rglob("*")):
        if x.is_symlink() and not x.exists():
            out.append(SanityAction("file", "unreadable file", 1, detail=f"{x.name}: a broken link, not read"))
        elif x.is_dir() and x.suffix.lower() in _TEXT_SUFFIXES:
            out.append(SanityAction("file", "unreadable file", 1, detail=f"{x.name}: a folder, not a file, not read"))
    return tuple(out)
