"""Evaluation: run the pipeline over every recording of a corpus that has a truth sidecar, and score it.

A corpus is a folder tree in which a recording ``<name>`` (a file or a folder) has a
``<name>.truth.json`` beside it (schema ``pdr-truth/1``, see the corpus README).  For each one,
:func:`evaluate_recording` reads it, runs :func:`pdrkit.pipeline.run` and computes every metric its
truth allows; :func:`evaluate_corpus` does that for the whole tree in worker processes, and
:func:`write_results` writes ``results.csv`` (one row per recording) and ``summary.md``.

Metrics (definitions in ``docs/accuracy.md``; position metrics come from :mod:`pdrkit.metrics`):

* steps: detected minus true count, and as a percentage of the true count; likewise for the phone's
  own step counters when the recording carries them (``Recording.reference``);
* distance per estimator: estimate minus truth, percent.  The true distance is the sidecar's
  ``distance_m`` (whole recording) or, for waypoint walks, the sum of the straight segments between
  consecutive waypoints on one floor, against the steps taken within those segments;
* turns: turns found in the fused heading matched in order to ``turns_deg`` (positive clockwise);
* GPS (where the truth's reference is the phone's GPS): per-leg heading error against GPS course,
  and the track's position error at the fixes;
* waypoints/landmarks: position error (mean, RMSE, 75th percentile, max) as is and after the best
  rigid 2-D alignment, drift (final error / path length), RoNIN ATE.  The track starts at the first
  waypoint's time and position.  Waypoints in a local map frame that is not north-aligned
  (``x_m``/``y_m``) have no as-is error: only the aligned metrics are defined.

A RoNIN sequence (:mod:`pdrkit.io.ronin`) carries its own reference, the Tango track: it needs no
sidecar (its truth is :data:`RONIN_TRUTH`) and is scored against ``reference["tango"]`` as
waypoints in a map frame (:func:`reference_waypoints`).  So does an OxIOD ``syn/`` sequence
(:mod:`pdrkit.io.oxiod`), against its Vicon track (``reference["mocap"]``; truth
:data:`OXIOD_TRUTH`, placement and activity from the dataset's mode folder): :func:`implied_truth`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _dsp, geo, metrics
from .angles import circular_mean_numpy, interp_heading, wrap_pi_lower
from .errors import PdrkitError, read_json
from .geo import utm_to_geodetic
from .heading import HEADING_SOURCES
from .io import read
from .io import oxiod, ronin
from .io.mocap import MocapReference, load_mocap, qualisys_mat_path
from .path import track_from_heading
from .pipeline import run
from .step_length import METHODS, StepLengthProfile, fit_profile, step_lengths

__all__ = [
    "TRUTH_SUFFIX",
    "CorpusEntry",
    "Waypoints",
    "DistanceWalk",
    "Evaluation",
    "find_recordings",
    "entry_truth",
    "truth_waypoints",
    "on_recording_clock",
    "reference_waypoints",
    "RONIN_TRUTH",
    "OXIOD_TRUTH",
    "implied_truth",
    "no_recordings_error",
    "waypoint_metrics",
    "evaluate_recording",
    "evaluate_entry",
    "evaluate_corpus",
    "results_frame",
    "summary_markdown",
    "write_results",
    "cross_validate_step_length",
    "cv_markdown",
]

TRUTH_SUFFIX = ".truth.json"
#: The truth of a RoNIN sequence without a sidecar: its own Tango track (``reference["tango"]``).
RONIN_TRUTH = {"schema": "pdr-truth/1", "format": "ronin", "reference": "tango"}
#: The truth of an OxIOD ``syn/`` sequence without a sidecar: its own Vicon track (``reference["mocap"]``).
OXIOD_TRUTH = {"schema": "pdr-truth/1", "format": "oxiod", "reference": "mocap"}
#: OxIOD's mode folders -> (placement, activity) of their sequences ("multi users" and "multi
#: devices" mix placements: left empty).
OXIOD_MODES = {
    "handheld": ("hand", "walk"),
    "pocket": ("pocket", "walk"),
    "handbag": ("bag", "walk"),
    "trolley": ("trolley", "walk"),
    "slow walking": ("hand", "walk"),
    "running": ("hand", "run"),
}
NAN = float("nan")

#: Placement names of the corpus mapped to the groups the summary uses.
PLACEMENT_GROUPS = {"inhand": "hand", "frontpocket": "pocket", "backpocket": "pocket", "": "-"}

#: Columns every ``results.csv`` has, in this order (more columns follow: one per phone step counter).
BASE_COLUMNS = [
    "path", "source", "format", "placement", "activity", "reference", "status", "error",
    "duration_s", "elapsed_s", "heading_reference", "skipped",
    "steps_true", "steps_est", "steps_error", "steps_error_pct",
    "distance_true_m", "distance_ref", "distance_steps", "heading_method",
]


def _method_names() -> tuple:
    return tuple(METHODS) + ("integrated",)


def _distance_columns() -> list:
    cols = []
    for m in _method_names():
        cols += [f"dist_{m}_m", f"dist_{m}_error_pct"]
    return cols


TURN_COLUMNS = [
    "turns_true", "turns_est", "turns_matched", "turns_missed", "turns_extra",
    "turn_mean_abs_error_deg", "turn_max_abs_error_deg", "turn_errors_deg",
]
ORIENTATION_COLUMNS = ["orient_median_abs_diff_deg", "orient_p95_abs_diff_deg", "orient_mean_diff_deg",
                       "orient_debiased_median_abs_diff_deg"]
GPS_COLUMNS = [
    "gps_fixes", "gps_median_accuracy_m", "gps_legs", "gps_leg_mean_abs_error_deg", "gps_leg_max_abs_error_deg",
    "gps_leg_bias_deg", "gps_leg_debiased_mean_abs_error_deg", "gps_leg_debiased_max_abs_error_deg",
    "gps_distance_m", "gps_distance_error_pct", "gps_pos_rmse_m", "gps_pos_p75_m",
    "gps_aligned_rmse_m", "gps_aligned_p75_m",
]
POSITION_COLUMNS = [
    "wp_frame", "wp_n", "wp_n_outside", "wp_floors",
    "pos_mean_m", "pos_rmse_m", "pos_p75_m", "pos_max_m",
    "aligned_mean_m", "aligned_rmse_m", "aligned_p75_m", "aligned_max_m", "alignment_rotation_deg",
    "final_error_m", "drift_pct", "aligned_final_error_m", "aligned_drift_pct", "path_length_m", "ate_m",
    "mocap_lag_s", "mocap_correlation",
]
TAIL_COLUMNS = ["notes"]
#: Heading sources besides the fused one whose tracks are scored at the waypoints too.
OTHER_HEADING_SOURCES = HEADING_SOURCES[1:]


def columns() -> list:
    """The fixed columns of ``results.csv``, in order."""
    return BASE_COLUMNS + _distance_columns() + TURN_COLUMNS + ORIENTATION_COLUMNS + GPS_COLUMNS + POSITION_COLUMNS + TAIL_COLUMNS


# --------------------------------------------------------------------------------------------------
# Finding recordings and reading truth


@dataclass(frozen=True)
class CorpusEntry:
    """A recording with a truth sidecar, or one that carries its own reference.

    ``rel`` is the recording's path relative to the corpus folder (``/``-separated) and ``source``
    its top folder (``seed``, ``oxford-step``...); ``truth_path`` is None for a recording that
    carries its own reference and has no sidecar (its truth is :func:`implied_truth`'s).
    """

    recording: Path
    truth_path: Path | None
    rel: str
    source: str


def corpus_root(corpus_dir) -> Path:
    """``corpus_dir`` as a Path, or a :class:`PdrkitError` naming it when it is not a folder (a file
    given for a corpus is said to be one).

    Parameters
    ----------
    corpus_dir : str or path-like

    Returns
    -------
    pathlib.Path

    Raises
    ------
    PdrkitError
        ``corpus_dir`` is a file, or does not exist.
    """
    root = Path(corpus_dir)
    if not root.is_dir():
        raise PdrkitError(f"{root}: " + ("a file, not a corpus folder (one recording: 'pdrkit run')" if root.exists()
                                         else "corpus folder not found"))
    return root


def find_recordings(corpus_dir) -> list[CorpusEntry]:
    """Every ``<name>.truth.json`` below ``corpus_dir`` and the recording ``<name>`` beside it, and
    every recording below it that carries its own reference without a sidecar (``truth_path`` None):
    RoNIN sequence folders and OxIOD ``syn/imu<j>.csv`` files (:func:`implied_truth`).

    Entries are sorted by relative path.  A sidecar whose recording is missing is still listed (its
    evaluation reports the missing file).

    Parameters
    ----------
    corpus_dir : str or path-like
        The corpus folder, searched recursively.

    Returns
    -------
    list of CorpusEntry
        Possibly empty (:func:`no_recordings_error` is the error for that).

    Raises
    ------
    PdrkitError
        ``corpus_dir`` is not a folder (:func:`corpus_root`).
    """
    root = corpus_root(corpus_dir)

    def entry(rec: Path, truth_path: Path | None) -> CorpusEntry:
        rel = rec.relative_to(root).as_posix()
        return CorpusEntry(rec, truth_path, rel, rel.split("/")[0] if "/" in rel else ".")

    out = [entry(tp.with_name(tp.name[: -len(TRUTH_SUFFIX)]), tp) for tp in sorted(root.rglob("*" + TRUTH_SUFFIX))]
    ronin_sequences = [seq for seq in sorted({p.parent for p in root.rglob(ronin.DATA_FILE)})
                       if seq != root and ronin.sniff(seq)]
    for rec in ronin_sequences + oxiod.synchronised_sequences(root):
        if not rec.with_name(rec.name + TRUTH_SUFFIX).exists():
            out.append(entry(rec, None))
    return sorted(out, key=lambda e: e.rel)


def no_recordings_error(corpus_dir) -> PdrkitError:
    """The error of a corpus folder where :func:`find_recordings` finds nothing.

    Parameters
    ----------
    corpus_dir : str or path-like
        Named in the message.

    Returns
    -------
    PdrkitError
        The error, not raised.
    """
    return PdrkitError(f"{corpus_dir}: no recording with a {TRUTH_SUFFIX} sidecar, nor one that carries its own "
                       "reference (a RoNIN sequence, an OxIOD syn/ sequence), below this folder")


def implied_truth(path) -> dict | None:
    """The truth of a recording that carries its own reference, when it has no sidecar.

    A RoNIN sequence (folder or ``data.hdf5``): :data:`RONIN_TRUTH`.  An OxIOD ``syn/imu<j>.csv``
    with its Vicon file: :data:`OXIOD_TRUTH` with ``placement`` and ``activity`` from its mode
    folder (``<mode>/data<k>/syn/``, :data:`OXIOD_MODES`; empty and ``walk`` for the others).
    Anything else: None.

    Parameters
    ----------
    path : str or path-like
        The recording.

    Returns
    -------
    dict or None
        A new truth dict (schema ``pdr-truth/1``, ``format``, ``reference``; for OxIOD also
        ``placement`` and ``activity``).
    """
    p = Path(path)
    if ronin.sniff(p):
        return dict(RONIN_TRUTH)
    if oxiod.is_synchronised_sequence(p):
        mode = p.parents[2].name.lower() if len(p.parents) > 2 else ""
        placement, activity = OXIOD_MODES.get(mode, ("", "walk"))
        return {**OXIOD_TRUTH, "placement": placement, "activity": activity}
    return None


def entry_truth(entry: CorpusEntry) -> dict:
    """The entry's sidecar (:func:`load_truth`), or :func:`implied_truth`'s when it has none.

    Parameters
    ----------
    entry : CorpusEntry

    Returns
    -------
    dict

    Raises
    ------
    PdrkitError
        The sidecar cannot be read or is not a JSON object, or there is no sidecar and the
        recording carries no reference.
    """
    if entry.truth_path is not None:
        return load_truth(entry.truth_path)
    truth = implied_truth(entry.recording)
    if truth is None:
        raise PdrkitError(f"{entry.recording}: no truth sidecar ({entry.recording.name}{TRUTH_SUFFIX})")
    return truth


def load_truth(path) -> dict:
    """Read a truth sidecar (any schema errors become :class:`PdrkitError` naming the file).

    Only the file's JSON and that it is an object are checked here; its keys are read by the
    callers.

    Parameters
    ----------
    path : str or path-like
        A ``<name>.truth.json`` file.

    Returns
    -------
    dict

    Raises
    ------
    PdrkitError
        The file is missing, unreadable or not valid JSON, or not a JSON object.
    """
    p = Path(path)
    d = read_json(p, "truth sidecar")
    if not isinstance(d, dict):
        raise PdrkitError(f"{p}: truth sidecar must be a JSON object")
    return d


@dataclass(frozen=True)
class Waypoints:
    """Reference positions of a walk in local metres.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Times, seconds since the recording's first sample.
    en_m : ndarray, shape (n, 2)
        Positions relative to the first waypoint, metres: (east, north) when ``north_aligned``,
        otherwise the axes of the truth's own map frame.
    floor : ndarray, shape (n,)
        Floor numbers (nan when not given).
    frame : str
        ``"geodetic"`` (lat/lon), ``"utm"`` or ``"map"`` (x_m/y_m, not north-aligned).
    """

    t_s: np.ndarray
    en_m: np.ndarray
    floor: np.ndarray
    frame: str

    @property
    def north_aligned(self) -> bool:
        return self.frame != "map"

    def __len__(self) -> int:
        return int(self.t_s.size)


def on_recording_clock(wp: Waypoints | None, rec) -> Waypoints | None:
    """Sidecar waypoints with their times moved onto the recording's ``t_s``: a reader whose
    ``t_s = 0`` is not the sidecars' time base (GetSensorData and IPIN 2019 logs: 0.02-0.13 s)
    says where that base is in ``metadata["truth_base_offset_s"]``.

    Parameters
    ----------
    wp : Waypoints or None
        Waypoints with times on the sidecar's time base, s.
    rec : Recording
        A missing, zero, non-numeric or non-finite offset leaves ``wp`` as it is.

    Returns
    -------
    Waypoints or None
        ``wp`` itself, or new waypoints with ``t_s + offset`` (s).
    """
    try:
        off = float(rec.metadata.get("truth_base_offset_s", 0.0) or 0.0)
    except (TypeError, ValueError):
        off = 0.0
    if wp is None or off == 0.0 or not math.isfinite(off):
        return wp
    return Waypoints(wp.t_s + off, wp.en_m, wp.floor, wp.frame)


def truth_waypoints(truth: dict) -> Waypoints | None:
    """The truth's ``waypoints`` in local metres about the first one, or None when it has none.

    Every waypoint must carry the same kind of position; lat/lon is preferred when present (an
    IPIN 2019 truth has both lat/lon and its author's x/y).  Waypoints without ``t_s`` are dropped.

    Parameters
    ----------
    truth : dict
        A truth sidecar; its ``waypoints`` is a list of dicts with ``t_s`` (s) and either ``lat``
        and ``lon`` (degrees), or ``utm_east_m``, ``utm_north_m`` and ``utm_zone``, or ``x_m`` and
        ``y_m`` (a map frame, metres); ``floor`` optional.

    Returns
    -------
    Waypoints or None
        Sorted by time; ``frame`` ``"geodetic"``, ``"utm"`` or ``"map"``.

    Raises
    ------
    PdrkitError
        The waypoints mix position kinds or lack positions, or span several UTM zones.
    """
    wps = [w for w in truth.get("waypoints") or [] if isinstance(w, dict) and w.get("t_s") is not None]
    if not wps:
        return None
    t = np.array([float(w["t_s"]) for w in wps])
    floor = np.array([float(w["floor"]) if w.get("floor") is not None else np.nan for w in wps])

    def have(*keys):
        return all(all(w.get(k) is not None for k in keys) for w in wps)

    if have("lat", "lon"):
        lat = np.array([float(w["lat"]) for w in wps])
        lon = np.array([float(w["lon"]) for w in wps])
        e, n, _ = geo.geodetic2local(lat, lon, None, lat[0], lon[0], 0.0)
        frame = "geodetic"
    elif have("utm_east_m", "utm_north_m", "utm_zone"):
        zones = {str(w["utm_zone"]) for w in wps}
        if len(zones) != 1:
            raise PdrkitError(f"waypoints span several UTM zones {sorted(zones)}")
        lat, lon = utm_to_geodetic([w["utm_east_m"] for w in wps], [w["utm_north_m"] for w in wps], zones.pop())
        e, n, _ = geo.geodetic2local(lat, lon, None, lat[0], lon[0], 0.0)
        frame = "utm"
    elif have("x_m", "y_m"):
        x = np.array([float(w["x_m"]) for w in wps])
        y = np.array([float(w["y_m"]) for w in wps])
        e, n = x - x[0], y - y[0]
        frame = "map"
    else:
        raise PdrkitError("waypoints mix position kinds (lat/lon, utm_*, x_m/y_m) or lack positions")
    order = np.argsort(t, kind="stable")
    return Waypoints(t[order], np.column_stack([e, n])[order], floor[order], frame)


def reference_waypoints(rec, key: str = "tango") -> Waypoints:
    """Reference positions the recording carries, ``rec.reference[key]`` (a ``t_s``, ``x_m``, ``y_m``
    table in a frame that is not north-aligned: RoNIN's Tango track, ``"tango"``, or OxIOD's Vicon
    track, ``"mocap"``, once a second), as map-frame waypoints about the first one.

    Parameters
    ----------
    rec : Recording
    key : str
        The ``rec.reference`` table: ``"tango"`` or ``"mocap"``.

    Returns
    -------
    Waypoints
        Finite rows sorted by time, ``frame`` ``"map"``, positions in metres about the first,
        floors nan.

    Raises
    ------
    PdrkitError
        The recording has no such table, or fewer than two finite rows in it.
    """
    df = (rec.reference or {}).get(key)
    if df is None or not hasattr(df, "columns") or not {"t_s", "x_m", "y_m"} <= set(df.columns):
        hint = ", and no qualisys/<name>.mat beside it" if key == "mocap" else ""
        raise PdrkitError(f"the recording carries no {key!r} reference positions{hint}")
    t, x, y = (df[c].to_numpy(float) for c in ("t_s", "x_m", "y_m"))
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    if np.count_nonzero(ok) < 2:
        raise PdrkitError(f"fewer than two finite {key!r} reference positions")
    t, x, y = t[ok], x[ok], y[ok]
    order = np.argsort(t, kind="stable")
    en = np.column_stack([x - x[order[0]], y - y[order[0]]])[order]
    return Waypoints(t[order], en, np.full(t.size, np.nan), "map")


def mocap_path_length_m(ref: MocapReference, *, cutoff_hz: float = 0.7) -> float:
    """Walked distance from a capture trajectory: the horizontal path length after a zero-phase
    low-pass at ``cutoff_hz`` (below the step frequency, so the phone's sway within each step is
    not counted as walking).

    Parameters
    ----------
    ref : MocapReference
        ``t_s`` (s, about uniform: the filter uses the median spacing) and ``en_m`` (n, 2), metres.
    cutoff_hz : float
        Low-pass cutoff (2nd-order Butterworth, forward and backward), Hz.

    Returns
    -------
    float
        Path length of the filtered horizontal track, m.
    """
    dt = float(np.median(np.diff(ref.t_s)))
    sos = _dsp.butter_sos_wn(2, cutoff_hz * 2 * dt)
    xy = _dsp.sosfiltfilt(sos, ref.en_m, axis=0)
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


# --------------------------------------------------------------------------------------------------
# One recording


@dataclass(frozen=True)
class DistanceWalk:
    """A walk of known distance for step-length cross-validation.

    ``steps`` holds only the steps the distance covers (all of them for a sidecar ``distance_m``;
    those inside same-floor waypoint segments otherwise).
    """

    name: str
    source: str
    placement: str
    steps: object
    distance_m: float
    reference: str


@dataclass
class Evaluation:
    """What :func:`evaluate_recording` returns: the ``results.csv`` row and, when the truth gives a
    distance, the walk for step-length cross-validation."""

    row: dict
    walk: DistanceWalk | None = None


def _pct(est, true):
    if est is None or true is None or not np.isfinite(est) or not np.isfinite(true) or true == 0:
        return NAN
    return 100.0 * (float(est) - float(true)) / float(true)


def _select_steps(steps, mask):
    """A StepDetection holding only the steps where ``mask`` is True (signals kept)."""
    m = np.asarray(mask, bool)
    per_step = ("t_s", "toe_t_s", "heel_t_s", "duration_s", "peak_mps2", "amplitude_mps2", "toe_idx", "heel_idx")
    return dataclasses.replace(steps, **{k: getattr(steps, k)[m] for k in per_step})


def _heading_series(res):
    """(t_s, heading_rad, reference) of the pipeline's fused heading, or None."""
    h = res.heading
    if h is None:
        return None
    t = getattr(h, "t_s", None)
    rad = None
    for name in ("fused_rad", "heading_rad"):
        if getattr(h, name, None) is not None:
            rad = getattr(h, name)
            break
    if t is None or rad is None:
        frame = h.to_frame()
        t, rad = frame["t_s"].to_numpy(float), np.radians(frame["fused_deg"].to_numpy(float))
    t, rad = np.asarray(t, float), np.asarray(rad, float)
    ok = np.isfinite(t) & np.isfinite(rad)
    if np.count_nonzero(ok) < 2:
        return None
    return t[ok], rad[ok], getattr(h, "reference", None)


def _step_counters(rec) -> dict:
    """The phone's own step counts in ``rec.reference``: name -> steps counted over the recording."""
    out = {}
    for key, val in (rec.reference or {}).items():
        if "foot_switch" in str(key):  # that is the ground truth itself (Oxford)
            continue
        cols = getattr(val, "columns", None)
        if cols is None or "steps" not in cols or len(val) == 0:
            continue
        s = np.asarray(val["steps"], float)
        s = s[np.isfinite(s)]
        if s.size:
            # Cumulative counters: since the start of the recording, or (a hardware counter) since boot.
            out[str(key)] = float(s[-1] - s[0]) if s[0] > s[-1] - s[0] else float(s[-1])
    return out


def _segments(wp: Waypoints):
    """Waypoint segments usable for distance: consecutive pairs on one floor (or unknown floors)."""
    if len(wp) < 2:
        return np.zeros((0, 2), int)
    i = np.arange(len(wp) - 1)
    f0, f1 = wp.floor[:-1], wp.floor[1:]
    same = ~(np.isfinite(f0) & np.isfinite(f1) & (f0 != f1))
    forward = np.diff(wp.t_s) > 0
    keep = same & forward
    return np.column_stack([i[keep], i[keep] + 1])


def _mocap_waypoints(path: Path, rec, row: dict):
    """Motion capture as 1 Hz waypoints (map frame), its low-passed path length (m) as the distance,
    and the capture's span (s) on the recording's clock."""
    mat = qualisys_mat_path(path)
    if mat is None:
        raise PdrkitError(f"no qualisys/{path.name}.mat beside the recording's folder")
    ref = load_mocap(mat, rec)
    row["mocap_lag_s"] = ref.lag_s
    row["mocap_correlation"] = ref.correlation
    keep = np.searchsorted(ref.t_s, np.arange(ref.t_s[0], ref.t_s[-1], 1.0))
    wp = Waypoints(ref.t_s[keep], ref.en_m[keep] - ref.en_m[keep[0]], np.full(keep.size, np.nan), "map")
    return wp, mocap_path_length_m(ref), (float(ref.t_s[0]), float(ref.t_s[-1]))


def _distance_block(row, res, truth, wp, notes, mocap=None):
    """Distance truth and per-method estimates; returns (steps used, true distance, reference)."""
    steps = res.steps
    if steps is None:
        return None
    methods = _method_names()
    if truth.get("distance_m") is not None:
        d_true = float(truth["distance_m"])
        used = steps
        est = {m: float(np.sum(res.lengths_m[m])) for m in methods if m in res.lengths_m}
        if res.integrated_m is not None and res.integrated_m.size:
            est["integrated"] = float(res.integrated_m[-1])
        ref = "truth"
    elif mocap is not None:
        d_true, (t0, t1) = mocap
        inside = (steps.t_s > t0) & (steps.t_s <= t1)
        used = _select_steps(steps, inside)
        est = {m: float(np.sum(res.lengths_m[m][inside])) for m in methods if m in res.lengths_m}
        if res.integrated_m is not None and res.integrated_m.size:
            cum = np.interp([t0, t1], res.integrated_t_s, res.integrated_m)
            est["integrated"] = float(cum[1] - cum[0])
        ref = "mocap"
    elif wp is not None and len(wp) >= 2:
        seg = _segments(wp)
        if seg.size == 0:
            notes.append("distance: no same-floor waypoint segment")
            return None
        t0, t1 = wp.t_s[seg[:, 0]], wp.t_s[seg[:, 1]]
        d_true = float(np.sum(np.hypot(*(wp.en_m[seg[:, 1]] - wp.en_m[seg[:, 0]]).T)))
        inside = np.zeros(steps.count, bool)
        for a, b in zip(t0, t1):  # a handful of segments
            inside |= (steps.t_s > a) & (steps.t_s <= b)
        used = _select_steps(steps, inside)
        est = {m: float(np.sum(res.lengths_m[m][inside])) for m in methods if m in res.lengths_m}
        if res.integrated_m is not None and res.integrated_m.size:
            cum = np.interp(np.r_[t0, t1], res.integrated_t_s, res.integrated_m)
            est["integrated"] = float(np.sum(cum[len(t0):] - cum[: len(t0)]))
        ref = "waypoints"
        if len(seg) < len(wp) - 1:
            notes.append(f"distance: {len(wp) - 1 - len(seg)} waypoint segment(s) change floor, left out")
    else:
        return None
    if d_true <= 0:
        notes.append("distance: true distance is 0")
        return None
    row["distance_true_m"] = d_true
    row["distance_ref"] = ref
    row["distance_steps"] = used.count
    for m, v in est.items():
        row[f"dist_{m}_m"] = v
        row[f"dist_{m}_error_pct"] = _pct(v, d_true)
    return used, d_true, ref


def _build_track(res, heading, *, t0_s, origin_en_m):
    """Dead-reckon the default estimator's steps after ``t0_s`` from ``origin_en_m``."""
    ht, h, _ = heading
    steps = res.steps
    keep = steps.t_s > t0_s
    lengths = res.step_lengths_m[keep]
    return track_from_heading(steps.t_s[keep], lengths, ht, h, t0_s=t0_s, origin_en_m=origin_en_m,
                              sampling="interval_mean")


def _turn_block(row, heading, truth):
    ht, h, _ = heading
    turns = metrics.turns_from_heading(ht, h)
    te = metrics.turn_errors(turns.angle_deg, [float(x) for x in truth["turns_deg"]])
    row.update(
        turns_true=te["n_truth"], turns_est=te["n_est"], turns_matched=te["n_matched"],
        turns_missed=te["n_missed"], turns_extra=te["n_extra"],
        turn_mean_abs_error_deg=te["mean_abs_deg"], turn_max_abs_error_deg=te["max_abs_deg"],
        turn_errors_deg=";".join(f"{x:+.1f}" for x in te["errors_deg"]),
    )


def _orientation_block(row, res, heading):
    """Fused heading against the phone's own orientation (a weak reference), on the heading grid:
    median and 95th percentile of the absolute difference (wrapped to +-180 degrees) and its circular
    mean (the constant offset), and the median absolute difference once that offset is removed."""
    series = getattr(res.heading, "orientation_rad", None)
    if series is None:
        raise PdrkitError("the recording has no orientation stream")
    ht = np.asarray(getattr(res.heading, "t_s"), float)
    o = np.asarray(series, float)
    ok = np.isfinite(o)
    diff = wrap_pi_lower(interp_heading(ht[ok], heading[0], heading[1]) - o[ok])
    a = np.degrees(np.abs(diff))
    row["orient_median_abs_diff_deg"] = float(np.median(a))
    row["orient_p95_abs_diff_deg"] = float(np.percentile(a, 95))
    bias = circular_mean_numpy(diff)
    row["orient_mean_diff_deg"] = float(np.degrees(bias))
    row["orient_debiased_median_abs_diff_deg"] = float(np.median(np.degrees(np.abs(wrap_pi_lower(diff - bias)))))


def _gps_block(row, res, heading, notes):
    """Heading per GPS leg and track against the fixes: the pipeline's own comparison
    (``res.gps_comparison``, :func:`pdrkit.pipeline.track_stage`) when it made one, else the same
    metrics computed here for a track anchored on the GPS at its first step."""
    gps = res.recording.gps
    row["gps_fixes"] = len(gps)
    if heading is None:
        return
    ref = heading[2]
    cmp = res.gps_comparison
    legs = None
    if cmp is not None:
        legs = (cmp.get("heading_vs_gps_course") or {}).get(cmp.get("track", "fused"))
    if legs is None:
        legs = metrics.leg_heading_errors(heading[0], heading[1], gps)
    row.update(gps_legs=legs["n_legs"], gps_leg_bias_deg=legs["bias_deg"],
               gps_leg_debiased_mean_abs_error_deg=legs["debiased_mean_abs_deg"],
               gps_leg_debiased_max_abs_error_deg=legs["debiased_max_abs_deg"])
    if ref == "true":
        row.update(gps_leg_mean_abs_error_deg=legs["mean_abs_deg"], gps_leg_max_abs_error_deg=legs["max_abs_deg"])
    else:
        notes.append(f"gps: heading is {ref}, not true: leg and position errors only after removing the bias/alignment")
    if cmp is None:
        if res.steps is None or res.steps.count == 0:
            return
        t0 = float(res.steps.t_s[0] - res.steps.duration_s[0])
        g_t, g_e, g_n, _ = geo.gps_local(gps)
        origin = (float(np.interp(t0, g_t, g_e)), float(np.interp(t0, g_t, g_n)))
        cmp = metrics.compare_with_gps(_build_track(res, heading, t0_s=t0, origin_en_m=origin), gps)
    row.update(gps_median_accuracy_m=cmp["gps_median_accuracy_m"], gps_distance_m=cmp["gps_distance_m"],
               gps_distance_error_pct=cmp["distance_error_pct"], gps_aligned_rmse_m=cmp["aligned_rmse_m"],
               gps_aligned_p75_m=cmp["aligned_p75_m"])
    if ref == "true":
        row.update(gps_pos_rmse_m=cmp["rmse_m"], gps_pos_p75_m=cmp["p75_m"])


def waypoint_metrics(track, wp: Waypoints, *, heading_reference: str | None) -> tuple[dict, list]:
    """Position errors of a track at the waypoints (see :func:`pdrkit.metrics.compare_with_track`).

    Parameters
    ----------
    track : pdrkit.path.Track
        In the waypoints' frame (east/north metres about the first waypoint for a north-aligned
        frame).
    wp : Waypoints
    heading_reference : str or None
        ``"true"``, ``"magnetic"`` or ``"relative"``: the as-is errors (``pos_*``, ``final_error_m``,
        ``drift_pct``) are reported only for a north-aligned frame and an absolute heading.

    Returns
    -------
    metrics : dict
        The ``results.csv`` position columns: ``pos_mean_m``, ``pos_rmse_m``, ``pos_p75_m``,
        ``pos_max_m`` (as is), ``aligned_*`` (after the best rigid 2-D alignment),
        ``alignment_rotation_deg`` (positive clockwise), ``final_error_m``, ``drift_pct`` (as-is
        final error / path length), ``aligned_final_error_m``, ``aligned_drift_pct``,
        ``path_length_m``, ``ate_m`` (RoNIN ATE after alignment), ``wp_n_outside``.
    notes : list of str
    """
    notes = []
    cmp = metrics.compare_with_track(track, wp.t_s, wp.en_m, outside="hold")
    out = {
        "wp_n_outside": cmp["n_outside"],
        "aligned_mean_m": cmp["aligned_mean_m"], "aligned_rmse_m": cmp["aligned_rmse_m"],
        "aligned_p75_m": cmp["aligned_p75_m"], "aligned_max_m": cmp["aligned_max_m"],
        "alignment_rotation_deg": cmp["alignment_rotation_deg"], "path_length_m": cmp["path_length_m"],
        "ate_m": cmp["ate_m"],
    }
    _, _, aligned = metrics.rigid_align_2d(track.position_at(wp.t_s), wp.en_m)
    final_aligned = float(np.hypot(*(aligned[-1] - wp.en_m[-1])))
    out["aligned_final_error_m"] = final_aligned
    out["aligned_drift_pct"] = 100.0 * final_aligned / cmp["path_length_m"] if cmp["path_length_m"] > 0 else NAN
    if wp.north_aligned and metrics.has_as_is_errors(heading_reference):
        out.update(pos_mean_m=cmp["mean_m"], pos_rmse_m=cmp["rmse_m"], pos_p75_m=cmp["p75_m"], pos_max_m=cmp["max_m"],
                   final_error_m=cmp["final_error_m"], drift_pct=cmp["drift_pct"])
        if heading_reference == "magnetic":
            notes.append("position: heading is magnetic (no declination), as-is errors include it")
    elif not wp.north_aligned:
        notes.append("position: map frame not north-aligned, as-is error undefined (aligned only)")
    else:
        notes.append(f"position: heading is {heading_reference}, as-is error undefined (aligned only)")
    return out, notes


def _position_block(row, res, heading, wp: Waypoints, notes):
    row["wp_frame"] = wp.frame
    row["wp_n"] = len(wp)
    floors = wp.floor[np.isfinite(wp.floor)]
    row["wp_floors"] = int(np.unique(floors).size) if floors.size else NAN
    if res.steps is None or res.steps.count == 0 or heading is None:
        notes.append("position: needs steps and a heading")
        return
    track = _build_track(res, heading, t0_s=float(wp.t_s[0]), origin_en_m=wp.en_m[0])
    if len(track) < 2:
        notes.append("position: no steps after the first waypoint")
        return
    out, more = waypoint_metrics(track, wp, heading_reference=heading[2])
    row.update(out)
    notes.extend(more)
    # The same for the other heading sources (each alone), to see which one the errors come from.
    for name in OTHER_HEADING_SOURCES:
        series = getattr(res.heading, f"{name}_rad", None)
        ht = getattr(res.heading, "t_s", None)
        if series is None or ht is None or not np.any(np.isfinite(series)):
            continue
        ok = np.isfinite(series)
        other = (np.asarray(ht, float)[ok], np.asarray(series, float)[ok], heading[2])
        tr = _build_track(res, other, t0_s=float(wp.t_s[0]), origin_en_m=wp.en_m[0])
        o, _ = waypoint_metrics(tr, wp, heading_reference=heading[2])
        row[f"aligned_p75_{name}_m"] = o["aligned_p75_m"]
        row[f"pos_p75_{name}_m"] = o.get("pos_p75_m", NAN)


def evaluate_recording(path, truth: dict | None = None, *, source: str = "", rel: str | None = None,
                       profile=None, heading_options: dict | None = None, on_run=None) -> Evaluation:
    """Run the pipeline on one recording and score it against its truth.

    Never raises for a bad recording: a read or pipeline failure gives a row with ``status``
    ``"error"`` and the message in ``error``; a metric that cannot be computed leaves its columns
    empty and says why in ``notes``.

    Parameters
    ----------
    path : path-like
        The recording (file or folder).
    truth : dict, optional
        The parsed sidecar; default ``<path>.truth.json`` (:func:`implied_truth` for a recording
        that carries its own reference without one: RoNIN, OxIOD ``syn/``).
    source, rel : str
        Group name and relative path reported in the row.
    profile : StepLengthProfile, optional
    heading_options : dict, optional
        Passed to :func:`pdrkit.pipeline.run`.
    on_run : callable, optional
        Called as ``on_run(rec, res)`` once the pipeline has run (``pdrkit batch`` writes the run's
        files there); an exception in it makes the row an error row like a failed read.
    """
    tick = time.perf_counter()
    p = Path(path)
    row: dict = {c: NAN for c in columns()}
    row.update(path=rel or str(p), source=source, status="ok", error="", notes="")
    notes: list[str] = []
    walk = None
    try:
        if truth is None:
            sidecar = p.with_name(p.name + TRUTH_SUFFIX)
            truth = (None if sidecar.exists() else implied_truth(p)) or load_truth(sidecar)
        row.update(format=truth.get("format", ""), placement=truth.get("placement") or "",
                   activity=truth.get("activity") or "", reference=truth.get("reference") or "")
        rec = read(p)
        row["format"] = rec.format or row["format"]
        row["duration_s"] = rec.duration_s
        res = run(rec, profile=profile, heading_options=heading_options)
        if on_run is not None:
            on_run(rec, res)
    except Exception as e:  # noqa: BLE001 - a failed recording is a row, never the end of the run
        row["status"] = "error"
        row["error"] = _error_text(e)
        row["elapsed_s"] = time.perf_counter() - tick
        return Evaluation(row)
    row["skipped"] = "; ".join(res.skipped)
    heading = None
    try:
        heading = _heading_series(res)
    except Exception as e:  # noqa: BLE001
        notes.append(f"heading: {_error_text(e)}")
    if heading is not None:
        row["heading_reference"] = heading[2] or ""
        row["heading_method"] = getattr(res.heading, "method", "") or ""

    def block(name, fn, *args):
        try:
            return fn(*args)
        except Exception as e:  # noqa: BLE001 - one metric failing leaves the others
            notes.append(f"{name}: {_error_text(e)}")
            return None

    if truth.get("steps") is not None:
        n_true = int(truth["steps"])
        row.update(steps_true=n_true, steps_est=res.step_count, steps_error=res.step_count - n_true,
                   steps_error_pct=_pct(res.step_count, n_true) if n_true > 0 else NAN)
        for key, n in _step_counters(rec).items():
            row[f"steps_{key}"] = n
            row[f"steps_{key}_error_pct"] = _pct(n, n_true) if n_true > 0 else NAN
    wp = on_recording_clock(block("waypoints", truth_waypoints, truth), rec)
    if wp is None and truth.get("reference") == "tango":
        wp = block("tango", reference_waypoints, rec, "tango")
    mocap = None
    if wp is None and truth.get("reference") == "mocap" and qualisys_mat_path(p) is None:
        wp = block("mocap", reference_waypoints, rec, "mocap")  # the recording's own capture (OxIOD's Vicon)
    elif wp is None and truth.get("reference") == "mocap":
        got = block("mocap", _mocap_waypoints, p, rec, row)
        if got is not None:
            wp, mocap = got[0], got[1:]
    dist = block("distance", _distance_block, row, res, truth, wp, notes, mocap)
    if dist is not None:
        walk = DistanceWalk(row["path"], source, row["placement"], dist[0], dist[1], dist[2])
    if truth.get("turns_deg") and heading is not None:
        block("turns", _turn_block, row, heading, truth)
    if truth.get("reference") == "orientation" and heading is not None:
        block("orientation", _orientation_block, row, res, heading)
    if "gps" in str(truth.get("reference", "")) and rec.gps is not None and len(rec.gps) >= 2:
        block("gps", _gps_block, row, res, heading, notes)
    if wp is not None and len(wp) >= 2:
        block("position", _position_block, row, res, heading, wp, notes)
    row["notes"] = "; ".join(notes)
    row["elapsed_s"] = time.perf_counter() - tick
    return Evaluation(row, walk)


def _error_text(e: BaseException) -> str:
    text = str(e).replace("\n", " ").strip()
    return text if isinstance(e, PdrkitError) else f"{type(e).__name__}: {text}"


# --------------------------------------------------------------------------------------------------
# The corpus


def evaluate_entry(args):
    """Evaluate one :class:`CorpusEntry`: ``args`` is ``(entry, profile, heading_options)``.

    The row's error names the recording by its relative path; a sidecar that cannot be read is an
    error row too.  Picklable by reference, for worker processes and Dask workers.

    Parameters
    ----------
    args : (CorpusEntry, StepLengthProfile or None, dict or None)
        The entry, the step-length profile, and the heading options passed to
        :func:`pdrkit.pipeline.run`, as :func:`evaluate_recording` takes them.

    Returns
    -------
    Evaluation
        Its ``row`` has ``status`` ``"error"`` and the message in ``error`` when the truth or the
        recording could not be used.
    """
    entry, profile, heading_options = args
    try:
        truth = entry_truth(entry)
    except Exception as e:  # noqa: BLE001
        row = {c: NAN for c in columns()}
        row.update(path=entry.rel, source=entry.source, status="error", error=_error_text(e), notes="")
        return Evaluation(row)
    ev = evaluate_recording(entry.recording, truth, source=entry.source, rel=entry.rel, profile=profile,
                            heading_options=heading_options)
    ev.row["error"] = str(ev.row["error"]).replace(str(entry.recording), entry.rel)
    return ev


def _size(p: Path) -> int:
    if p.is_file():
        return p.stat().st_size
    if p.is_dir():
        return sum(x.stat().st_size for x in p.rglob("*") if x.is_file())
    return 0


def evaluate_corpus(corpus_dir, *, jobs: int = 2, profile=None, heading_options: dict | None = None,
                    progress: bool = True) -> list[Evaluation]:
    """Evaluate every recording with a truth sidecar below ``corpus_dir``.

    Parameters
    ----------
    corpus_dir : path-like
    jobs : int
        Worker processes (1: in this process).
    profile : StepLengthProfile, optional
    heading_options : dict, optional
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    list of Evaluation
        In the order of :func:`find_recordings`.
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise PdrkitError(f"'jobs' must be a positive integer; got {jobs!r}")
    entries = find_recordings(corpus_dir)
    if not entries:
        raise no_recordings_error(corpus_dir)
    bar = _progress_bar(len(entries), progress)
    results: dict[int, Evaluation] = {}
    # Largest first, so the long recordings do not end up last on one worker.
    order = sorted(range(len(entries)), key=lambda i: -_size(entries[i].recording))
    try:
        if jobs == 1:
            for i in order:
                bar.set_postfix_str(entries[i].rel[-40:], refresh=False)
                results[i] = evaluate_entry((entries[i], profile, heading_options))
                bar.update()
        else:
            _run_pool(entries, order, jobs, profile, heading_options, results, bar)
    finally:
        bar.close()
    return [results[i] for i in range(len(entries))]


class _PlainProgress:
    """A one-line counter on stderr when tqdm is not installed."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.n, self.enabled, self.tick = total, 0, enabled, time.perf_counter()

    def set_postfix_str(self, text, refresh=False):
        self.text = text

    def update(self, k: int = 1):
        self.n += k
        if self.enabled:
            sys.stderr.write(f"\revaluate: {self.n}/{self.total} ({time.perf_counter() - self.tick:.0f} s)")
            sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")


def _progress_bar(total: int, enabled: bool):
    """tqdm's bar on stderr (optional dependency), else a plain counter."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _PlainProgress(total, enabled)
    return tqdm(total=total, file=sys.stderr, disable=not enabled, unit="rec", desc="evaluate", dynamic_ncols=True)


def exit_with_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """A worker process's initializer: a daemon thread ends the worker once ``parent_pid`` is no
    longer its parent (killed: ``kill``, a job scheduler's time limit), instead of running on,
    orphaned, through the recording it holds (a pool's workers outlive a parent killed by a signal
    it cannot catch).

    Parameters
    ----------
    parent_pid : int
        The pool's process id (``os.getpid()`` in the parent).
    period_s : float
        How often the thread checks, s.

    Returns
    -------
    None
        The thread is started; the worker exits with status 1 when its parent changes.
    """
    import threading

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(period_s)

    threading.Thread(target=watch, name="pdrkit-exit-with-parent", daemon=True).start()


def local_pool(jobs: int):
    """The local worker processes of ``pdrkit evaluate`` and ``pdrkit batch``: ``jobs`` spawned
    processes (a forked one would inherit the parent's threads and locks), each ending when its
    parent goes (:func:`exit_with_parent`).

    Parameters
    ----------
    jobs : int
        Number of worker processes, >= 1.

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
        Not yet entered (use it in a ``with`` block).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                               initializer=exit_with_parent, initargs=(os.getpid(),))


def _run_pool(entries, order, jobs, profile, heading_options, results, bar):
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    with local_pool(jobs) as pool:
        futures = {pool.submit(evaluate_entry, (entries[i], profile, heading_options)): i for i in order}
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except BrokenProcessPool as e:
                results[i] = _crash_row(entries[i], f"worker process died ({e})")
            except Exception as e:  # noqa: BLE001
                results[i] = _crash_row(entries[i], _error_text(e))
            bar.set_postfix_str(entries[i].rel[-40:], refresh=False)
            bar.update()


def _crash_row(entry, message):
    row = {c: NAN for c in columns()}
    row.update(path=entry.rel, source=entry.source, status="error", error=message, notes="")
    return Evaluation(row)


def results_frame(evaluations):
    """The rows as a pandas DataFrame with the :func:`columns` first, then any extra columns.

    The extra columns (the phone's step counters) come after the pedometer's columns, the
    per-heading-source position columns (``aligned_p75_*``, ``pos_p75_*``) before ``notes``, last.

    Parameters
    ----------
    evaluations : iterable of Evaluation or dict
        Evaluations, or their ``row`` dicts.

    Returns
    -------
    pandas.DataFrame
        One row per evaluation, in order; a column a row does not have is nan there.
    """
    import pandas as pd

    rows = [e.row if isinstance(e, Evaluation) else e for e in evaluations]
    base = columns()
    extra = sorted({k for r in rows for k in r} - set(base))
    by_source = [c for c in extra if c.startswith(("aligned_p75_", "pos_p75_"))]
    counters = [c for c in extra if c not in by_source]
    # Phone step counters go right after the pedometer's columns, per-heading-source positions last.
    cols = base[: base.index("distance_true_m")] + counters + base[base.index("distance_true_m"):-1] + by_source + ["notes"]
    return pd.DataFrame(rows).reindex(columns=cols)


def write_results(evaluations, out_dir, *, command: str = "") -> tuple[Path, Path]:
    """Write ``results.csv`` and ``summary.md`` into ``out_dir``; returns their paths.

    Parameters
    ----------
    evaluations : iterable of Evaluation or dict
        As :func:`results_frame` takes them.
    out_dir : str or path-like
        Created (with its parents) when missing; existing files are overwritten.
    command : str
        The command line, quoted at the top of ``summary.md`` (:func:`summary_markdown`).

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        ``results.csv`` (floats with 4 decimals) and ``summary.md``.

    Raises
    ------
    PdrkitError
        ``out_dir`` cannot be created.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PdrkitError(f"{out}: cannot create output folder ({e.strerror})") from e
    df = results_frame(evaluations)
    csv = out / "results.csv"
    df.to_csv(csv, index=False, float_format="%.4f")
    md = out / "summary.md"
    md.write_text(summary_markdown(df, command=command))
    return csv, md


# --------------------------------------------------------------------------------------------------
# Summary


def _fmt(x, spec=".1f"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _med_worst(series, *, absolute=True):
    import pandas as pd

    s = pd.to_numeric(series, errors="coerce").dropna()
    if absolute:
        s = s.abs()
    if s.empty:
        return "-"
    return f"{_fmt(float(s.median()))} / {_fmt(float(s.max()))} ({s.size})"


def summary_markdown(df, *, command: str = "") -> str:
    """Markdown summary of a results table: medians and worst cases by source and placement.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`results_frame` (one row per recording, the ``results.csv`` columns).
    command : str
        The command line that made it, quoted at the top when given.

    Returns
    -------
    str
        The ``summary.md`` text: an overview table, then sections for distance by estimator, the
        phone's step counters, positions at waypoints, heading against the phone's orientation, the
        worst step counts and the failed recordings (each only when it has rows), and the time per
        recording.
    """
    import pandas as pd

    df = df.copy()
    default = StepLengthProfile().default_method
    df["group_placement"] = df["placement"].fillna("").astype(str).map(lambda p: PLACEMENT_GROUPS.get(p, p))
    ok = df[df["status"] == "ok"]
    lines = _summary_overview(df, ok, default, command)
    lines += _summary_distance(ok)
    lines += _summary_step_counters(df, ok)
    lines += _summary_positions(ok)
    lines += _summary_routes(ok)
    lines += _summary_orientation(ok)
    lines += _summary_worst_steps(ok)
    lines += _summary_failed(df)
    elapsed = pd.to_numeric(df["elapsed_s"], errors="coerce")
    lines.append(f"Time per recording: median {_fmt(float(elapsed.median()), '.2f')} s, "
                 f"max {_fmt(float(elapsed.max()), '.2f')} s.")
    return "\n".join(lines) + "\n"


def _summary_overview(df, ok, default: str, command: str) -> list:
    """Title, command, counts and the table by source and placement (plus the **all** row)."""
    lines = ["# pdrkit evaluation summary", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        f"{len(df)} recordings with truth, {len(ok)} evaluated, {len(df) - len(ok)} failed. "
        f"Cells are **median / worst (n)** of absolute errors; distance is the default estimator "
        f"(`{default}`). Positions are metres; landmark columns are the 75th percentile of the "
        "horizontal error at the waypoints, as is and after the best rigid 2-D alignment.",
        "",
        "| source | placement | n | steps err % | distance err % | turn err deg | GPS leg heading err deg "
        "| landmark p75 m | aligned p75 m | drift % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (src, place), g in ok.groupby(["source", "group_placement"], sort=True):
        lines.append(_overview_line(src, place, g, default))
    lines.append(_overview_line("**all**", "", ok, default))
    lines.append("")
    return lines


def _overview_line(name, place, g, default: str) -> str:
    leg = g["gps_leg_mean_abs_error_deg"].where(g["gps_leg_mean_abs_error_deg"].notna(),
                                                 g["gps_leg_debiased_mean_abs_error_deg"])
    return (f"| {name} | {place} | {len(g)} | {_med_worst(g['steps_error_pct'])} | "
            f"{_med_worst(g[f'dist_{default}_error_pct'])} | {_med_worst(g['turn_mean_abs_error_deg'])} | "
            f"{_med_worst(leg)} | {_med_worst(g['pos_p75_m'])} | {_med_worst(g['aligned_p75_m'])} | "
            f"{_med_worst(g['drift_pct'].where(g['drift_pct'].notna(), g['aligned_drift_pct']))} |")


def _section(title: str, intro: str, columns: list, rows: list) -> list:
    """A markdown section: heading, one paragraph, and a table of ``rows`` (already formatted)."""
    return [f"## {title}", "", intro, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns),
            *rows, ""]


def _summary_distance(ok) -> list:
    """Distance error by estimator, by source and distance reference."""
    dist = ok[ok["distance_true_m"].notna()]
    if not len(dist):
        return []
    methods = _method_names()
    rows = [f"| {src} | {ref} | " + " | ".join(_med_worst(g[f'dist_{m}_error_pct']) for m in methods) + " |"
            for (src, ref), g in dist.groupby(["source", "distance_ref"], sort=True)]
    rows.append("| **all** | | " + " | ".join(_med_worst(dist[f'dist_{m}_error_pct']) for m in methods) + " |")
    return _section("Distance error by estimator (default profile)",
                    "Median / worst absolute error, percent (n recordings). `truth`: the sidecar's distance; "
                    "`waypoints`: straight segments between consecutive waypoints on one floor.",
                    ["source", "reference", *methods], rows)


def _summary_step_counters(df, ok) -> list:
    """pdrkit's step count against the phone's own step counters (signed percent)."""
    counters = [c[len("steps_"):-len("_error_pct")] for c in df.columns
                if c.startswith("steps_") and c.endswith("_error_pct") and c != "steps_error_pct"]
    if not counters:
        return []
    rows = []
    have = ok[ok[[f"steps_{c}_error_pct" for c in counters]].notna().any(axis=1)]
    for _, r in have.iterrows():
        cells = [f"{_fmt(r[f'steps_{c}'], '.0f')} ({_fmt(r[f'steps_{c}_error_pct'], '+.1f')})" for c in counters]
        rows.append(f"| {r['path']} | {_fmt(r['steps_true'], '.0f')} | {_fmt(r['steps_est'], '.0f')} "
                    f"({_fmt(r['steps_error_pct'], '+.1f')}) | " + " | ".join(cells) + " |")
    return _section("Step counts: pdrkit against the phone's own counters", "Signed error, percent of the true count.",
                    ["recording", "true", "pdrkit", *counters], rows)


def _summary_positions(ok) -> list:
    """Position errors at waypoints and landmarks, one row per recording."""
    pos = ok[ok["aligned_p75_m"].notna()]
    if not len(pos):
        return []
    rows = []
    for _, r in pos.iterrows():
        drift = r["drift_pct"] if np.isfinite(r["drift_pct"]) else r["aligned_drift_pct"]
        alt = " / ".join(_fmt(r.get(f"aligned_p75_{n}_m", NAN)) for n in OTHER_HEADING_SOURCES)
        rows.append(f"| {r['path']} | {r['wp_frame']} | {_fmt(r['wp_n'], '.0f')} | {r['heading_reference']} | "
                    f"{_fmt(r['pos_p75_m'])} | {_fmt(r['pos_max_m'])} | {_fmt(r['aligned_p75_m'])} | "
                    f"{_fmt(r['aligned_max_m'])} | {_fmt(r['alignment_rotation_deg'], '+.0f')} | {_fmt(drift)} | "
                    f"{_fmt(r['ate_m'])} | {alt} |")
    return _section("Position at waypoints and landmarks",
                    "Metres; `as is` needs a north-aligned frame and an absolute heading; `rot` is the rotation "
                    "of the best alignment (degrees, positive clockwise); drift = final error / path length "
                    "(as is, or after alignment when as-is is undefined); ATE = RoNIN's, after alignment.",
                    ["recording", "frame", "n", "heading", "p75 as is", "max as is", "p75 aligned", "max aligned",
                     "rot deg", "drift %", "ATE m", "p75 aligned, heading from mag / gyro / phone"], rows)


#: A route of the IPIN 2023 dev loops is the trial number of ``...Trial<NN>_repetition<MM>...``.
ROUTE_PATTERN = re.compile(r"Trial(\d+)_repetition(\d+)")


#: Issue 12's check: a fused track worse than the gyroscope-only track by more than this, aligned, m.
WORSE_THAN_GYRO_M = 0.3
#: The columns the route table reads.
ROUTE_COLUMNS = ("pos_p75_m", "aligned_p75_m", "aligned_p75_gyroscope_m", "pos_p75_orientation_m",
                 "aligned_p75_orientation_m", "heading_method")


def route_of(path) -> str | None:
    """Route (trial number, e.g. ``"04"``) of an IPIN 2023 loop's file name, or None.

    Parameters
    ----------
    path : str or path-like
        Only its last component is searched for ``Trial<NN>_repetition<MM>``.

    Returns
    -------
    str or None
        The digits after ``Trial``, as written.
    """
    m = ROUTE_PATTERN.search(Path(str(path)).name)
    return None if m is None else m.group(1)


def _summary_routes(ok) -> list:
    """Landmark errors of the IPIN-style loops by route: fused against gyroscope-only and orientation-only."""
    pos = ok[ok["aligned_p75_m"].notna()].copy()
    pos["route"] = [route_of(p) for p in pos["path"]]
    pos = pos[pos["route"].notna()]
    if not len(pos):
        return []
    # the per-source columns exist only when some recording had that source
    pos = pos.reindex(columns=[*pos.columns, *(c for c in ROUTE_COLUMNS if c not in pos.columns)])
    pos["worse"] = _numeric(pos["aligned_p75_m"]) - _numeric(pos["aligned_p75_gyroscope_m"])
    rows = []
    for route, g in list(pos.groupby("route", sort=True)) + [("**all**", pos)]:
        methods = ", ".join(sorted({str(m) for m in g["heading_method"].dropna() if str(m)})) or "-"
        rows.append(f"| {route} | {len(g)} | {methods} | {_fmt(g['pos_p75_m'].median(), '.2f')} | "
                    f"{_fmt(g['aligned_p75_m'].median(), '.2f')} | {_fmt(g['aligned_p75_gyroscope_m'].median(), '.2f')} | "
                    f"{_fmt(g['pos_p75_orientation_m'].median(), '.2f')} / {_fmt(g['aligned_p75_orientation_m'].median(), '.2f')} | "
                    f"{int((g['worse'] > WORSE_THAN_GYRO_M).sum())} |")
    return _section("Heading by route (loops named `Trial<NN>_repetition<MM>`)",
                    "Landmark 75th-percentile error, metres, medians over each route's loops, with the heading the run used "
                    "(`heading method`; by default `HeadingSettings()`, the RTS smoother whose settings `pdrkit heading-cv` chose by "
                    "leave-one-route-out cross-validation; `docs/accuracy.md`). Last column: loops where the fused "
                    f"track is worse than the gyroscope-only track by more than {WORSE_THAN_GYRO_M:g} m aligned.",
                    ["route", "loops", "heading method", "fused as is", "fused aligned", "gyroscope only aligned",
                     "orientation only as is / aligned", "fused worse than gyroscope"], rows)


def _numeric(series):
    """``series`` as floats (non-numbers NaN)."""
    import pandas as pd

    return pd.to_numeric(series, errors="coerce")


def _summary_orientation(ok) -> list:
    """The fused heading against the phone's own orientation, one row per recording."""
    ori = ok[ok["orient_median_abs_diff_deg"].notna()]
    if not len(ori):
        return []
    rows = [f"| {r['path']} | {r['heading_reference']} | {_fmt(r['orient_median_abs_diff_deg'])} | "
            f"{_fmt(r['orient_p95_abs_diff_deg'])} | {_fmt(r['orient_mean_diff_deg'], '+.1f')} | "
            f"{_fmt(r['orient_debiased_median_abs_diff_deg'])} |" for _, r in ori.iterrows()]
    return _section("Heading against the phone's own orientation",
                    "Where the truth's reference is the phone's orientation (a weak reference): absolute "
                    "difference of the fused heading from it, degrees.",
                    ["recording", "heading", "median", "95th percentile", "mean offset", "median without the offset"],
                    rows)


def _summary_worst_steps(ok) -> list:
    """The 8 recordings with the largest absolute step-count error."""
    worst = ok[ok["steps_error_pct"].notna()].copy()
    if not len(worst):
        return []
    worst["abs"] = worst["steps_error_pct"].abs()
    lines = ["## Worst step counts", "", "| recording | true | detected | error % |", "|---|---|---|---|"]
    for _, r in worst.sort_values("abs", ascending=False).head(8).iterrows():
        lines.append(f"| {r['path']} | {_fmt(r['steps_true'], '.0f')} | {_fmt(r['steps_est'], '.0f')} | "
                     f"{_fmt(r['steps_error_pct'], '+.1f')} |")
    lines.append("")
    return lines


def _summary_failed(df) -> list:
    """The recordings that could not be evaluated, with their error."""
    failed = df[df["status"] != "ok"]
    if not len(failed):
        return []
    lines = ["## Failed recordings", "", "| recording | error |", "|---|---|"]
    for _, r in failed.iterrows():
        lines.append(f"| {r['path']} | {str(r['error']).replace('|', '/')} |")
    lines.append("")
    return lines


# --------------------------------------------------------------------------------------------------
# Step-length cross-validation


def cross_validate_step_length(walks, *, methods=None) -> list[dict]:
    """Leave-one-source-out and leave-one-walk-out cross-validation of the step-length models.

    For every walk and method, the distance is predicted (a) by the default profile, (b) by a
    profile fitted (:func:`pdrkit.step_length.fit_profile`) on all walks of **other** sources, and
    (c) by a profile fitted on all **other walks** (same source included).

    Parameters
    ----------
    walks : list of DistanceWalk
    methods : sequence of str, optional
        Default :data:`pdrkit.step_length.METHODS`.

    Returns
    -------
    list of dict
        One per (walk, method, scheme): ``walk``, ``source``, ``reference``, ``method``, ``scheme``
        (``default``, ``loso``, ``loo``), ``n_train``, ``steps``, ``true_m``, ``est_m``, ``error_pct``.
    """
    methods = tuple(methods or METHODS)
    walks = [w for w in walks if w.steps is not None and w.steps.count >= 2]
    out = []
    default = StepLengthProfile()
    profiles: dict = {}

    def fitted(train_idx):
        key = tuple(train_idx)
        if key not in profiles:
            train = [walks[j] for j in train_idx]
            profiles[key] = fit_profile([(w.steps, w.distance_m) for w in train], names=tuple(w.name for w in train))
        return profiles[key]

    for i, w in enumerate(walks):
        schemes = [("default", default, 0)]
        loso = [j for j, v in enumerate(walks) if v.source != w.source]
        if loso:
            schemes.append(("loso", fitted(loso), len(loso)))
        loo = [j for j in range(len(walks)) if j != i]
        if loo:
            schemes.append(("loo", fitted(loo), len(loo)))
        for scheme, prof, n_train in schemes:
            for m in methods:
                est = float(np.sum(step_lengths(w.steps, prof, method=m)))
                out.append(dict(walk=w.name, source=w.source, reference=w.reference, method=m, scheme=scheme,
                                n_train=n_train, steps=w.steps.count, true_m=w.distance_m, est_m=est,
                                error_pct=_pct(est, w.distance_m)))
    return out


def cv_markdown(cv_rows) -> str:
    """Markdown tables of :func:`cross_validate_step_length` results.

    Parameters
    ----------
    cv_rows : list of dict
        :func:`cross_validate_step_length`'s rows (``walk``, ``source``, ``method``, ``scheme``,
        ``error_pct``...).

    Returns
    -------
    str
        A table of median / worst absolute distance error (percent) per scheme and method, and one
        of the leave-one-source-out median per held-out source; a one-line text without rows.
    """
    import pandas as pd

    if not cv_rows:
        return "No walk with a known distance: no step-length cross-validation.\n"
    df = pd.DataFrame(cv_rows)
    df["abs"] = df["error_pct"].abs()
    methods = list(dict.fromkeys(df["method"]))
    n_walks = df["walk"].nunique()
    lines = [
        "## Step length: cross-validation",
        "",
        f"{n_walks} walks with a known distance from {df['source'].nunique()} sources "
        f"({', '.join(f'{s}: {g.walk.nunique()}' for s, g in df.groupby('source'))}). "
        "Cells: median / worst absolute distance error, percent. `default`: the default profile; "
        "`loso`: fitted on the walks of all other sources; `loo`: fitted on all other walks.",
        "",
        "| scheme | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for scheme in ("default", "loso", "loo"):
        g = df[df["scheme"] == scheme]
        if g.empty:
            continue
        cells = []
        for m in methods:
            a = g[g["method"] == m]["abs"]
            cells.append(f"{a.median():.1f} / {a.max():.1f}" if len(a) else "-")
        lines.append(f"| {scheme} | " + " | ".join(cells) + " |")
    lines += ["", "Leave-one-source-out, median absolute error by held-out source, percent (walks):", "",
              "| held-out source | walks | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    loso = df[df["scheme"] == "loso"]
    for src, g in loso.groupby("source"):
        cells = [f"{g[g['method'] == m]['abs'].median():.1f}" for m in methods]
        lines.append(f"| {src} | {g['walk'].nunique()} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines) + "\n"


def write_cv(cv_rows, out_dir) -> list[Path]:
    """Write ``step_length_cv.csv`` and ``step_length_cv.md``.

    Parameters
    ----------
    cv_rows : list of dict
        :func:`cross_validate_step_length`'s rows.
    out_dir : str or path-like
        Created (with its parents) when missing; existing files are overwritten.

    Returns
    -------
    list of pathlib.Path
        The CSV (floats with 4 decimals) and the markdown (:func:`cv_markdown`).
    """
    import pandas as pd

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p1, p2 = out / "step_length_cv.csv", out / "step_length_cv.md"
    pd.DataFrame(cv_rows).to_csv(p1, index=False, float_format="%.4f")
    p2.write_text(cv_markdown(cv_rows))
    return [p1, p2]


def update_doc_block(doc_path, name: str, body: str) -> Path:
    """Replace the text between ``<!-- name:begin -->`` and ``<!-- name:end -->`` in a markdown file
    (appending the block when the markers are absent).

    The begin marker written is ``<!-- name:begin (generated; do not edit by hand) -->``; any text
    after ``:begin`` in an existing marker is accepted.  A missing file is created, starting with
    ``# Accuracy``.

    Parameters
    ----------
    doc_path : str or path-like
        The markdown file, rewritten in place.
    name : str
        The block's name in its markers.
    body : str
        The block's new text (trailing whitespace removed).

    Returns
    -------
    pathlib.Path
        ``doc_path``.
    """
    import re

    p = Path(doc_path)
    begin, end = f"<!-- {name}:begin (generated; do not edit by hand) -->", f"<!-- {name}:end -->"
    text = p.read_text() if p.exists() else "# Accuracy\n"
    new = f"{begin}\n{body.rstrip()}\n{end}"
    pat = re.compile(r"<!-- " + re.escape(name) + r":begin[^\n]*-->.*?" + re.escape(end), flags=re.S)
    text = pat.sub(lambda _: new, text) if pat.search(text) else text.rstrip("\n") + "\n\n" + new + "\n"
    p.write_text(text)
    return p


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))
