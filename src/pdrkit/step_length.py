"""Step length and distance: the seed's three estimators and the classic models, and their calibration.

Estimators (``method`` names used in profiles, ``steps.csv`` and ``summary.json``):

``fixed``
    Every step has the profile's ``fixed_length_m`` (the seed's algorithm 1).
``adaptive``
    The seed's algorithm 2: each step's peak acceleration relative to a reference peak (weight
    ``alpha``) and its duration relative to a reference duration (weight ``beta``) scale the mean step
    length, plus the shoe length::

        L_i = (alpha * a_i / a_ref + beta * d_i / d_ref) / 2 * mean_step_m + shoe_m

    The seed took ``a_ref`` and ``d_ref`` as the means of the walk itself, which makes every walk's
    average step the same; a calibrated profile stores the references of its calibration walks, so a
    brisker walk (harder steps) gets longer steps.  Without references the walk's own means are used,
    as the seed did.  (The report's Equations 1-2 attach alpha to duration; the project brief attaches
    alpha to acceleration.  We follow the brief; the seed's constants alpha 1.3, beta 0.8 are kept.)
``weinberg``
    ``L_i = K * (a_max - a_min) ** (1/4)`` (Weinberg 2002), the band-passed peak-to-trough amplitude,
    its extremes refined between samples (:func:`peak_to_trough`) so that a gain carries across
    sampling rates.
``kim``
    ``L_i = K * mean(|a|) ** (1/3)`` over the step (Kim et al. 2004), the mean absolute band-passed
    magnitude.
``cadence``
    ``L_i = c0 + c1 * f_i`` with ``f_i = 1 / d_i`` the step frequency, Hz.
``pendulum``
    The inverted-pendulum model (Zhao et al. 2017, the seed's reference 6):
    ``L_i = K * 2 * sqrt(2 l h_i - h_i^2)`` with ``l`` the leg length and ``h_i`` the vertical
    excursion of the body during the step, from double integration of the vertical acceleration
    over the step (see :func:`pendulum_heights`).
``integrated``
    The seed's algorithm 3: acceleration minus its median (gravity), integrated twice by cumulative
    trapezoid; the path length of the resulting position.  It drifts without bound and is reported
    to show that.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._dsp import cumulative_trapezoid, resample_poly_up
from .arrays import is_finite_real, row_blocks
from .errors import PdrkitError, read_json
from .steps import StepDetection

__all__ = [
    "METHODS",
    "StepLengthProfile",
    "step_features",
    "peak_to_trough",
    "step_lengths",
    "pendulum_heights",
    "integrated_distance",
    "fit_profile",
    "load_profile",
    "REFERENCE_HEIGHT_M",
    "height_prior",
]

#: Per-step methods; ``integrated`` is computed separately from the raw acceleration.
METHODS = ("fixed", "adaptive", "weinberg", "kim", "cadence", "pendulum")


@dataclass(frozen=True)
class StepLengthProfile:
    """Step-length parameters of a person (and phone placement).

    The defaults are what an uncalibrated user gets.  The gains of ``fixed``, ``weinberg``, ``kim``,
    ``cadence`` and ``pendulum`` are the least-squares fit (:func:`fit_profile`) on the 22 walks of
    known distance in the dev corpus, 2286 steps from 6 sources (people, phones, buildings): IPIN 2023
    ``getsensordata`` 8 walks (1043 steps), ``ms-indoor-2020`` 7 (418), ``tyrex`` 2 (280, motion
    capture), ``ipin2019-xml`` 1 (242), ``hcu-hamburg`` 1 (222), ``seed`` 3 (81); 15 of the 22
    distances are straight segments between waypoints, so slightly short of the walked path.  These
    are the walks ``pdrkit evaluate`` cross-validates (``step_length_cv.md``): a profile fitted on
    the other sources predicts a held-out source's walks with Weinberg at 8.7 % median absolute
    error, so expect about that from the defaults.  (Until 2026-12 the gains were fitted on the three
    seed walks alone, one walker: Weinberg 0.45, which overestimated the other sources' 19 walks by
    11 %, median.)  One walker's gain can still vary by 20 % between walks: the three seed walks
    want 0.445, the same walker's outdoor ``fieldwalk3.mat`` (10 Hz like two of them, the phone held
    flat in all) about 0.37 against its GPS speed integral, with twice the acceleration amplitude for
    steps of about the same length.  No feature tried explains that (cadence, a rate-robust or RMS
    amplitude, the pendulum height), and a calibration on the three seed walks predicts fieldwalk3
    20 % long: distance from acceleration is good to about 10 % across walks, not 3 %.  The
    ``adaptive`` constants are the
    seed report's (alpha 1.3, beta 0.8, mean step 0.46 m, shoe 0.30 m, the walk's own means as
    references), kept so that the seed's algorithm 2 is reproduced.

    Parameters
    ----------
    fixed_length_m : float
        Length of every step for the ``fixed`` method, m.
    mean_step_m, shoe_m : float
        ``adaptive``: mean step length scaled by the relative terms, and the shoe length added, m.
    alpha, beta : float
        ``adaptive``: weights of relative peak acceleration and relative step duration.
    accel_ref_mps2, duration_ref_s : float or None
        ``adaptive``: reference peak-to-trough acceleration (m/s^2) and step duration (s); None means
        "the walk's own means" (the seed's behaviour).
    weinberg_k : float
        ``weinberg`` gain, m / (m/s^2)^(1/4).
    kim_k : float
        ``kim`` gain, m / (m/s^2)^(1/3).
    cadence_c0_m, cadence_c1_m_per_hz : float
        ``cadence`` intercept (m) and slope (m per Hz).
    pendulum_k : float
        ``pendulum`` gain (dimensionless; 1 is the bare geometric model).
    leg_length_m : float
        ``pendulum`` leg length ``l``, m.  Only ``K * sqrt(l)`` is identifiable from distances (the
        vertical excursion is small against the leg), so a calibration fits ``K`` and keeps ``l``.
    default_method : str
        The estimator, one of :data:`METHODS`, that :func:`step_lengths` uses when given no
        ``method`` and that the pipeline (:func:`pdrkit.run`) reports as ``distance_m``
        (``summary.json``) and ``length_m`` (``steps.csv``) and uses for the track.  Default
        ``"weinberg"``.
    fitted_on : tuple of str
        Names of the recordings a calibration used (:func:`fit_profile`'s ``names``); empty for
        the defaults.
    notes : tuple of str
        What a calibration could not identify and kept from its base (e.g. ``"cadence: walks of one
        cadence, slope kept, intercept fitted"``); empty for the defaults.

    Raises
    ------
    PdrkitError
        ``default_method`` is not one of :data:`METHODS`; a parameter is not a finite number;
        ``fixed_length_m``, ``mean_step_m`` or ``leg_length_m`` is not a length in (0, 3) m;
        ``weinberg_k``, ``kim_k`` or ``pendulum_k`` is not positive.
    """

    fixed_length_m: float = 0.54
    mean_step_m: float = 0.46
    shoe_m: float = 0.30
    alpha: float = 1.3
    beta: float = 0.8
    accel_ref_mps2: float | None = None
    duration_ref_s: float | None = None
    weinberg_k: float = 0.405
    kim_k: float = 0.538
    cadence_c0_m: float = 0.194
    cadence_c1_m_per_hz: float = 0.211
    pendulum_k: float = 1.16
    leg_length_m: float = 0.90
    default_method: str = "weinberg"
    fitted_on: tuple = field(default_factory=tuple)
    notes: tuple = field(default_factory=tuple)

    def __post_init__(self):
        if self.default_method not in METHODS:
            raise PdrkitError(f"'default_method' must be one of {', '.join(METHODS)}; got {self.default_method!r}")
        numbers = ("fixed_length_m", "mean_step_m", "shoe_m", "alpha", "beta", "weinberg_k", "kim_k", "cadence_c0_m",
                   "cadence_c1_m_per_hz", "pendulum_k", "leg_length_m", "accel_ref_mps2", "duration_ref_s")
        for name in numbers:
            v = getattr(self, name)
            if v is None and name in ("accel_ref_mps2", "duration_ref_s"):
                continue
            if not is_finite_real(v):
                raise PdrkitError(f"'{name}' must be a finite number; got {v!r}")
        for name in ("fixed_length_m", "mean_step_m", "leg_length_m"):
            v = getattr(self, name)
            if not 0 < v < 3:
                raise PdrkitError(f"'{name}' must be a step length in metres (0, 3); got {v!r}")
        for name in ("weinberg_k", "kim_k", "pendulum_k"):  # gains on positive features: a length's sign
            if not getattr(self, name) > 0:
                raise PdrkitError(f"'{name}' must be positive; got {getattr(self, name)!r}")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["fitted_on"] = list(self.fitted_on)
        d["notes"] = list(self.notes)
        return {"schema": "pdrkit-profile/1", **d}

    def save(self, path) -> None:
        """Write the profile as JSON (:meth:`to_json`, indented), for :func:`load_profile`.

        Parameters
        ----------
        path : str or path-like
            File to write; an existing file is overwritten.

        Returns
        -------
        None
        """
        Path(path).write_text(json.dumps(self.to_json(), indent=2) + "\n")


def load_profile(path) -> StepLengthProfile:
    """Read a profile written by ``pdrkit calibrate`` (unknown keys are an error).

    Parameters
    ----------
    path : str or path-like
        A JSON file with ``"schema": "pdrkit-profile/1"`` (:meth:`StepLengthProfile.save`); keys it
        leaves out take the defaults of :class:`StepLengthProfile`.

    Returns
    -------
    StepLengthProfile

    Raises
    ------
    PdrkitError
        The file is missing, unreadable or not valid JSON; it is not a pdrkit profile (no such
        schema); it has unknown keys; or a value is invalid (as :class:`StepLengthProfile` checks).
    """
    p = Path(path)
    d = read_json(p, "profile")
    if not isinstance(d, dict) or d.get("schema") != "pdrkit-profile/1":
        raise PdrkitError(f"{p}: not a pdrkit profile (expected \"schema\": \"pdrkit-profile/1\")")
    d.pop("schema")
    known = {f.name for f in dataclasses.fields(StepLengthProfile)}
    unknown = set(d) - known
    if unknown:
        raise PdrkitError(f"{p}: unknown profile keys {sorted(unknown)}")
    d["fitted_on"] = tuple(d.get("fitted_on", ()))
    d["notes"] = tuple(d.get("notes", ()))
    return StepLengthProfile(**d)


@dataclass(frozen=True)
class StepFeatures:
    """Per-step features the models use; all arrays shape (n_steps,)."""

    duration_s: np.ndarray
    amplitude_mps2: np.ndarray
    mean_abs_mps2: np.ndarray


#: Rate to which :func:`peak_to_trough` interpolates the band-passed signal, Hz.
INTERPOLATION_RATE_HZ = 200.0


def peak_to_trough(steps: StepDetection, *, rate_hz: float = INTERPOLATION_RATE_HZ) -> np.ndarray:
    """Peak-to-trough amplitude of each step, refined between samples, m/s^2, shape (n_steps,).

    ``steps.amplitude_mps2`` is the toe-strike peak minus the heel-strike trough **on the sampling
    grid**, and a sampled extremum is never higher than the true one: at 10 Hz a 2 Hz step cycle has
    5 samples, the peak and the trough each fall up to half a sample away, and the amplitude comes
    out about 10 % low (3-4 % in ``amplitude ** (1/4)``, hence in a Weinberg distance), against
    0.1 % at 50 Hz.  A gain fitted at one rate then misestimates walks at another.  The band-passed
    signal is band-limited (its upper edge is below the Nyquist frequency), so it is interpolated
    exactly enough by polyphase resampling (``scipy.signal.resample_poly``, as :func:`pdrkit._dsp.resample_poly_up`) to at least
    ``rate_hz``; the peak is the maximum of the interpolated signal within one grid sample of the
    grid peak, the trough the minimum within one grid sample of the grid trough.  Decimating
    seven 50-100 Hz corpus walks to 10 Hz (every 5th or 10th sample, all phases) lowers
    ``mean(amplitude ** (1/4))`` by 3.4 % on the grid and by 1.6 % refined; at 50 Hz the two differ
    by 0.1 %.

    Parameters
    ----------
    steps : StepDetection
    rate_hz : float
        Interpolation rate, Hz; grids at or above it are used as they are.
    """
    n = steps.count
    if n == 0:
        return np.zeros(0)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise PdrkitError(f"'rate_hz' must be a positive rate in Hz; got {rate_hz!r}")
    x = np.asarray(steps.signal_mps2, float)
    toe = np.asarray(steps.toe_idx, int)
    heel = np.asarray(steps.heel_idx, int)
    up = int(np.ceil(rate_hz / steps.rate_hz - 1e-9))
    if up <= 1 or x.size < 4:
        return np.maximum(x[toe] - x[heel], 1e-6)
    y = resample_poly_up(x, up)
    k = np.arange(-up, up + 1)

    def around(idx):
        return y[np.clip(idx[:, None] * up + k[None, :], 0, y.size - 1)]

    # Never below the grid's own extremes (the interpolation passes through the samples only
    # approximately near the ends of the signal).
    peak = np.maximum(around(toe).max(axis=1), x[toe])
    trough = np.minimum(around(heel).min(axis=1), x[heel])
    return np.maximum(peak - trough, 1e-6)


def step_features(steps: StepDetection) -> StepFeatures:
    """Duration, peak-to-trough amplitude (:func:`peak_to_trough`, refined between samples) and mean
    absolute band-passed magnitude of each step.

    The mean absolute magnitude is taken over a window of one step duration centred on the step's
    toe strike.

    Parameters
    ----------
    steps : StepDetection
        Detected steps (:func:`pdrkit.detect_steps`) with their signals (``signal_mps2``).

    Returns
    -------
    StepFeatures
        ``duration_s`` (s), ``amplitude_mps2`` and ``mean_abs_mps2`` (m/s^2), each shape (n_steps,);
        empty arrays when there are no steps.

    Raises
    ------
    PdrkitError
        ``steps`` has steps but holds no signals (``pdrkit.run(..., keep_step_signals=False)``).
    """
    n = steps.count
    if n == 0:
        z = np.zeros(0)
        return StepFeatures(z, z, z)
    if steps.signal_mps2.size == 0:
        raise PdrkitError("'steps' holds no signals (pdrkit.run(..., keep_step_signals=False) leaves them out): its "
                          "lengths are in RunResult.lengths_m; run with keep_step_signals=True (the default) to compute others")
    x = np.abs(steps.signal_mps2)
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = np.maximum((steps.duration_s * steps.rate_hz / 2).astype(int), 1)
    lo = np.clip(steps.toe_idx - half, 0, len(x))
    hi = np.clip(steps.toe_idx + half, 0, len(x))
    mean_abs = (c[hi] - c[lo]) / np.maximum(hi - lo, 1)
    return StepFeatures(steps.duration_s.copy(), peak_to_trough(steps), mean_abs)


def step_lengths(steps: StepDetection, profile: StepLengthProfile | None = None, *, method: str | None = None,
                 features: StepFeatures | None = None) -> np.ndarray:
    """Length of each step, m, shape (n_steps,), by one of :data:`METHODS`.

    Parameters
    ----------
    steps : StepDetection
        Detected steps (:func:`pdrkit.detect_steps`); the models read their durations, the
        band-passed magnitude ``signal_mps2`` around each toe strike and ``rate_hz``.
    profile : StepLengthProfile, optional
        Parameters of the models (gains, references, leg length); defaults to
        ``StepLengthProfile()``, the uncalibrated defaults.
    method : str, optional
        One of :data:`METHODS`; defaults to ``profile.default_method``.
    features : StepFeatures, optional
        ``step_features(steps)`` of these same steps, when already computed (several methods on the
        same steps); not checked against ``steps``.  Computed when omitted.  ``pendulum`` does not
        use it.

    Returns
    -------
    ndarray, shape (n_steps,)
        Length of each step, m, in the order of ``steps``; empty when there are no steps.

    Raises
    ------
    PdrkitError
        ``method`` (or ``profile.default_method``) is not one of :data:`METHODS`; ``steps`` without
        its signals (``pdrkit.run(..., keep_step_signals=False)``) and no ``features``.
    """
    p = profile or StepLengthProfile()
    m = method or p.default_method
    if m not in METHODS:
        raise PdrkitError(f"'method' must be one of {', '.join(METHODS)}; got {m!r}")
    f = features if features is not None else step_features(steps)
    n = steps.count
    if n == 0:
        return np.zeros(0)
    if m == "fixed":
        return np.full(n, p.fixed_length_m)
    if m == "adaptive":
        a_ref = p.accel_ref_mps2 or float(np.mean(f.amplitude_mps2))
        d_ref = p.duration_ref_s or float(np.mean(f.duration_s))
        return (p.alpha * f.amplitude_mps2 / a_ref + p.beta * f.duration_s / d_ref) / 2 * p.mean_step_m + p.shoe_m
    if m == "weinberg":
        return p.weinberg_k * f.amplitude_mps2 ** 0.25
    if m == "kim":
        return p.kim_k * f.mean_abs_mps2 ** (1 / 3)
    if m == "pendulum":
        return p.pendulum_k * _pendulum_chord(pendulum_heights(steps), p.leg_length_m)
    return p.cadence_c0_m + p.cadence_c1_m_per_hz / f.duration_s


def pendulum_heights(steps: StepDetection) -> np.ndarray:
    """Vertical excursion of the body during each step, m, shape (n_steps,).

    The band-passed acceleration magnitude (``steps.signal_mps2``; for a phone carried on the body
    the magnitude minus gravity is the vertical acceleration to first order) is integrated twice
    over each step, the ``duration_s`` up to its toe strike (from just after the previous one), with the mean
    acceleration and the mean velocity of the step removed (a step starts and ends at the same
    height and speed); ``h`` is the range of the resulting displacement.

    Parameters
    ----------
    steps : StepDetection
        Detected steps (:func:`pdrkit.detect_steps`) with their signals: ``signal_mps2`` (m/s^2, on
        the uniform grid of ``rate_hz``), ``toe_idx`` and ``duration_s``.

    Returns
    -------
    ndarray, shape (n_steps,)
        Excursion ``h`` of each step, m (>= 0); empty when there are no steps.
    """
    n = steps.count
    if n == 0:
        return np.zeros(0)
    x = np.asarray(steps.signal_mps2, float)
    dt = 1.0 / steps.rate_hz
    width = np.maximum(np.round(steps.duration_s * steps.rate_hz).astype(int), 2)
    end = np.asarray(steps.toe_idx, int)
    start = np.maximum(end - width + 1, 0)
    length = end - start + 1
    k = np.arange(int(length.max()))
    mask = k[None, :] < length[:, None]
    idx = np.minimum(start[:, None] + k[None, :], x.size - 1)
    a = np.where(mask, x[idx], 0.0)
    cnt = length[:, None].astype(float)
    a = np.where(mask, a - a.sum(axis=1, keepdims=True) / cnt, 0.0)
    v = np.cumsum(a, axis=1) * dt
    v = np.where(mask, v - np.where(mask, v, 0.0).sum(axis=1, keepdims=True) / cnt, 0.0)
    z = np.cumsum(v, axis=1) * dt
    return np.where(mask, z, -np.inf).max(axis=1) - np.where(mask, z, np.inf).min(axis=1)


def _pendulum_chord(h_m: np.ndarray, leg_m: float) -> np.ndarray:
    """``2 sqrt(2 l h - h^2)``: the chord an inverted pendulum of length ``l`` sweeps rising ``h``."""
    h = np.clip(h_m, 0.0, leg_m)
    return 2.0 * np.sqrt(2.0 * leg_m * h - h * h)


def integrated_distance(t_s, acc_mps2):
    """Distance by double integration of acceleration (the seed's algorithm 3); it drifts.

    The recording's median specific force is taken as gravity and subtracted (a constant, as a naive
    integrator does); the remainder is integrated twice by cumulative trapezoid on the real time
    stamps, and the path length of the resulting position accumulated.  Any tilt change or sensor
    bias leaks into the integral, which is why this estimator is reported only to show its drift.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s, increasing (the recording's ``t_s``; not checked).
    acc_mps2 : array_like, shape (n, 3)
        Accelerometer, device axes, m/s^2: specific force **including** gravity (the median of each
        axis is removed as gravity).

    Returns
    -------
    t_s : ndarray, shape (n,)
        ``t_s`` as a float array, s.
    cumulative_m : ndarray, shape (n,)
        Path length of the doubly integrated position since the first sample, m; non-decreasing,
        0 at the first sample (all zeros with fewer than two samples).
    """
    t = np.asarray(t_s, float)
    a = np.asarray(acc_mps2, float)
    if t.size < 2:
        return t, np.zeros_like(t)
    x = np.empty(a.shape)
    for i in range(a.shape[1]):  # axis by axis: a third of the temporaries (same operations, same bits)
        x[:, i] = cumulative_trapezoid(cumulative_trapezoid(a[:, i] - np.median(a[:, i]), t), t)
    seg = np.empty(x.shape[0] - 1)
    for rows in row_blocks(seg.shape[0]):  # the steps' lengths a block at a time (the same numbers)
        seg[rows] = np.linalg.norm(np.diff(x[rows.start:rows.stop + 1], axis=0), axis=1)
    del x
    return t, np.concatenate([[0.0], np.cumsum(seg)])


def fit_profile(
    walks: list[tuple[StepDetection, float]],
    *,
    base: StepLengthProfile | None = None,
    names: tuple = (),
    default_method: str | None = None,
) -> StepLengthProfile:
    """Fit step-length parameters to walks of known distance.

    Parameters
    ----------
    walks : list of (StepDetection, distance_m)
        Detected steps of each calibration walk (at least 2 each) and its true distance, m
        (positive).
    base : StepLengthProfile, optional
        Starting values, defaults to ``StepLengthProfile()``; parameters that the data cannot
        identify keep these (``mean_step_m``, ``shoe_m``, ``leg_length_m``, the alpha:beta ratio,
        and the cadence slope when the walks share one cadence).
    names : tuple of str
        Recording names, in the order of ``walks``; stored in ``fitted_on`` and used to name a
        walk in an error message.
    default_method : str, optional
        One of :data:`METHODS`, stored as the result's ``default_method``; defaults to
        ``base.default_method``.  The fit itself is the same whatever it is.

    Returns
    -------
    StepLengthProfile
        ``base`` with every model's fitted parameters replaced (``fixed_length_m``, ``weinberg_k``,
        ``kim_k``, ``pendulum_k``, ``cadence_c0_m``, ``cadence_c1_m_per_hz``, ``alpha``, ``beta``,
        ``accel_ref_mps2``, ``duration_ref_s``), ``fitted_on = names`` and ``notes`` saying which
        parameters were kept rather than fitted (replacing ``base.notes``).

    Raises
    ------
    PdrkitError
        ``walks`` is empty, a walk has fewer than 2 steps or a distance that is not a positive
        number, or ``default_method`` is not one of :data:`METHODS`.

    Notes
    -----
    Every model is linear in its parameters, so each is fitted by least squares on the walks'
    total distances:

    * ``fixed``: ``L = sum(n_w D_w) / sum(n_w^2)``.
    * ``weinberg``, ``kim``, ``pendulum``: one gain each, the same way (``pendulum`` keeps the
      leg length).
    * ``cadence``: intercept and slope when the walks' cadences differ by at least 5 %, otherwise
      the slope is kept and the intercept fitted.
    * ``adaptive``: the references ``a_ref`` and ``d_ref`` become the calibration walks' mean
      amplitude and duration; with shoe and the alpha:beta ratio kept, the scale of ``alpha`` and
      ``beta`` is fitted (the mean step length stays as the base's, since only the products
      ``alpha * mean_step_m`` and ``beta * mean_step_m`` are identifiable).
    """
    if not walks:
        raise PdrkitError("'walks' is empty: calibration needs at least one walk with a known distance")
    p = base or StepLengthProfile()
    notes = []
    n = np.array([w.count for w, _ in walks], float)
    dist = np.array([d for _, d in walks], float)
    if np.any(n < 2):
        bad = [names[i] if i < len(names) else str(i) for i in np.flatnonzero(n < 2)]
        raise PdrkitError(f"calibration walk(s) {', '.join(bad)} have fewer than 2 detected steps")
    if np.any(~np.isfinite(dist) | (dist <= 0)):
        raise PdrkitError("'distance_m' of every calibration walk must be a positive number of metres")
    feats = [step_features(w) for w, _ in walks]

    def gain(per_walk_sums):
        s = np.asarray(per_walk_sums, float)
        return float(np.dot(s, dist) / np.dot(s, s))

    fixed = gain(n)
    weinberg = gain([np.sum(f.amplitude_mps2 ** 0.25) for f in feats])
    kim = gain([np.sum(f.mean_abs_mps2 ** (1 / 3)) for f in feats])
    pendulum = gain([np.sum(_pendulum_chord(pendulum_heights(w), p.leg_length_m)) for w, _ in walks])
    cad_f = [1.0 / f.duration_s for f in feats]
    mean_f = np.array([np.mean(x) for x in cad_f])
    if len(walks) >= 2 and mean_f.max() / mean_f.min() >= 1.05:
        A = np.column_stack([n, [np.sum(x) for x in cad_f]])
        c0, c1 = np.linalg.lstsq(A, dist, rcond=None)[0]
    else:
        c1 = p.cadence_c1_m_per_hz
        c0 = float(np.sum(dist - c1 * np.array([np.sum(x) for x in cad_f])) / np.sum(n))
        notes.append("cadence: walks of one cadence, slope kept, intercept fitted")
    a_ref = float(np.mean(np.concatenate([f.amplitude_mps2 for f in feats])))
    d_ref = float(np.mean(np.concatenate([f.duration_s for f in feats])))
    rel = np.array(
        [np.sum((p.alpha * f.amplitude_mps2 / a_ref + p.beta * f.duration_s / d_ref) / 2 * p.mean_step_m) for f in feats]
    )
    k = float(np.dot(rel, dist - n * p.shoe_m) / np.dot(rel, rel))
    if k <= 0:
        notes.append("adaptive: walks shorter than their shoe lengths; alpha and beta kept")
        k = 1.0
    return dataclasses.replace(
        p,
        fixed_length_m=fixed,
        weinberg_k=weinberg,
        kim_k=kim,
        pendulum_k=pendulum,
        cadence_c0_m=float(c0),
        cadence_c1_m_per_hz=float(c1),
        alpha=p.alpha * k,
        beta=p.beta * k,
        accel_ref_mps2=a_ref,
        duration_ref_s=d_ref,
        default_method=default_method or p.default_method,
        fitted_on=tuple(names),
        notes=tuple(notes),
    )


#: Stature the default gains are taken to belong to, m: the dev corpus's walkers' heights are not
#: known, so a typical adult's (1.70 m) is assumed.
REFERENCE_HEIGHT_M = 1.70


def height_prior(profile: StepLengthProfile, height_m: float) -> StepLengthProfile:
    """The default profile scaled to a walker's stature.

    Dynamically similar walkers (the same Froude number ``u^2 / (g h)``) take strides in proportion
    to their size: Alexander (1984, "Stride length and speed for adults, children, and fossil
    hominids", *Am. J. Phys. Anthropol.* 63:23-27) finds stride length over stature ``L/h`` the same
    function of ``u / sqrt(g h)`` for adults and children over 4.  So at a like pace a walker's step
    is ``height_m / REFERENCE_HEIGHT_M`` times the default's: every length parameter of ``profile``
    (``fixed_length_m``, ``mean_step_m``, ``shoe_m``, ``weinberg_k``, ``kim_k``, ``cadence_c0_m``,
    ``cadence_c1_m_per_hz``, ``pendulum_k``) is scaled by that ratio.  A prior only: the corpus has no
    walker heights to test it on, and the reference height is an assumption.

    Parameters
    ----------
    profile : StepLengthProfile
        An uncalibrated profile (``fitted_on`` empty); a calibrated one already fits the walker.
    height_m : float
        The walker's stature, m, in (1.0, 2.5).

    Returns
    -------
    StepLengthProfile
        Scaled, with a note saying so.

    Raises
    ------
    PdrkitError
        ``height_m`` is not a stature in (1.0, 2.5) m, or ``profile`` is calibrated.
    """
    if not (isinstance(height_m, (int, float)) and np.isfinite(height_m) and 1.0 < height_m < 2.5):
        raise PdrkitError(f"'height_m' must be a stature in metres (1.0, 2.5); got {height_m!r}")
    if profile.fitted_on:
        raise PdrkitError("'height_m' is a prior for the default profile; this profile is calibrated "
                          f"on {', '.join(profile.fitted_on)} already")
    r = height_m / REFERENCE_HEIGHT_M
    names = ("fixed_length_m", "mean_step_m", "shoe_m", "weinberg_k", "kim_k", "cadence_c0_m",
             "cadence_c1_m_per_hz", "pendulum_k")
    note = f"height prior: {height_m:.2f} m, lengths x {r:.3f} (reference {REFERENCE_HEIGHT_M:.2f} m)"
    return dataclasses.replace(profile, **{k: getattr(profile, k) * r for k in names},
                               notes=tuple(profile.notes) + (note,))
