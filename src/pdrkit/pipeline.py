"""The whole job on one recording: steps, step lengths, distance, heading, track, GPS comparison.

:func:`run` computes (no files; :func:`pdrkit.outputs.write_outputs` writes them).  Each stage is a
function of what it needs that returns its values, with what it could not do and why (``skipped``);
only :func:`run` assembles the :class:`RunResult`.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from . import geo
from .floors import FloorEstimate, floors_of_recording
from .gps_calibration import GpsCalibration, GpsCalibrationSettings, choose_lengths
from .heading import HEADING_SOURCES, HeadingEstimate, estimate_heading, heading_streams
from .metrics import compare_tracks_with_gps, has_as_is_errors
from .path import anchor_tracks, source_tracks
from .arrays import json_values
from .errors import PdrkitError
from .recording import Recording
from .sanity import notes as sanity_notes
from .sanity import reader_notes
from .step_length import METHODS, StepLengthProfile, integrated_distance, step_features, step_lengths
from .steps import StepDetection, StepSettings, detect_steps, detect_steps_linear

__all__ = ["RunResult", "StepsStage", "TrackStage", "run", "steps_stage", "heading_stage", "track_stage", "floor_stage"]


@dataclass
class RunResult:
    """Everything :func:`run` computed.  Arrays in SI units; headings in radians."""

    recording: Recording
    profile: StepLengthProfile
    steps: StepDetection | None = None
    lengths_m: dict = field(default_factory=dict)
    integrated_t_s: np.ndarray | None = None
    integrated_m: np.ndarray | None = None
    heading: HeadingEstimate | None = None
    tracks: dict = field(default_factory=dict)
    origin: dict | None = None
    gps_comparison: dict | None = None
    floors: FloorEstimate | None = None
    skipped: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)
    #: Lengths used for ``distance_m`` and the track (the default method's, or GPS-calibrated), m.
    used_lengths_m: np.ndarray | None = None
    #: Where ``used_lengths_m`` came from: ``profile``, ``gps-calibrated`` or ``default``.
    distance_source: str | None = None
    #: The recording's GPS self-calibration (:mod:`pdrkit.gps_calibration`), or None.
    gps_calibration: GpsCalibration | None = None

    @property
    def default_method(self) -> str:
        return self.profile.default_method

    @property
    def step_lengths_m(self) -> np.ndarray:
        """Length of each step as used for ``distance_m`` and the tracks, m."""
        if self.used_lengths_m is not None:
            return self.used_lengths_m
        return self.lengths_m[self.default_method]

    @property
    def step_count(self) -> int:
        return 0 if self.steps is None else self.steps.count

    def distance_by_method(self) -> dict:
        """Total distance of every estimator, m (None for those not computed: no steps, or no
        accelerometer for ``integrated``)."""
        out = {m: float(np.sum(self.lengths_m[m])) if m in self.lengths_m else None for m in METHODS}
        out["integrated"] = float(self.integrated_m[-1]) if self.integrated_m is not None and self.integrated_m.size else None
        return out

    def summary(self) -> dict:
        """The content of ``summary.json`` (before its numbers are rounded to 6 decimals): plain
        values, lists and dicts, with ``None`` for a number that is not finite (strict JSON has no
        NaN), so ``json.dumps(res.summary(), allow_nan=False)`` works on every result."""
        rec = self.recording
        by = self.distance_by_method()
        h = self.heading
        out = {
            "recording": rec.source,
            "format": rec.format,
            "steps": self.step_count,
            "distance_m": float(np.sum(self.step_lengths_m)) if self.steps is not None else None,
            "distance_method": self.default_method,
            "distance_source": self.distance_source,
            "distance_by_method_m": by,
            "duration_s": round(rec.duration_s, 3),
            "step_frequency_hz": None if not self.step_count or not np.isfinite(self.steps.step_frequency_hz)
            else round(float(self.steps.step_frequency_hz), 3),
            "streams": [{"name": s["name"], "samples": s["samples"], "rate_hz": s["rate_hz"]} for s in rec.summary()["streams"]],
            "gps_fixes": 0 if rec.gps is None else len(rec.gps),
            "heading_reference": getattr(h, "reference", None),
            "heading_method": getattr(h, "method", None),
            "declination_deg": getattr(h, "declination_deg", None),
            "profile": {"fitted_on": list(self.profile.fitted_on)} if self.profile.fitted_on else "defaults",
            "profile_notes": list(self.profile.notes),
            "skipped": list(self.skipped),
            "notes": list(self.notes) + list(getattr(h, "notes", []) or []),
        }
        if self.origin:
            out["origin"] = self.origin
        if self.gps_calibration is not None:
            out["gps_calibration"] = _calibration_summary(self.gps_calibration, self.distance_source)
        if self.gps_comparison is not None:
            out["gps_comparison"] = self.gps_comparison
        if self.floors is not None:
            out["floors"] = self.floors.summary()
        out["timings_s"] = {k: round(v, 4) for k, v in self.timings_s.items()}
        return json_values(out)


#: What ``heading_options`` may hold: :func:`pdrkit.heading.estimate_heading`'s keywords.
HEADING_OPTIONS = tuple(inspect.signature(estimate_heading).parameters)[1:]


def _check_run_arguments(rec, profile, heading_options, step_settings, gps_calibration) -> None:
    """:func:`run`'s arguments of the wrong kind, refused with the one that is (a path for a
    Recording, a dict for settings: each failed deep inside, or only on a recording with GPS)."""
    if not isinstance(rec, Recording):
        hint = " (pdrkit.read(path) reads one)" if isinstance(rec, (str, bytes)) or hasattr(rec, "__fspath__") else ""
        raise PdrkitError(f"'rec' must be a Recording{hint}; got {type(rec).__name__}")
    for name, value, kind, hint in (("profile", profile, StepLengthProfile, " (pdrkit.step_length.load_profile reads one)"),
                                    ("step_settings", step_settings, StepSettings, ""),
                                    ("gps_calibration", gps_calibration, GpsCalibrationSettings, "")):
        if value is not None and not isinstance(value, kind):
            raise PdrkitError(f"'{name}' must be a {kind.__name__}{hint}; got {type(value).__name__}")
    if heading_options is not None:
        if not isinstance(heading_options, Mapping):
            raise PdrkitError(f"'heading_options' must be a dict of estimate_heading's keywords ({', '.join(HEADING_OPTIONS)}); "
                              f"got {type(heading_options).__name__}")
        unknown = sorted(set(heading_options) - set(HEADING_OPTIONS))
        if unknown:
            raise PdrkitError(f"'heading_options' has unknown key(s) {', '.join(map(repr, unknown))}; "
                              f"expected some of {', '.join(HEADING_OPTIONS)}")


def run(
    rec: Recording,
    *,
    profile: StepLengthProfile | None = None,
    heading_options: dict | None = None,
    step_settings: StepSettings | None = None,
    gps_calibration: GpsCalibrationSettings | None = None,
    keep_step_signals: bool = True,
) -> RunResult:
    """Run the pipeline on a recording.

    Parameters
    ----------
    rec : Recording
    profile : StepLengthProfile, optional
        Step-length parameters (``pdrkit calibrate``); documented defaults otherwise.
    heading_options : dict, optional
        Keyword arguments of :func:`pdrkit.heading.estimate_heading` (magnetometer calibration,
        declination, location, noise).
    step_settings : StepSettings, optional
        Pedometer tuning.
    gps_calibration : GpsCalibrationSettings, optional
        Settings of the GPS self-calibration of the step length
        (:func:`pdrkit.gps_calibration.choose_lengths`): without a calibrated profile, a trusted
        gain from the recording's GPS scales the default model's lengths (``distance_source``
        ``gps-calibrated``).
    keep_step_signals : bool
        Keep the step detector's resampled signals (``StepDetection.signal_t_s``, ``signal_mps2``,
        ``raw_mps2``: three float arrays of the resampled length, 82 MiB at ten hours at 100 Hz),
        which only the pedometer figure and the report draw.  False leaves them empty once the
        step lengths are computed, before the heading (`pdrkit run --no-figures`); every number of
        the result is the same, but ``step_lengths`` cannot compute other lengths from its
        ``steps`` (a PdrkitError says so).

    Returns
    -------
    RunResult
    """
    _check_run_arguments(rec, profile, heading_options, step_settings, gps_calibration)
    profile = profile or StepLengthProfile()
    st = steps_stage(rec, profile, step_settings)
    if not keep_step_signals and st.steps is not None:
        none = np.empty(0)
        st = replace(st, steps=replace(st.steps, signal_t_s=none, signal_mps2=none, raw_mps2=none))
    timings = dict(st.timings_s)
    tick = time.perf_counter()
    heading, heading_skipped = heading_stage(rec, heading_options or {})
    timings["heading"] = time.perf_counter() - tick
    choice, notes = None, list(st.notes)
    if st.steps is not None:
        tick = time.perf_counter()
        step_heading = None
        if heading is not None and st.steps.count:
            note = _steps_beyond_heading_note(st.steps.t_s, heading.t_s)
            if note:  # the chords of stretches with held headings would be short: the GPS fit uses path lengths
                notes.append(note)
            else:
                step_heading = heading.at(st.steps.t_s)
        choice = choose_lengths(st.steps.t_s, st.lengths_m[profile.default_method], rec.gps,
                                profile_calibrated=bool(profile.fitted_on), settings=gps_calibration,
                                step_heading_rad=step_heading)
        timings["distance"] += time.perf_counter() - tick
        if choice.note:
            notes.append(choice.note)
    tick = time.perf_counter()
    tr = track_stage(rec, st.steps, None if choice is None else choice.lengths_m, heading)
    timings["path"] = time.perf_counter() - tick
    tick = time.perf_counter()
    floors, floor_notes, floor_skipped = floor_stage(rec, st.steps)
    timings["floors"] = time.perf_counter() - tick
    return RunResult(
        recording=rec, profile=profile, steps=st.steps, lengths_m=st.lengths_m,
        integrated_t_s=st.integrated_t_s, integrated_m=st.integrated_m, heading=heading,
        tracks=tr.tracks, origin=tr.origin, gps_comparison=tr.gps_comparison,
        floors=floors, skipped=[*st.skipped, *heading_skipped, *tr.skipped, *floor_skipped, *_parts_left_out(rec)],
        notes=[*notes, *floor_notes, *reader_notes(rec), *sanity_notes(rec)], timings_s=timings,
        used_lengths_m=None if choice is None else choice.lengths_m,
        distance_source=None if choice is None else choice.source,
        gps_calibration=None if choice is None else choice.calibration,
    )


def floor_stage(rec: Recording, steps: StepDetection | None):
    """Floors from the barometer (:func:`pdrkit.floors.floors_of_recording`).

    Parameters
    ----------
    rec : Recording
        Its ``pressure`` stream (Pa) is used, and its sanity records (``metadata["sanity"]``) tell
        a barometer whose samples were all dropped from none.
    steps : StepDetection or None
        Detected steps; their times (``steps.t_s``, s) go to the floor estimate as ``step_t_s``
        (stairs or lift).  None: no step times.

    Returns
    -------
    floors : FloorEstimate or None
    notes : list of str
        What was done with the pressure samples (bad ones dropped, changes found).
    skipped : list of str
        Why there are no floors, when there are none: one ``"floors (up_m, floor): ..."`` entry,
        ``no usable barometer samples`` when there are notes or the sanity checks dropped pressure
        samples, else ``the recording has no barometer (pressure stream)``; empty with floors.
    """
    floors, notes = floors_of_recording(rec, step_t_s=None if steps is None else steps.t_s)
    skipped = []
    if floors is None:
        # a pressure stream the sanity checks emptied (every value out of range: a unit mistake) is a
        # barometer's, not a recording without one
        dropped = any(a.stream == "pressure" for a in rec.metadata.get("sanity", ()))
        skipped.append("floors (up_m, floor): " + ("no usable barometer samples" if notes or dropped
                                                  else "the recording has no barometer (pressure stream)"))
    return floors, notes, skipped


def _calibration_summary(cal: GpsCalibration, source) -> dict:
    """The ``gps_calibration`` block of ``summary.json``."""
    return {"used": source == "gps-calibrated", "trusted": bool(cal.trusted), "reason": cal.reason,
            "gain": cal.gain, "gain_sd": cal.gain_sd, "chi2_dof": cal.chi2_dof, "stretches": cal.n_stretches,
            "stretches_rejected": cal.n_stretches_rejected, "gps_distance_m": cal.gps_distance_m,
            "stretches_t_s": [[round(float(a), 3), round(float(b), 3)] for a, b in cal.stretches_t_s],
            "median_accuracy_m": cal.median_accuracy_m, "measure": cal.measure,
            "fixes_dropped": dict(cal.fixes.dropped) if cal.fixes is not None else {}}


@dataclass(frozen=True)
class StepsStage:
    """What :func:`steps_stage` computed.

    Attributes
    ----------
    steps : StepDetection or None
        None without an accelerometer stream of 16 samples or more.
    lengths_m : dict of str to ndarray, shape (n_steps,)
        Step lengths by estimator (:data:`pdrkit.step_length.METHODS`), m; empty without steps.
    integrated_t_s, integrated_m : ndarray, shape (m,), or None
        Integrated distance over time (s, m); None without gravity-inclusive acceleration.
    skipped, notes : tuple of str
        ``"what: why"`` entries, in the order they arose.
    timings_s : dict of str to float
        ``steps`` and ``distance`` wall times, s (when computed).
    """

    steps: StepDetection | None = None
    lengths_m: dict = field(default_factory=dict)
    integrated_t_s: np.ndarray | None = None
    integrated_m: np.ndarray | None = None
    skipped: tuple = ()
    notes: tuple = ()
    timings_s: dict = field(default_factory=dict)


def steps_stage(rec: Recording, profile: StepLengthProfile, step_settings: StepSettings | None = None) -> StepsStage:
    """Steps (gravity-inclusive accelerometer, else linear acceleration), their lengths by every
    estimator, and the integrated distance.

    Parameters
    ----------
    rec : Recording
    profile : StepLengthProfile
    step_settings : StepSettings, optional

    Returns
    -------
    StepsStage
    """
    tick = time.perf_counter()
    acc = rec.accelerometer
    lin = rec.get("linear_acceleration") if acc is None else None
    stream = acc if acc is not None else lin
    if stream is None:
        return StepsStage(skipped=("steps: the recording has no accelerometer stream", "distance: needs steps"))
    if len(stream) < 16:
        return StepsStage(skipped=(f"steps: only {len(stream)} accelerometer sample(s)",))
    skipped, notes = [], []
    if acc is not None:
        steps = detect_steps(acc.t_s, acc.values, settings=step_settings)
    else:
        steps = detect_steps_linear(lin.t_s, lin.values, settings=step_settings)
        notes.append("steps: from linear acceleration (no gravity-inclusive accelerometer)")
    timings = {"steps": time.perf_counter() - tick}
    tick = time.perf_counter()
    feats = step_features(steps)
    lengths = {m: step_lengths(steps, profile, method=m, features=feats) for m in METHODS}
    integrated_t_s = integrated_m = None
    if acc is not None:
        integrated_t_s, integrated_m = integrated_distance(acc.t_s, acc.values)
        note = _integrated_drift_note(float(integrated_m[-1]) if integrated_m.size else 0.0,
                                      float(np.sum(lengths[profile.default_method])))
        if note:
            notes.append(note)
    else:
        skipped.append("integrated distance: needs gravity-inclusive acceleration")
    timings["distance"] = time.perf_counter() - tick
    return StepsStage(steps, lengths, integrated_t_s, integrated_m, tuple(skipped), tuple(notes), timings)


def _parts_left_out(rec: Recording) -> list[str]:
    """``skipped`` entries for the samples the sanity layer left out beyond a long gap (rule 4: the
    part of a stream holding the most samples is kept), so that a run says it used part of the
    recording (the notes give the same with the rest of the sanity actions)."""
    return [f"{a.stream}: {a.count} samples beyond a long gap not used ({a.detail})"
            for a in rec.metadata.get("sanity", ()) if a.kind == "outside the main part"]


#: Steps up to this long before the heading's first time or after its last take its end value
#: without a note, s (less than a step: the streams start and stop a few samples apart).
HEADING_SPAN_TOLERANCE_S = 0.5


def _steps_beyond_heading_note(step_t_s, heading_t_s) -> str | None:
    """A note when steps lie beyond the heading's time span (it covers only the time all its
    heading streams cover, e.g. the gyroscope and the magnetometer together): those steps, and the
    track there, take the heading at its nearer end, so a turn there is lost.  None when every
    step is within :data:`HEADING_SPAN_TOLERANCE_S` of the span (or there is no heading sample)."""
    if not len(heading_t_s):
        return None
    t0, t1 = float(heading_t_s[0]), float(heading_t_s[-1])
    t = np.asarray(step_t_s, float)
    before = int(np.count_nonzero(t < t0 - HEADING_SPAN_TOLERANCE_S))
    after = int(np.count_nonzero(t > t1 + HEADING_SPAN_TOLERANCE_S))
    if not before and not after:
        return None
    parts = [f"{n} {w}" for n, w in ((before, "before it"), (after, "after it")) if n]
    return (f"heading: covers {t0:.1f}-{t1:.1f} s only (the time all its heading streams cover); "
            f"{' and '.join(parts)} of the {t.size} steps take the heading at its nearer end (a turn there is lost), "
            "and the GPS self-calibration compares path lengths, not displacements")


#: ``distance_by_method_m["integrated"]`` more than this many times the default estimator's distance
#: (or less than its inverse) is noted as drift.
INTEGRATED_DRIFT_FACTOR = 2.0
#: With no steps, an integrated distance of this many metres or more is noted as drift (the phone
#: was not walked: a metre is already more than a still phone's noise gives in seconds).
INTEGRATED_DRIFT_NO_STEPS_M = 1.0


def _integrated_drift_note(integrated_m: float, default_m: float) -> str | None:
    """A note when the double integration's distance is far from the steps' (it drifts: the seed's
    algorithm 3, kept to show it), else None."""
    if not np.isfinite(integrated_m):
        return None
    if default_m <= 0:  # no steps: whatever it integrated is drift (a still phone gave 146 m, unnoted)
        if integrated_m < INTEGRATED_DRIFT_NO_STEPS_M:
            return None
        return (f"integrated distance: {integrated_m:.0f} m with no steps counted: the double integration of "
                "acceleration drifts (tilt and sensor bias leak into it); shown for comparison, never used")
    ratio = integrated_m / default_m
    if 1 / INTEGRATED_DRIFT_FACTOR <= ratio <= INTEGRATED_DRIFT_FACTOR:
        return None
    return (f"integrated distance: {integrated_m:.0f} m, {ratio:.3g} times the steps' {default_m:.0f} m: the double "
            f"integration of acceleration drifts (tilt and sensor bias leak into it); shown for comparison, never used")


def heading_stage(rec: Recording, options: dict) -> tuple[HeadingEstimate | None, list[str]]:
    """The heading estimate, or the reason there is none.

    Parameters
    ----------
    rec : Recording
    options : dict
        Keyword arguments of :func:`pdrkit.heading.estimate_heading`.

    Returns
    -------
    heading : HeadingEstimate or None
        None when the recording has no usable gyroscope or magnetometer stream.
    skipped : list of str
        The estimate's own ``skipped`` entries, or the one reason there is no estimate.
    """
    if all(s is None for s in heading_streams(rec)):
        return None, ["heading: the recording has no gyroscope or magnetometer stream of 2 samples or more"]
    heading = estimate_heading(rec, **options)
    return heading, list(getattr(heading, "skipped", []) or [])


@dataclass(frozen=True)
class TrackStage:
    """What :func:`track_stage` computed.

    Attributes
    ----------
    tracks : dict of str to Track
        One per available heading source (:data:`pdrkit.heading.HEADING_SOURCES` order); local
        metres, through (0, 0) at the first GPS fix's time when there is GPS.
    origin : dict or None
        ``lat_deg``, ``lon_deg``, ``alt_m``, ``t_s``, ``source`` of the local origin (the first GPS
        fix); None without GPS or with a relative heading (the tracks are not geo-referenced).
    gps_comparison : dict or None
        :func:`pdrkit.metrics.compare_tracks_with_gps`; None without GPS or tracks.
    skipped : tuple of str
    """

    tracks: dict = field(default_factory=dict)
    origin: dict | None = None
    gps_comparison: dict | None = None
    skipped: tuple = ()


def track_stage(rec: Recording, steps: StepDetection | None, step_length_m, heading: HeadingEstimate | None,
                *, sampling: str = "interval_mean") -> TrackStage:
    """Tracks of every heading source, anchored on the first GPS fix, and their GPS comparison.

    Parameters
    ----------
    rec : Recording
        Its ``gps`` (may be None).
    steps : StepDetection or None
    step_length_m : ndarray, shape (n_steps,), or None
        The step lengths the run uses (the default estimator's, or GPS-calibrated), m.
    heading : HeadingEstimate or None
    sampling : {"instant", "interval_mean"}
        As in :func:`pdrkit.path.track_from_heading`.

    Returns
    -------
    TrackStage
    """
    has_gps = rec.gps is not None and len(rec.gps) > 0
    if steps is None or heading is None:
        why = "no steps" if steps is None else "no heading"
        skipped = [f"track: {why}"]
        if has_gps:  # the fixes are there, but the exports are of the track
            skipped.append(f"gps comparison and geo-referenced exports: no track ({why}), though the recording "
                           f"has {len(rec.gps)} GPS fixes")
        return TrackStage(skipped=tuple(skipped))
    tracks, skipped = source_tracks(steps.t_s, step_length_m, heading, HEADING_SOURCES, sampling=sampling)
    gps = rec.gps
    if gps is None or len(gps) == 0:
        skipped.append("gps comparison and geo-referenced exports: the recording has no GPS fixes")
        return TrackStage(tracks, skipped=tuple(skipped))
    lat0, lon0, alt0 = geo.gps_origin(gps)
    t_fix = float(gps.t_s[0])
    tracks = anchor_tracks(tracks, t_fix)
    origin = None
    if has_as_is_errors(heading.reference):
        origin = {"lat_deg": lat0, "lon_deg": lon0, "alt_m": alt0, "t_s": t_fix, "source": "first GPS fix"}
    else:
        # The tracks' rotation against north is unknown: no lat/lon, GeoJSON or GPX, and of the GPS
        # comparison only what does not depend on it (aligned errors, distances, loop closure).
        skipped.append("geo-referenced exports and as-is GPS errors: the heading is relative (no usable "
                       "compass), so the track's rotation against north is unknown; aligned errors are given")
    cmp = compare_tracks_with_gps(tracks, gps, heading) if tracks else None
    return TrackStage(tracks, origin, cmp, tuple(skipped))
