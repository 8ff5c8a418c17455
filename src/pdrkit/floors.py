"""Height change and floor from the barometer.

A walker's height changes fast on stairs (0.1-0.5 m/s vertically) and in lifts (0.5-3 m/s), while
the weather moves the pressure of a still barometer by at most about 1 hPa an hour (8 m/h, under
0.003 m/s) and air handling and doors make jumps of a few pascals that do not last. So a floor
change is a *fast and large* height change: the vertical speed of the smoothed barometric height
stays above :attr:`FloorSettings.min_speed_mps` (runs of one sign a landing's pause apart are one
change), and the height between the level stretches before and after it is at least half a storey
(:attr:`FloorSettings.floor_height_m`). Everything slower is drift and is removed from ``up_m``;
smaller excursions are noise and are ignored. The number of floors of a change is its height divided
by the storey height, rounded; within a change the floor switches when the walker is half way. A
change walked with steps is ``stairs``, one ridden standing (fewer than one step a second) is
``lift`` (an escalator ridden standing is reported as a lift).

Bad samples never fail: non-finite values, values outside the physical range of air pressure where
people live (:data:`PRESSURE_RANGE_PA`), isolated spikes, and gaps are noted and left out; a
change inside a gap longer than :attr:`FloorSettings.max_gap_s` cannot be timed and is not counted.

Height from pressure: ``h = -H ln(p / p0)`` with the scale height ``H = R T / (M g)`` of the
standard atmosphere at 15 degC (8434 m); a 10 degC error in the air temperature changes heights by
3.5 %, a tenth of a floor over three floors.

Floors are relative to the start floor (``reference = "relative"``), or absolute when the recording
gives the floor at some instant (``Recording.metadata["start_floor"]``, or the first reference
landmark with a floor: the start position given by the IPIN competitions in GetSensorData ``POSI``
lines).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arrays import true_runs
from .errors import PdrkitError

__all__ = [
    "FloorSettings",
    "FloorChange",
    "FloorEstimate",
    "PRESSURE_RANGE_PA",
    "SCALE_HEIGHT_M",
    "clean_pressure",
    "pressure_to_height",
    "estimate_floors",
    "floors_of_recording",
    "known_floor",
]

#: Air pressure where people walk (Dead Sea shore 106.7 kPa ... 5,100 m, the highest towns, 53 kPa),
#: with margin: samples outside are nonsense.
PRESSURE_RANGE_PA = (50_000.0, 110_000.0)
#: Scale height R T / (M g) of dry air at 15 degC (288.15 K): 287.05 * 288.15 / 9.80665, m.
SCALE_HEIGHT_M = 287.05 * 288.15 / 9.80665


@dataclass(frozen=True)
class FloorSettings:
    """Floor-change detection.

    Parameters
    ----------
    floor_height_m : float
        Storey height, m.  Building codes and practice put it at 2.5-4 m (the IPIN 2023 museum's
        measure 2.6 and 3.4 m); a change needs at least half of it.  Default 3.0 m.
    min_speed_mps : float
        Vertical speed above which the height is changing, m/s: below the slowest stairs (a
        0.15 m riser every 1.2 s, 0.12 m/s) and far above the weather (< 0.003 m/s).
    smoothing_s : float
        Window of the moving median against sensor noise (0.1-0.3 m per sample), s.
    speed_window_s : float
        Span of the central difference giving the vertical speed, s.
    merge_gap_s : float
        Runs of one sign this close are one change (a landing between two flights), s.
    level_s : float
        Length of the level stretch before and after a change whose median heights give its
        height, s.
    max_gap_s : float
        Gaps between pressure samples longer than this are noted; a change inside one is not
        counted, s.
    spike_pa : float
        A sample further than this from the moving median of its neighbours is a spike, Pa
        (30 Pa is 2.5 m: no walker or lift moves that much within the median window and back).
    burst_window_s : float
        Window of the burst test, s: a sample further than ``spike_pa`` plus a lift's climb at
        ``max_lift_speed_mps`` over half this window from the window's median (of 1 s medians) is a
        burst (a barometer glitch of a few seconds, which the spike test's few neighbours miss).  A
        height that only rises or only falls is its window's median wherever it is, so stairs and
        lifts are never bursts; a walker who goes up and comes back within half the window cannot
        move further than the climb allowed.
    max_lift_speed_mps : float
        The fastest vertical speed the burst test allows, m/s (office lifts 1-2.5 m/s, fast ones up
        to about 5 m/s).
    """

    floor_height_m: float = 3.0
    min_speed_mps: float = 0.05
    smoothing_s: float = 2.0
    speed_window_s: float = 4.0
    merge_gap_s: float = 10.0
    level_s: float = 3.0
    max_gap_s: float = 5.0
    spike_pa: float = 30.0
    burst_window_s: float = 20.0
    max_lift_speed_mps: float = 5.0

    def __post_init__(self) -> None:
        for name in ("floor_height_m", "min_speed_mps", "smoothing_s", "speed_window_s", "level_s",
                     "max_gap_s", "spike_pa", "burst_window_s", "max_lift_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise PdrkitError(f"FloorSettings: '{name}' must be a positive number, got {v!r}")
        if not (np.isfinite(self.merge_gap_s) and self.merge_gap_s >= 0):
            raise PdrkitError(f"FloorSettings: 'merge_gap_s' must be >= 0, got {self.merge_gap_s!r}")


@dataclass(frozen=True)
class FloorChange:
    """One floor change: ``floors`` storeys (positive up) between ``t_start_s`` and ``t_end_s``,
    a height change of ``up_m`` metres, walked (``"stairs"``) or ridden (``"lift"``)."""

    t_start_s: float
    t_end_s: float
    up_m: float
    floors: int
    kind: str

    def to_dict(self) -> dict:
        return {"t_start_s": round(self.t_start_s, 3), "t_end_s": round(self.t_end_s, 3),
                "up_m": round(self.up_m, 3), "floors": int(self.floors), "kind": self.kind}


@dataclass(frozen=True)
class FloorEstimate:
    """Height and floor over a recording.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Uniform time grid, seconds since the recording's first sample.
    up_m : ndarray, shape (n,)
        Height above the start, m, with slow drift (weather) removed: it moves only during changes.
    floor : ndarray of int, shape (n,)
        Floor at each time: relative to the start floor (0), or absolute (see ``reference``).
    changes : tuple of FloorChange
    reference : str
        ``"relative"`` (start floor = 0) or ``"absolute"`` (``start_floor`` known).
    start_floor : int
        Floor at ``t_s[0]`` (0 when relative).
    notes : tuple of str
        Data problems found and what was done about them.
    """

    t_s: np.ndarray
    up_m: np.ndarray
    floor: np.ndarray
    changes: tuple = ()
    reference: str = "relative"
    start_floor: int = 0
    notes: tuple = field(default_factory=tuple)
    settings: FloorSettings = field(default_factory=FloorSettings)

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """``(up_m, floor)`` at times ``t_s`` (shape (m,)); times outside hold the end values.

        Parameters
        ----------
        t_s : array_like, shape (m,) or scalar
            Query times, s since the recording's first sample (flattened to 1-D).

        Returns
        -------
        up_m : ndarray, shape (m,)
            Height above the start, m, linearly interpolated on the grid.
        floor : ndarray of int, shape (m,)
            Floor at the last grid time at or before each query (at the first for earlier queries).
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        up = np.interp(t, self.t_s, self.up_m)
        idx = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, self.t_s.size - 1)
        return up, self.floor[idx].astype(int)

    def with_known_floor(self, t_s: float, floor: int) -> "FloorEstimate":
        """The same estimate made absolute: the floor at time ``t_s`` is ``floor``.

        Parameters
        ----------
        t_s : float
            Time at which the floor is known, s since the recording's first sample (outside the
            grid, the floor at the nearer end is used).
        floor : int
            The absolute floor there (rounded to a whole number).

        Returns
        -------
        FloorEstimate
            A new estimate, ``reference`` ``"absolute"``, with ``floor`` and ``start_floor`` shifted
            to match; heights, changes, notes and settings unchanged.
        """
        _, rel = self.at([t_s])
        start = int(round(floor)) - (int(rel[0]) - self.start_floor)
        return FloorEstimate(self.t_s, self.up_m, self.floor - self.start_floor + start, self.changes,
                             "absolute", start, self.notes, self.settings)

    def summary(self) -> dict:
        """The ``floors`` entry of ``summary.json``."""
        return {
            "reference": self.reference,
            "start_floor": int(self.start_floor),
            "end_floor": int(self.floor[-1]),
            "floors_visited": sorted({int(f) for f in np.unique(self.floor)}),
            "up_range_m": [round(float(self.up_m.min()), 3), round(float(self.up_m.max()), 3)],
            "changes": [c.to_dict() for c in self.changes],
            "floor_height_m": self.settings.floor_height_m,
        }


def pressure_to_height(p_pa, p0_pa: float | None = None) -> np.ndarray:
    """Height above the level of pressure ``p0_pa`` (default: the first sample), m.

    ``-H ln(p / p0)`` with :data:`SCALE_HEIGHT_M`; ``p_pa`` shape (n,), Pa.

    Parameters
    ----------
    p_pa : array_like, shape (n,)
        Pressure, Pa (flattened to 1-D).
    p0_pa : float or None
        Reference pressure, Pa; default the first sample (101 325 Pa when there is none).

    Returns
    -------
    ndarray, shape (n,)
        Height above the reference level, m (positive where the pressure is lower).
    """
    p = np.asarray(p_pa, dtype=float).reshape(-1)
    if p0_pa is None:
        p0_pa = p[0] if p.size else 101_325.0
    return -SCALE_HEIGHT_M * np.log(p / p0_pa)


def clean_pressure(t_s, p_pa, *, settings: FloorSettings | None = None):
    """Drop non-finite, out-of-range and spike samples; find gaps.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s, non-decreasing.
    p_pa : array_like, shape (n,) or (n, 1)
        Pressure, Pa.

    Returns
    -------
    t_s, p_pa : ndarray, shape (m,)
        The samples kept.
    notes : list of str
        What was dropped, and the gaps longer than ``settings.max_gap_s``.
    """
    s = settings or FloorSettings()
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(p_pa, dtype=float).reshape(-1)
    if t.size != p.size:
        raise PdrkitError(f"clean_pressure: 't_s' and 'p_pa' must have the same length; got {t.size} and {p.size}")
    notes = []
    ok = np.isfinite(t) & np.isfinite(p)
    if (~ok).any():
        notes.append(f"pressure: {int((~ok).sum())} non-finite samples ignored")
    lo, hi = PRESSURE_RANGE_PA
    bad = ok & ((p < lo) | (p > hi))
    if bad.any():
        notes.append(f"pressure: {int(bad.sum())} samples outside {lo / 1e3:.0f}-{hi / 1e3:.0f} kPa ignored (nonsense values)")
    ok &= ~bad
    t, p = t[ok], p[ok]
    spikes = _spikes(t, p, s)
    if spikes.any():
        notes.append(f"pressure: {int(spikes.sum())} spike samples (more than {s.spike_pa:g} Pa off their "
                     f"neighbours' median) ignored")
        t, p = t[~spikes], p[~spikes]
    bursts, limit = _bursts(t, p, s)
    if bursts.any():
        notes.append(f"pressure: {int(bursts.sum())} samples in {true_runs(bursts)[0].size} burst(s) more than "
                     f"{limit:.0f} Pa off the median of the {s.burst_window_s:g} s around them (faster than a lift "
                     "there and back: a barometer glitch) ignored")
        t, p = t[~bursts], p[~bursts]
    if t.size >= 2:
        dt = np.diff(t)
        gaps = dt > s.max_gap_s
        if gaps.any():
            notes.append(f"pressure: {int(gaps.sum())} gaps longer than {s.max_gap_s:g} s (longest {dt.max():.1f} s); "
                         "a floor change inside one is not counted")
    return t, p, notes


#: At most this many samples either side enter the spike median (keeps a 100 Hz hour cheap; longer
#: bursts are left to the moving median of the height).
_SPIKE_HALF_MAX = 3


def _spikes(t: np.ndarray, p: np.ndarray, s: FloorSettings) -> np.ndarray:
    """Samples more than ``spike_pa`` from the median of their neighbours (within ``smoothing_s``,
    at most ``_SPIKE_HALF_MAX`` samples either side)."""
    if t.size < 3:
        return np.zeros(t.size, bool)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    half = int(np.clip(round(s.smoothing_s / max(dt, 1e-3) / 2), 1, _SPIKE_HALF_MAX))
    med = _moving_median(p, half)
    return np.abs(p - med) > s.spike_pa


#: Pressure change per metre of height near the ground, Pa/m (air density 1.2 kg/m^3 times g).
_PA_PER_M = 11.8
#: Bins of the burst test's medians, s.
_BURST_BIN_S = 1.0


def _bursts(t: np.ndarray, p: np.ndarray, s: FloorSettings) -> tuple[np.ndarray, float]:
    """Samples of sorted ``t`` further from the median of the ``burst_window_s`` around them than a
    lift can climb over half of it (``FloorSettings.burst_window_s``), and that limit, Pa."""
    limit = s.spike_pa + _PA_PER_M * s.max_lift_speed_mps * s.burst_window_s / 2
    if t.size < 3:
        return np.zeros(t.size, bool), limit
    b = np.floor((t - t[0]) / _BURST_BIN_S).astype(np.int64)
    order = np.lexsort((p, b))  # by bin, then by pressure within the bin
    starts = np.flatnonzero(np.r_[True, np.diff(b[order]) > 0])
    counts = np.diff(np.r_[starts, t.size])
    med_bins = p[order][starts + (counts - 1) // 2]  # the lower median of each 1 s bin
    t_bins = (b[order][starts] + 0.5) * _BURST_BIN_S + t[0]
    half = max(1, int(round(s.burst_window_s / 2 / _BURST_BIN_S)))
    base = _moving_median(med_bins, half)
    return np.abs(p - np.interp(t, t_bins, base)) > limit, limit


def _moving_median(x: np.ndarray, half: int) -> np.ndarray:
    """Centred moving median over ``2 half + 1`` samples, the ends padded by repeating the edge."""
    if x.size == 0 or half < 1:
        return x.copy()
    pad = np.pad(x, half, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=1)


#: Spacing of the grid the height is resampled onto, s (barometers: 1-100 Hz; floors need ~1 Hz).
GRID_S = 0.1


def _grid_height(t: np.ndarray, h: np.ndarray, s: FloorSettings):
    """Height on a uniform :data:`GRID_S` grid: bin means, empty bins interpolated, then a moving
    median of ``smoothing_s``; also the mask of grid points inside a gap."""
    n = int(np.floor((t[-1] - t[0]) / GRID_S)) + 1
    tg = t[0] + GRID_S * np.arange(n)
    b = np.clip(np.round((t - t[0]) / GRID_S).astype(np.int64), 0, n - 1)
    cnt = np.bincount(b, minlength=n)
    tot = np.bincount(b, weights=h, minlength=n)
    have = cnt > 0
    hg = np.interp(tg, tg[have], tot[have] / cnt[have])
    raw_dt = max(float(np.median(np.diff(t))), GRID_S) if t.size > 1 else GRID_S
    half = max(1, int(round(max(s.smoothing_s, 2 * raw_dt) / GRID_S / 2)))
    hg = _moving_median(hg, half)
    if t.size < 2:
        return tg, hg, np.zeros(n, bool)
    j = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, t.size - 2)
    in_gap = (np.diff(t)[j] > s.max_gap_s) & (tg > t[j]) & (tg < t[j + 1])
    return tg, hg, in_gap


def _vertical_speed(h: np.ndarray, s: FloorSettings) -> np.ndarray:
    """Central difference of ``h`` over ``speed_window_s``, m/s (one-sided at the ends)."""
    k = max(1, int(round(s.speed_window_s / GRID_S / 2)))
    n = h.size
    i = np.arange(n)
    lo, hi = np.clip(i - k, 0, n - 1), np.clip(i + k, 0, n - 1)
    span = np.maximum(hi - lo, 1) * GRID_S
    return (h[hi] - h[lo]) / span


def _candidate_runs(v: np.ndarray, in_gap: np.ndarray, s: FloorSettings) -> list[tuple[int, int, int]]:
    """Runs ``(start, end, sign)`` of vertical speed above ``min_speed_mps``, one sign, merged across
    pauses shorter than ``merge_gap_s``; runs touching a gap are dropped."""
    out = []
    for sign in (1, -1):
        starts, ends = true_runs(sign * v > s.min_speed_mps)
        merged = []
        for a, b in zip(starts, ends):
            if merged and (a - merged[-1][1]) * GRID_S <= s.merge_gap_s and not np.any(-sign * v[merged[-1][1]:a] > s.min_speed_mps):
                merged[-1][1] = b
            else:
                merged.append([a, b])
        out += [(a, b, sign) for a, b in merged if not in_gap[max(a - 1, 0):b + 1].any()]
    return sorted(out)


def estimate_floors(t_s, p_pa, *, step_t_s=None, settings: FloorSettings | None = None) -> FloorEstimate:
    """Floor changes and height from a barometer.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, seconds since the recording's first sample.
    p_pa : array_like, shape (n,) or (n, 1)
        Pressure, Pa.  Bad samples are noted and left out (:func:`clean_pressure`).
    step_t_s : array_like, optional
        Times of detected steps, s: a change with steps through it is ``stairs``, else ``lift``.
    settings : FloorSettings, optional

    Returns
    -------
    FloorEstimate
        Relative to the start floor.  Raises PdrkitError only when fewer than two usable samples
        remain (the caller notes and skips).
    """
    s = settings or FloorSettings()
    t, p, notes = clean_pressure(t_s, p_pa, settings=s)
    if t.size < 2 or t[-1] - t[0] < GRID_S:
        why = "; ".join(n.removeprefix("pressure: ") for n in notes)
        raise PdrkitError(f"pressure: {t.size} usable samples, not enough for floors" + (f" ({why}; 'p_pa' is in Pa)" if why else ""))
    tg, hg, in_gap = _grid_height(t, pressure_to_height(p, float(np.median(p[: max(1, min(p.size, 10))]))), s)
    v = _vertical_speed(hg, s)
    k_level = max(1, int(round(s.level_s / GRID_S)))
    steps = None if step_t_s is None else np.sort(np.asarray(step_t_s, dtype=float).reshape(-1))
    changes, spans = [], []
    for a, b, _sign in _candidate_runs(v, in_gap, s):
        before = np.median(hg[max(0, a - k_level):a + 1])
        after = np.median(hg[b - 1:min(hg.size, b + k_level)])
        dh = float(after - before)
        nfl = int(np.round(dh / s.floor_height_m))
        if nfl == 0:
            continue
        t0, t1 = float(tg[a]), float(tg[b - 1])
        changes.append(FloorChange(t0, t1, dh, nfl, _kind(steps, t0, t1)))
        spans.append((a, b))
    up, floor = _profiles(hg, spans, changes)
    return FloorEstimate(tg, up, floor, tuple(changes), "relative", 0, tuple(notes), s)


def _kind(steps, t0: float, t1: float) -> str:
    """``stairs`` when steps come at least one a second through the change (people climb stairs at
    1.2-2 steps/s), else ``lift``; ``unknown`` without steps."""
    if steps is None:
        return "unknown"
    n = np.searchsorted(steps, t1) - np.searchsorted(steps, t0)
    return "stairs" if n >= max(t1 - t0, 1.0) else "lift"


def _profiles(hg: np.ndarray, spans, changes):
    """Height (moving only inside changes) and floor (switching half way through each change)."""
    dh = np.diff(hg, prepend=hg[0])
    inside = np.zeros(hg.size, bool)
    for a, b in spans:
        inside[a:b] = True
    up = np.cumsum(np.where(inside, dh, 0.0))
    floor = np.zeros(hg.size, int)
    level = 0
    for (a, b), c in zip(spans, changes):
        storey = c.up_m / c.floors
        within = np.clip(np.round((up[a:b] - up[a]) / storey), min(0, c.floors), max(0, c.floors))
        floor[a:b] = level + within.astype(int)
        level += c.floors
        floor[b:] = level
    return up, floor


def known_floor(rec) -> tuple[float, int] | None:
    """``(t_s, floor)`` where the recording itself gives the floor: ``metadata["start_floor"]`` (at
    ``t_s = 0``) or the first reference landmark with a finite floor (GetSensorData ``POSI``: the
    competition gives the start position); None otherwise.

    Parameters
    ----------
    rec : Recording
        Its ``metadata`` and ``reference`` are read; a ``metadata["start_floor"]`` wins over the
        landmarks.

    Returns
    -------
    (float, int) or None
        Time, s since the recording's first sample, and floor (rounded to a whole number).
    """
    f = rec.metadata.get("start_floor") if isinstance(rec.metadata, dict) else None
    if f is not None and np.isfinite(f):
        return 0.0, int(round(f))
    lm = rec.reference.get("landmarks") if isinstance(rec.reference, dict) else None
    if lm is not None and "floor" in getattr(lm, "columns", ()) and len(lm):
        ok = np.isfinite(lm["floor"].to_numpy(float)) & np.isfinite(lm["t_s"].to_numpy(float))
        if ok.any():
            i = int(np.flatnonzero(ok)[0])
            return float(lm["t_s"].iloc[i]), int(round(float(lm["floor"].iloc[i])))
    return None


def floors_of_recording(rec, *, step_t_s=None, settings: FloorSettings | None = None):
    """Floors of a recording's ``pressure`` stream: ``(FloorEstimate or None, notes)``.

    None when there is no barometer (no note: most recordings have none), or, with a note saying
    why, too little usable pressure; absolute floors when :func:`known_floor` finds one.  Never
    raises on bad pressure data.

    The known floor is used only when its time lies within the barometer's span (give or take
    ``settings.max_gap_s``); otherwise the floors stay relative, with a note.

    Parameters
    ----------
    rec : Recording
    step_t_s : array_like, shape (k,), optional
        Times of detected steps, s, as in :func:`estimate_floors` (stairs or lift).
    settings : FloorSettings, optional

    Returns
    -------
    estimate : FloorEstimate or None
        None when there is no (non-empty) ``pressure`` stream or :func:`estimate_floors` could not
        use it.
    notes : list of str
        The estimate's notes and what was decided; empty when there is no ``pressure`` stream.
    """
    stream = rec.get("pressure")
    if stream is None or len(stream) == 0:
        return None, []
    try:
        est = estimate_floors(stream.t_s, stream.values[:, 0], step_t_s=step_t_s, settings=settings)
    except PdrkitError as e:
        _, _, notes = clean_pressure(stream.t_s, stream.values[:, 0], settings=settings)
        return None, notes + [f"floors: skipped, {e}"]
    known = known_floor(rec)
    notes = list(est.notes)
    if known is not None:
        t0, t1, tol = float(est.t_s[0]), float(est.t_s[-1]), est.settings.max_gap_s
        if t0 - tol <= known[0] <= t1 + tol:
            est = est.with_known_floor(*known)
        else:  # the floor there is the barometer's first or last level, not a measured one
            notes.append(f"floors: relative; the recording gives floor {known[1]} at {known[0]:.1f} s, outside "
                         f"the barometer's span ({t0:.1f}-{t1:.1f} s)")
    return est, notes
