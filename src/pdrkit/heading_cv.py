"""Leave-one-route-out cross-validation of the heading settings on the IPIN 2023 dev loops.

The dev loops (``getsensordata/ipin2023``) are grouped into routes by their trial number
(``TrainingTrial04_repetition02`` is route 04).  Each candidate :class:`~pdrkit.heading.HeadingSettings`
is run on every loop and scored by the 75th percentile of the landmark error, as is and after the best
rigid 2-D alignment, of the fused track; the gyroscope-only and orientation-only tracks of the same
run are scored beside it.  For each route, the candidate with the smallest median score over the
**other** routes' loops is chosen and the route is scored with it: those held-out numbers are what a
route never seen would get.  The score of a candidate is the mean over the training loops of the
mean of each loop's as-is and aligned errors (both are targets of issue 12).  (A median over the
10-14 training loops was tried first: it jumps with single loops, and its held-out result was
worse, 4.62 m as is and 2.76 m aligned on an earlier version of the grid; the mean is what is used.)

Steps and step lengths come from one default run per loop (they do not depend on the heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import PdrkitError
from .evaluation import WORSE_THAN_GYRO_M, find_recordings, load_truth, on_recording_clock, truth_waypoints, waypoint_metrics
from .evaluation import route_of as evaluation_route_of
from .heading import HeadingSettings, estimate_heading
from .io import read
from .pipeline import run
from .path import track_from_heading
from .heading.rts import HeadingSmootherSettings
from .heading.smoother import SmootherSettings

__all__ = ["candidate_settings", "route_of", "LoopScore", "score_loop", "cross_validate", "cv_markdown"]

#: The folder of the dev loops below a corpus root.
DEV_FOLDER = "getsensordata/ipin2023"
_SOURCES = ("fused", "gyroscope", "orientation")


def route_of(path) -> str:
    """Route (trial number, e.g. ``"04"``) of an IPIN 2023 loop file name.

    Parameters
    ----------
    path : str or path-like
        The loop's file; its name must hold ``Trial<NN>_repetition<MM>``.

    Returns
    -------
    str
        The trial number, as written (:func:`pdrkit.evaluation.route_of`).

    Raises
    ------
    PdrkitError
        The name holds no such pattern.
    """
    route = evaluation_route_of(path)
    if route is None:
        raise PdrkitError(f"{path}: not an IPIN 2023 'Trial<NN>_repetition<MM>' file name")
    return route


def _candidate(turn_deg=2.0, corr=1.0, ori=None, gate_deg=5.0, bd=False, scale=False, offset=False, rigid_s=math.inf,
               bias_walk_deg=None):
    """(name, HeadingSettings) of one smoother candidate; ``ori``: None (not fused) or the north weight;
    ``rigid_s``: the window of the compass spread about the gyroscope's rigid shape (inf: off);
    ``bias_walk_deg``: the yaw-bias random walk, deg/s per minute (None: ``SmootherSettings``' default)."""
    walk = {} if bias_walk_deg is None else {"bias_walk_rad2ps3": math.radians(bias_walk_deg) ** 2 / 60.0}
    noise = SmootherSettings(turn_noise_rad2prad=math.radians(turn_deg) ** 2, **walk)
    sm = HeadingSmootherSettings(
        noise=noise, compass_correlation_s=corr,
        use_orientation=ori is not None, orientation_north_weight=0.0 if ori is None else ori,
        field_gate_rad=math.radians(gate_deg), building_directions=bd, gyro_scale_correction=scale,
        use_offset_fit=offset, rigid_spread_window_s=rigid_s)
    name = " ".join(x for x in (
        f"rts t{turn_deg:g} c{corr:g}", "" if ori is None else f"ori{ori:g}",
        f"gate{gate_deg:g}" if math.isfinite(gate_deg) else "nogate", "bd" if bd else "", "scale" if scale else "", "offset" if offset else "",
        f"rigid{rigid_s:g}" if math.isfinite(rigid_s) else "",
        "" if bias_walk_deg is None else f"bw{bias_walk_deg:g}") if x)
    return name, replace(HeadingSettings(), smoother=sm)


def candidate_settings() -> dict:
    """Name -> HeadingSettings: the causal filter (the estimator before issue 12) and a grid of smoother settings.

    Full grid over turn noise (1, 2, 4 deg)^2 per rad turned, compass correlation 1 or 5 s, the phone's
    orientation (not fused; fused with north from the compass; fused with north halfway) and the
    building-direction prior (off, on), with the quasi-static field gate at 5 deg; at the middle
    noise, the gate off and the gyroscope scale correction; and the smoother around the estimator's
    compass-gyroscope offset spline (``offset``) over the same noise and correlation grid; and, over the
    same noise and correlation grid, the compass variance floored per 120 or 300 s at its spread about
    the gyroscope's rigid shape (``rigid``); and, at turn noise 1, correlation 5 s and the 300 s floor,
    the yaw-bias random walk at 0.2 and 1 deg/s per minute on either side of the default 0.5 (``bw``).
    """
    out = {"filter": replace(HeadingSettings(), smoother=None)}
    for turn_deg in (1.0, 2.0, 4.0):
        for corr in (1.0, 5.0):
            for ori in (None, 0.0, 0.5):
                for bd in (False, True):
                    name, st = _candidate(turn_deg, corr, ori, 5.0, bd)
                    out[name] = st
    for ori in (None, 0.0):
        for gate, scale in ((math.inf, False), (5.0, True)):
            name, st = _candidate(2.0, 1.0, ori, gate, False, scale)
            out[name] = st
        for turn_deg in (1.0, 2.0, 4.0):
            for corr in (1.0, 5.0):
                name, st = _candidate(turn_deg, corr, ori, 5.0, offset=True)
                out[name] = st
    for turn_deg in (1.0, 2.0, 4.0):
        for corr in (1.0, 5.0):
            for rigid_s in (120.0, 300.0):
                name, st = _candidate(turn_deg, corr, None, 5.0, rigid_s=rigid_s)
                out[name] = st
    for bias_walk_deg in (0.2, 1.0):
        name, st = _candidate(1.0, 5.0, None, 5.0, rigid_s=300.0, bias_walk_deg=bias_walk_deg)
        out[name] = st
    return out


@dataclass(frozen=True)
class LoopScore:
    """Landmark 75th-percentile errors of one loop under one candidate, metres (NaN: undefined)."""

    path: str
    route: str
    candidate: str
    fused_p75_m: float
    fused_aligned_p75_m: float
    gyroscope_aligned_p75_m: float
    orientation_p75_m: float
    orientation_aligned_p75_m: float


def _p75(res, heading, series, wp):
    t, h = heading.t_s, series
    keep = res.steps.t_s > wp.t_s[0]
    lengths = res.lengths_m[res.default_method][keep]
    tr = track_from_heading(res.steps.t_s[keep], lengths, t, h, t0_s=float(wp.t_s[0]), origin_en_m=wp.en_m[0],
                            sampling="interval_mean")
    out, _ = waypoint_metrics(tr, wp, heading_reference=heading.reference)
    return float(out.get("pos_p75_m", math.nan)), float(out["aligned_p75_m"])


def score_loop(path, rec, res, wp, candidates: dict) -> list:
    """LoopScore of every candidate on one loop (``res``: a pipeline run giving the steps).

    The heading is estimated once per candidate (the magnetometer self-calibration of the first is
    reused by the others); the tracks start at the first waypoint, with the steps after it.

    Parameters
    ----------
    path : str or path-like
        The loop's path (its name gives the route, :func:`route_of`).
    rec : Recording
        The loop's recording.
    res : RunResult
        :func:`pdrkit.run` of ``rec``: its steps and default-method step lengths are used.
    wp : Waypoints
        The landmarks, on the recording's clock
        (:func:`pdrkit.evaluation.on_recording_clock`).
    candidates : dict of str to HeadingSettings

    Returns
    -------
    list of LoopScore
        One per candidate, in the order of ``candidates``; errors in metres.

    Raises
    ------
    PdrkitError
        ``path`` is not an IPIN 2023 loop name.
    """
    rows = []
    cal = None  # the magnetometer self-calibration does not depend on the candidate: fit it once
    for name, settings in candidates.items():
        h = estimate_heading(rec, settings=settings, mag_calibration=cal)
        cal = h.mag_calibration if cal is None else cal
        f = _p75(res, h, h.fused_rad, wp)
        g = _p75(res, h, h.gyroscope_rad, wp) if h.gyroscope_rad is not None else (math.nan, math.nan)
        o = _p75(res, h, h.orientation_rad, wp) if h.orientation_rad is not None else (math.nan, math.nan)
        rows.append(LoopScore(str(path), route_of(path), name, f[0], f[1], g[1], o[0], o[1]))
    return rows


def dev_loops(corpus_dir) -> list:
    """CorpusEntry of every IPIN 2023 dev loop below ``corpus_dir``.

    Parameters
    ----------
    corpus_dir : str or path-like
        The corpus root; the loops are the recordings under :data:`DEV_FOLDER`.

    Returns
    -------
    list of CorpusEntry
        Sorted by relative path; possibly empty.

    Raises
    ------
    PdrkitError
        ``corpus_dir`` is not a folder.
    """
    return [e for e in find_recordings(corpus_dir) if e.rel.startswith(DEV_FOLDER + "/")]


def score_corpus(corpus_dir, candidates: dict | None = None, *, progress=None) -> list:
    """LoopScore rows for every dev loop and candidate.

    Parameters
    ----------
    corpus_dir : str or path-like
        The corpus root.
    candidates : dict of str to HeadingSettings, optional
        Default :func:`candidate_settings`.
    progress : callable, optional
        Called with a ``"<i>/<n> <loop>"`` line after each loop.

    Returns
    -------
    list of LoopScore
        Loop by loop, the candidates in order.

    Raises
    ------
    PdrkitError
        No dev loop below ``corpus_dir`` (or it is not a folder), or a loop or its truth cannot be
        read.
    """
    candidates = candidate_settings() if candidates is None else candidates
    rows = []
    loops = dev_loops(corpus_dir)
    if not loops:
        raise PdrkitError(f"{corpus_dir}: no IPIN 2023 dev loops below {DEV_FOLDER}")
    for i, e in enumerate(loops):
        rec = read(e.recording)
        res = run(rec)
        wp = on_recording_clock(truth_waypoints(load_truth(e.truth_path)), rec)
        rows.extend(score_loop(e.rel, rec, res, wp, candidates))
        if progress is not None:
            progress(f"{i + 1}/{len(loops)} {e.rel}")
    return rows


def _objective(frame) -> float:
    return float((0.5 * (frame["fused_p75_m"] + frame["fused_aligned_p75_m"])).mean())


def _scores(df):
    return pd.Series({name: _objective(g) for name, g in df.groupby("candidate")})


#: Candidates whose name holds one of these are left out of the grid the default is chosen from,
#: because they made recordings outside the dev loops worse (measured with ``pdrkit evaluate``): the
#: building-direction prior (``bd``) the Microsoft mall traces' aligned median (1.66 -> 2.11 m p75), the
#: orientation as a second reference (``ori``) seed/fieldwalk3.mat (2.12 -> 2.40 m RMSE to GPS; with
#: north shared, ``ori0.5``, 2.27 m and the neva-y oldeng2 walk 5.7 -> 8.3 m).  They stay in the full grid,
#: whose held-out result is reported beside.
DEFAULT_FAMILY_EXCLUDES = (" bd", " ori")


def in_default_family(name: str) -> bool:
    """Whether candidate ``name`` belongs to the grid the default settings are chosen from.

    Parameters
    ----------
    name : str
        A candidate name of :func:`candidate_settings`.

    Returns
    -------
    bool
        False when it holds one of :data:`DEFAULT_FAMILY_EXCLUDES`.
    """
    return not any(x in name for x in DEFAULT_FAMILY_EXCLUDES)


def cross_validate(rows, *, keep=None):
    """(per-loop held-out frame, per-route frame, in-sample objective per candidate) from LoopScore rows.

    For each route the candidate minimising the objective (mean over loops of the mean of the as-is
    and aligned errors) on the other routes is chosen; the held-out frame has one row per loop scored
    with its route's choice.  ``keep``: predicate on candidate names (default: all; the filter is
    always kept).

    Parameters
    ----------
    rows : list of LoopScore
        :func:`score_corpus`'s rows.
    keep : callable, optional
        ``keep(name) -> bool``.

    Returns
    -------
    held : pandas.DataFrame
        The LoopScore columns plus ``chosen`` (the candidate chosen on the other routes).
    per_route : pandas.DataFrame
        Per route: ``loops``, ``chosen`` and the medians of the held-out errors, metres.
    insample : pandas.Series
        Objective of every kept candidate on all loops, metres, ascending.
    """
    df = pd.DataFrame([r.__dict__ for r in rows])
    if keep is not None:
        df = df[[c == "filter" or keep(c) for c in df["candidate"]]]
    insample = _scores(df).sort_values()
    held = []
    for route in sorted(df["route"].unique()):
        train = df[df["route"] != route]
        scores = _scores(train)
        best = str(scores.idxmin())
        test = df[(df["route"] == route) & (df["candidate"] == best)]
        held.append(test.assign(chosen=best))
    held = pd.concat(held, ignore_index=True)
    per_route = held.groupby("route").agg(
        loops=("path", "size"), chosen=("chosen", "first"),
        fused_p75_m=("fused_p75_m", "median"), fused_aligned_p75_m=("fused_aligned_p75_m", "median"),
        gyroscope_aligned_p75_m=("gyroscope_aligned_p75_m", "median"),
        orientation_p75_m=("orientation_p75_m", "median"), orientation_aligned_p75_m=("orientation_aligned_p75_m", "median"),
    ).reset_index()
    return held, per_route, insample


def _f(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.2f}"


def _held_line(held, label: str) -> str:
    worse = held["fused_aligned_p75_m"] - held["gyroscope_aligned_p75_m"]
    return (f"{label}: fused **{_f(held['fused_p75_m'].median())} m as is, {_f(held['fused_aligned_p75_m'].median())} m "
            f"aligned** (medians over {len(held)} held-out loops); fused worse than gyroscope only by more than {WORSE_THAN_GYRO_M:g} m "
            f"aligned on {int((worse > WORSE_THAN_GYRO_M).sum())} of {len(held)} loops (largest {_f(worse.max())} m).")


def cv_markdown(rows, *, command: str = "") -> str:
    """The per-route table (grid of the default), the overall held-out medians for that grid and the
    full grid, and the in-sample ranking, as markdown.

    Parameters
    ----------
    rows : list of LoopScore
        :func:`score_corpus`'s rows (with the ``"filter"`` candidate, the causal filter baseline).
    command : str
        The command line, quoted at the top when given.

    Returns
    -------
    str
        Markdown text ending with a newline.
    """
    df = pd.DataFrame([r.__dict__ for r in rows])
    held, per_route, insample = cross_validate(rows, keep=in_default_family)
    held_all, _, _ = cross_validate(rows)
    base = df[df["candidate"] == "filter"]
    lines = [f"Command: `{command}`" if command else "", "",
             "Leave-one-route-out: each route scored with the settings chosen on the other routes, from the grid "
             f"the default comes from (candidates without {' or '.join(repr(x.strip()) for x in DEFAULT_FAMILY_EXCLUDES)}); "
             "landmark 75th-percentile error, metres, medians over the route's loops.", "",
             "| route | loops | chosen on the other routes | fused as is | fused aligned | gyroscope only aligned "
             "| orientation only as is / aligned | causal filter as is / aligned |",
             "|---|---|---|---|---|---|---|---|"]
    for _, r in per_route.iterrows():
        b = base[base["route"] == r["route"]]
        lines.append(f"| {r['route']} | {r['loops']} | `{r['chosen']}` | {_f(r['fused_p75_m'])} | {_f(r['fused_aligned_p75_m'])} | "
                     f"{_f(r['gyroscope_aligned_p75_m'])} | {_f(r['orientation_p75_m'])} / {_f(r['orientation_aligned_p75_m'])} | "
                     f"{_f(b['fused_p75_m'].median())} / {_f(b['fused_aligned_p75_m'].median())} |")
    bw = base["fused_aligned_p75_m"].to_numpy() - base["gyroscope_aligned_p75_m"].to_numpy()
    lines += ["", "- " + _held_line(held, "Held out, grid of the default"),
              "- " + _held_line(held_all, "Held out, full grid (with the direction prior and shared north)"),
              f"- Gyroscope only aligned {_f(held['gyroscope_aligned_p75_m'].median())} m; orientation only "
              f"{_f(held['orientation_p75_m'].median())} / {_f(held['orientation_aligned_p75_m'].median())} m.",
              f"- The causal filter (before issue 12) on the same loops: {_f(base['fused_p75_m'].median())} m as is, "
              f"{_f(base['fused_aligned_p75_m'].median())} m aligned; worse than gyroscope only by more than {WORSE_THAN_GYRO_M:g} m on "
              f"{int((bw > WORSE_THAN_GYRO_M).sum())} loops.",
              "- In-sample ranking of the default's grid (objective = mean over all 16 loops of the mean of the as-is "
              "and aligned errors; optimistic, for reference; the first is the default): "
              + "; ".join(f"`{k}` {v:.2f}" for k, v in insample.head(4).items() if k != "filter")
              + f"; `filter` {insample.get('filter', math.nan):.2f}."]
    return "\n".join(lines) + "\n"
