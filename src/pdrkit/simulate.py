"""A walking-recording simulator with exact truth.

The walker stands still for a few seconds (so gyro bias and noise can be seen), then walks legs
joined by turns, with an optional pause, holding the phone in front of them, screen up and tilted
towards the face, top edge pointing the way they walk.  Every quantity the pipeline estimates is
known exactly: the step times and lengths, the heading (true north), the turns, the positions.

Signals (device axes, Android convention):

* accelerometer: specific force ``R^T (a_world + g up)``; each step is one cycle of vertical
  acceleration peaking at the step time, whose peak-to-trough amplitude follows Weinberg's law for
  the step's length (so a stride model can be recovered), plus forward sway and white noise;
* gyroscope: ``R^T omega_world`` (turns about the vertical) plus a constant bias and white noise;
* magnetometer: ``R^T B_world`` for an Earth field of given declination, inclination and strength,
  plus a hard-iron offset and white noise, and optional magnetic disturbance patches (an extra
  world-frame field over a time window, as near steel or electrical installations indoors);
* orientation: the phone's own azimuth (magnetic north) with a slowly varying error;
* GPS at 1 Hz: true position plus noise, with accuracy, speed and course.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._fastcsv import write_csv
from .errors import PdrkitError
from .step_length import StepLengthProfile

__all__ = ["WalkSettings", "SimulatedWalk", "simulate_walk", "write_simulation"]

G = 9.80665


@dataclass(frozen=True)
class WalkSettings:
    """Parameters of a simulated walk (SI units; angles in degrees where named ``_deg``).

    The walk has three clocks' worth of structure: the recording (``duration_s`` at ``rate_hz``); a
    stand of ``still_s`` at the start and a pause of ``pause_s`` half-way through the rest, during
    which nothing moves; and the *walking time*, which runs only while walking and on which steps
    and turns are placed.

    Attributes
    ----------
    duration_s : float
        Length of the recording, s; must exceed ``still_s + 5``.  Default 60.
    rate_hz : float
        Sampling rate of the accelerometer, gyroscope, magnetometer and orientation, Hz; 10-1000.
        Default 100.
    still_s : float
        Standing still at the start, s.  Default 4.
    cadence_hz : float
        Steps per second of walking time, Hz; each step period is jittered by 3 % (1 sigma).
        Default 1.85.
    step_length_m : float
        Mean step length, m.  Default 0.70.
    step_length_jitter_m : float
        Standard deviation of the step length, m; lengths are clipped to 0.3-1.2 m.  Default 0.04.
    weinberg_k : float
        Gain that sets each step's vertical-acceleration amplitude: peak-to-trough
        ``(L / weinberg_k) ** 4`` m/s^2 for a step of length ``L`` m (Weinberg's law inverted),
        m / (m/s^2)^(1/4).  Default: the library's uncalibrated gain, ``StepLengthProfile().weinberg_k``,
        so an uncalibrated run recovers the true lengths.
    leg_s : float
        Walking time of each straight leg, s (turns happen every ``leg_s`` of walking time; a turn
        with less than ``0.3 * leg_s`` of walking left after it is not made).  Default 15.
    turn_deg : float
        Angle of each turn, deg, positive clockwise; every fourth turn goes the other way.
        Default 90.
    turn_duration_s : float
        Walking time each turn takes (raised-cosine heading profile), s.  Default 1.6.
    initial_heading_deg : float
        Heading of the first leg, deg clockwise from true north.  Default 30.
    pause_s : float
        Standing pause, s, starting at ``still_s + (duration_s - still_s) / 2``; 0 for none.
        Default 3.
    pitch_deg : float
        Tilt of the phone, deg: the top edge raised this much above the horizontal, the screen facing
        up and back towards the walker.  Default 25.
    declination_deg : float
        Magnetic declination, deg east of true north.  Default 11.5.
    inclination_deg : float
        Magnetic inclination (dip), deg, positive **downward** as in the geomagnetic convention
        (:mod:`pdrkit.geomag`): the field's up component is ``-field_uT * sin(inclination)``.
        Default -68.8, the World Magnetic Model's dip at the default origin (Melbourne, where the
        field points upward).
    field_uT : float
        Strength of the Earth's field, uT.  Default 58 (the model gives about 59 there).
    hard_iron_uT : tuple of 3 float
        Constant offset added to the magnetometer, device axes, uT.  Default (12, -7, 4).
    gyro_bias_radps : tuple of 3 float
        Constant bias added to the gyroscope, device axes, rad/s.  Default (0.004, -0.003, 0.006).
    acc_noise_mps2, gyro_noise_radps, mag_noise_uT : float
        Standard deviation of the white noise added to each axis of the accelerometer (m/s^2),
        gyroscope (rad/s) and magnetometer (uT).  Defaults 0.08, 0.01, 0.6.
    gps_noise_m : float
        Standard deviation of the white noise added to each fix's east and north position, m; the
        fixes report ``accuracy_m = 2 * gps_noise_m``.  Default 2.
    origin_lat_deg, origin_lon_deg : float
        WGS84 latitude and longitude of the start (``east_m = north_m = 0``), deg.
        Default -37.7990, 144.9600.
    origin_alt_m : float
        Ellipsoidal (WGS84) height of the start, m; the walk is level.  Default 30.
    start_time_unix_s : float
        Wall-clock start, s since 1970-01-01 UTC.  Neither :func:`simulate_walk` nor
        :func:`write_simulation` uses it at present.  Default 1 700 000 000.
    seed : int
        Seed of the random generator (``numpy.random.default_rng``): the same settings give the same
        walk.  Default 0.
    disturbances : tuple of tuples
        Each ``(t_start_s, t_end_s, east_uT, north_uT, up_uT)``: an extra field, world frame, added to
        the Earth's on the samples with ``t_start_s <= t_s <= t_end_s`` (none by default).
    """

    duration_s: float = 60.0
    rate_hz: float = 100.0
    still_s: float = 4.0
    cadence_hz: float = 1.85
    step_length_m: float = 0.70
    step_length_jitter_m: float = 0.04
    weinberg_k: float = StepLengthProfile.weinberg_k  # the library's default gain: a default run recovers the truth
    leg_s: float = 15.0
    turn_deg: float = 90.0
    turn_duration_s: float = 1.6
    initial_heading_deg: float = 30.0
    pause_s: float = 3.0
    pitch_deg: float = 25.0
    declination_deg: float = 11.5
    inclination_deg: float = -68.8
    field_uT: float = 58.0
    hard_iron_uT: tuple = (12.0, -7.0, 4.0)
    gyro_bias_radps: tuple = (0.004, -0.003, 0.006)
    acc_noise_mps2: float = 0.08
    gyro_noise_radps: float = 0.01
    mag_noise_uT: float = 0.6
    gps_noise_m: float = 2.0
    origin_lat_deg: float = -37.7990
    origin_lon_deg: float = 144.9600
    origin_alt_m: float = 30.0
    start_time_unix_s: float = 1_700_000_000.0
    seed: int = 0
    disturbances: tuple = ()


@dataclass(frozen=True)
class SimulatedWalk:
    """Signals and truth of a simulated walk (see :func:`simulate_walk`).

    Device axes are Android's (x right, y up the screen, z out of the screen); the world frame is
    east/north/up with its origin at the walk's start; headings are clockwise from **true** north
    and not wrapped (they accumulate over the turns).  ``n`` is the number of samples, ``n_steps``
    the number of steps.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s: ``arange(n) / rate_hz`` with ``n = round(duration_s * rate_hz)``.
    acc_mps2 : ndarray, shape (n, 3)
        Accelerometer, device axes, m/s^2: specific force **including** gravity (about +9.81 along
        the up direction; with the default pitch, +4.1 on y and +8.9 on z at rest), plus noise.
    gyro_radps : ndarray, shape (n, 3)
        Gyroscope, device axes, rad/s, right-handed; plus bias and noise.
    mag_uT : ndarray, shape (n, 3)
        Magnetometer, device axes, uT: Earth field plus disturbances, hard iron and noise.
    orientation_rad : ndarray, shape (n, 3)
        The phone's own attitude estimate (azimuth, pitch, roll), rad, as Android reports it:
        azimuth clockwise from **magnetic** north (true heading minus declination, plus a slow
        error of up to 4 deg, period 97 s), wrapped to [-pi, pi); pitch ``-pitch_deg`` (Android's
        sign: negative with the top edge raised); roll the simulated sway.
    gps : dict of str to ndarray, each shape (m,)
        Fixes at 1 Hz, at whole seconds ``0 <= t_s < t_s[-1]``: ``t_s`` (s), ``lat_deg``, ``lon_deg``
        (WGS84, deg; truth plus ``gps_noise_m`` noise), ``alt_m`` (ellipsoidal height, m, no noise),
        ``speed_mps`` (m/s) and ``course_deg`` (deg clockwise from true north, [0, 360)) from the
        true track, ``accuracy_m`` (m), and the noise-free ``east_m``, ``north_m`` (m).
    step_t_s : ndarray, shape (n_steps,)
        True step times, s; the vertical acceleration peaks at each.
    step_length_m : ndarray, shape (n_steps,)
        True length of each step, m.
    step_heading_rad : ndarray, shape (n_steps,)
        Heading at each step time, rad clockwise from true north.
    east_m, north_m : ndarray, shape (n_steps + 1,)
        True position before the first step (0, 0) and after each step, m east and north of the
        start.
    heading_rad : ndarray, shape (n,)
        True heading at each sample (the direction of the phone's top edge and of walking), rad
        clockwise from true north.
    turns_deg : list of float
        The turns in order, deg, positive clockwise.
    settings : WalkSettings
        The settings used (overrides applied).
    distance_m : float
        Walked distance, the sum of ``step_length_m``, m (a property).
    """

    t_s: np.ndarray
    acc_mps2: np.ndarray
    gyro_radps: np.ndarray
    mag_uT: np.ndarray
    orientation_rad: np.ndarray
    gps: dict
    step_t_s: np.ndarray
    step_length_m: np.ndarray
    step_heading_rad: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    heading_rad: np.ndarray
    turns_deg: list
    settings: WalkSettings = field(repr=False)

    @property
    def distance_m(self) -> float:
        return float(np.sum(self.step_length_m))


def _heading_profile(t, s: WalkSettings, walking_time):
    """Heading (rad, clockwise from true north) over time: turns every ``leg_s`` of walking."""
    h0 = np.deg2rad(s.initial_heading_deg)
    w0s, angles = [], []
    n_turns = int(walking_time[-1] // s.leg_s) if s.leg_s > 0 else 0
    for k in range(1, n_turns + 1):
        w0 = k * s.leg_s
        if w0 + s.leg_s * 0.3 > walking_time[-1]:
            break
        sign = 1.0 if k % 4 != 0 else -1.0
        w0s.append(w0)
        angles.append(np.deg2rad(s.turn_deg) * sign)
    turns = [float(np.rad2deg(a)) for a in angles]
    h = _turn_sum(walking_time, h0, np.asarray(w0s, float), np.asarray(angles, float), s.turn_duration_s)
    return h, turns


def _turn_sum(walking_time, h0, w0s, angles, turn_s):
    """``h0 + sum_k angle_k * (1 - cos(pi * clip((w - w0_k) / turn_s, 0, 1))) / 2``, summed turn by turn.

    Each turn changes only the samples of its own window; outside it, it adds exactly 0 (before) or
    exactly its angle (after).  When the windows do not overlap, a sample's value is therefore the
    running sum of the completed turns plus at most one partial term, which is computed here
    without touching the other samples (linear time; bit-identical to :func:`_turn_sum_loop`).
    """
    n = walking_time.shape[0]
    if angles.size == 0:
        return np.full(n, h0, dtype=float)
    start = np.searchsorted(walking_time, w0s, side="right")  # first sample with w > w0 (progress > 0)
    # Past w0 + turn_s (with a margin far above rounding) the progress clips to exactly 1.
    stop = np.minimum(np.searchsorted(walking_time, w0s + turn_s * (1 + 1e-6), side="right") + 1, n)
    if np.any(start[1:] < stop[:-1]):
        return _turn_sum_loop(walking_time, h0, w0s, angles, turn_s)
    base = np.cumsum(np.concatenate([[h0], angles]))  # base[k] = ((h0 + a_1) + a_2) ... + a_k, in order
    h = base[np.searchsorted(stop, np.arange(n), side="right")]
    for k in range(angles.size):
        i0, i1 = int(start[k]), int(stop[k])
        prog = np.clip((walking_time[i0:i1] - w0s[k]) / turn_s, 0, 1)
        h[i0:i1] = base[k] + angles[k] * (0.5 - 0.5 * np.cos(np.pi * prog))
    return h


def _turn_sum_loop(walking_time, h0, w0s, angles, turn_s):
    """Reference form of :func:`_turn_sum`: every turn over every sample (quadratic; overlapping turns)."""
    h = np.full_like(walking_time, h0)
    for w0, angle in zip(w0s.tolist(), angles.tolist()):
        prog = np.clip((walking_time - w0) / turn_s, 0, 1)
        h = h + angle * (0.5 - 0.5 * np.cos(np.pi * prog))
    return h


def simulate_walk(settings: WalkSettings | None = None, **overrides) -> SimulatedWalk:
    """Simulate a walk with exact truth: IMU, magnetometer, orientation and GPS signals.

    Parameters
    ----------
    settings : WalkSettings, optional
        The walk to simulate; defaults to ``WalkSettings()``.
    **overrides
        Fields of :class:`WalkSettings` to replace in ``settings``, each in that field's unit (for
        example ``duration_s=120.0`` in s, ``rate_hz=50.0`` in Hz, ``turn_deg=-90.0`` in deg
        clockwise, ``step_length_m=0.8`` in m, ``seed=3``).  An unknown name is a ``TypeError``.

    Returns
    -------
    SimulatedWalk
        Signals in device axes (Android; accelerometer including gravity) and the truth: step
        times and lengths, headings clockwise from true north, turns, positions, GPS fixes.

    Raises
    ------
    PdrkitError
        ``duration_s`` not above ``still_s + 5``, ``rate_hz`` outside 10-1000 Hz, or a
        ``disturbances`` entry that is not five numbers.

    Examples
    --------
    >>> walk = simulate_walk(duration_s=30.0, seed=1)
    >>> walk.acc_mps2.shape == (3000, 3)
    True
    """
    import dataclasses

    s = dataclasses.replace(settings or WalkSettings(), **overrides)
    if s.duration_s <= s.still_s + 5:
        raise PdrkitError(f"'duration_s' must exceed the still time plus 5 s ({s.still_s + 5:g} s); got {s.duration_s:g}")
    if not (10 <= s.rate_hz <= 1000):
        raise PdrkitError(f"'rate_hz' must be within 10-1000 Hz; got {s.rate_hz:g}")
    rng = np.random.default_rng(s.seed)
    n = int(round(s.duration_s * s.rate_hz))
    t = np.arange(n) / s.rate_hz
    # Walking clock: stops during the initial stand and the pause (in the middle of the walk).
    moving = t >= s.still_s
    pause_at = s.still_s + (s.duration_s - s.still_s) * 0.5
    if s.pause_s > 0:
        moving &= ~((t >= pause_at) & (t < pause_at + s.pause_s))
    walking_time = np.concatenate([[0.0], np.cumsum(moving[1:] * np.diff(t))])
    # Steps: one every 1/cadence of walking time, with mild jitter of the period.
    total_walk = walking_time[-1]
    periods = (1.0 / s.cadence_hz) * (1 + 0.03 * rng.standard_normal(int(total_walk * s.cadence_hz) + 8))
    step_w = np.cumsum(periods) - periods[0] / 2
    step_w = step_w[step_w < total_walk - 0.5 / s.cadence_hz]
    # The gait runs from a period before the first step to half a period after the last, so the
    # last step is a full cycle (the taper at the bout's end falls after it, not on it).
    tail = 0.5 * periods[len(step_w) - 1]
    phase_w = np.interp(walking_time, np.concatenate([[step_w[0] - periods[0]], step_w, [step_w[-1] + tail]]),
                        np.r_[np.arange(len(step_w) + 1, dtype=float), len(step_w) + 0.5],
                        left=np.nan, right=np.nan)
    step_t = np.interp(step_w, walking_time[moving], t[moving])
    lengths = s.step_length_m + s.step_length_jitter_m * rng.standard_normal(step_w.size)
    lengths = np.clip(lengths, 0.3, 1.2)
    heading, turns = _heading_profile(t, s, walking_time)
    step_heading = np.interp(step_t, t, heading)
    east = np.concatenate([[0.0], np.cumsum(lengths * np.sin(step_heading))])
    north = np.concatenate([[0.0], np.cumsum(lengths * np.cos(step_heading))])
    # Vertical acceleration: a cosine cycle per step peaking at each step time; amplitude by Weinberg.
    idx = np.clip(np.nan_to_num(phase_w, nan=0.0), 0, len(lengths) - 1e-9)
    cur = np.clip(np.floor(idx + 0.5).astype(int) - 1, 0, len(lengths) - 1)
    amp_pp = (lengths[cur] / s.weinberg_k) ** 4
    walking_now = np.isfinite(phase_w) & moving
    # Ramp the gait in and out over a quarter step at the bout edges: no jerk from or to rest.
    amp_pp = amp_pp * _bout_envelope(t, walking_now, 0.25 / s.cadence_hz)
    a_vert = np.where(walking_now, 0.5 * amp_pp * np.cos(2 * np.pi * np.nan_to_num(phase_w)), 0.0)
    a_fwd = np.where(walking_now, 0.25 * 0.5 * amp_pp * np.sin(2 * np.pi * np.nan_to_num(phase_w)), 0.0)
    # Attitude: yaw follows heading, constant pitch, a little roll sway with the stride.
    pitch = np.deg2rad(s.pitch_deg)
    roll = np.where(walking_now, np.deg2rad(3.0) * np.sin(np.pi * np.nan_to_num(phase_w)), 0.0)
    acc_noise = s.acc_noise_mps2 * rng.standard_normal((n, 3))
    gyro_noise = s.gyro_noise_radps * rng.standard_normal((n, 3))
    mag_noise = s.mag_noise_uT * rng.standard_normal((n, 3))
    dec, inc = np.deg2rad(s.declination_deg), np.deg2rad(s.inclination_deg)
    b_world = s.field_uT * np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])
    acc, gyro, mag = _body_signals(t, heading, pitch, roll, a_fwd, a_vert, b_world)
    for d in s.disturbances:
        try:
            t0, t1, de, dn, du = (float(v) for v in d)
        except (TypeError, ValueError) as e:
            raise PdrkitError(f"'disturbances' must hold (t_start_s, t_end_s, east_uT, north_uT, up_uT) tuples; got {d!r}") from e
        sel = np.flatnonzero((t >= t0) & (t <= t1))
        if sel.size:
            mag[sel] += _body_signals(t[sel], heading[sel], pitch, roll[sel], a_fwd[sel], a_vert[sel], np.array([de, dn, du]))[2]
    acc += acc_noise
    gyro += np.asarray(s.gyro_bias_radps)
    gyro += gyro_noise
    mag += np.asarray(s.hard_iron_uT)
    mag += mag_noise
    del acc_noise, gyro_noise, mag_noise
    drift = np.deg2rad(4.0) * np.sin(2 * np.pi * t / 97.0)
    azimuth = np.mod(heading - dec + drift + np.pi, 2 * np.pi) - np.pi
    orientation = np.column_stack([azimuth, -pitch * np.ones(n), roll])
    gps = _gps(t, step_t, east, north, s, rng)
    return SimulatedWalk(t, acc, gyro, mag, orientation, gps, step_t, lengths, step_heading, east, north,
                         heading, turns, s)


def _bout_envelope(t, walking, ramp_s):
    """1 inside walking bouts, tapering (raised cosine) to 0 over ``ramp_s`` at each bout edge."""
    w = walking.astype(np.int8)
    edges = np.flatnonzero(np.diff(w)) + 1
    starts = t[np.r_[0, edges][w[np.r_[0, edges]] == 1]] if w.size else t[:0]
    ends = t[np.r_[edges, w.size - 1][w[np.r_[edges - 1, w.size - 1]] == 1]] if w.size else t[:0]
    edge_t = np.concatenate([starts, ends])
    if edge_t.size == 0:
        return np.ones_like(t)
    d = np.min(np.abs(t[:, None] - edge_t[None, :]), axis=1) if edge_t.size < 64 else _nearest(t, np.sort(edge_t))
    x = np.clip(d / ramp_s, 0, 1)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _nearest(t, sorted_edges):
    i = np.clip(np.searchsorted(sorted_edges, t), 1, sorted_edges.size - 1)
    return np.minimum(np.abs(t - sorted_edges[i - 1]), np.abs(t - sorted_edges[i]))


def _rotation(heading, pitch, roll):
    """Device->ENU rotation ``Rz(heading) @ Rx(pitch) @ Ry(roll)`` as nine (n,) arrays ``R[i][j]``.

    Yaw by -heading about up, then pitch about x, roll about y; written out element by element (the
    same products as the matrix form; sums may round differently in the last bit).
    """
    ch, sh = np.cos(heading), np.sin(heading)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    # M = Rz @ Rx: every element is a single product.
    m = ((ch, sh * cp, sh * -sp), (-sh, ch * cp, ch * -sp), (0.0 * ch, sp + 0.0 * ch, cp + 0.0 * ch))
    return [[mi[0] * cr + mi[2] * -sr, mi[1], mi[0] * sr + mi[2] * cr] for mi in m]


def _body_signals(t, heading, pitch, roll, a_fwd, a_vert, b_world, *, chunk: int = 1 << 17):
    """Noise-free accelerometer, gyroscope and magnetometer in device axes, shape (n, 3) each.

    accelerometer ``R^T (a_world + g up)``; gyroscope ``R^T omega_world`` with the world rates from
    ``dR/dt R^T`` (central differences over ``t``, as :func:`numpy.gradient`); magnetometer
    ``R^T B_world``.  Computed in chunks (one sample of overlap for the differences) so memory stays
    flat for long walks.
    """
    n = t.shape[0]
    acc, gyro, mag = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    dt_all = np.diff(t)
    uniform_dx = dt_all[0] if n > 1 and bool(np.all(dt_all == dt_all[0])) else None
    del dt_all
    for i0 in range(0, n, chunk):
        i1 = min(i0 + chunk, n)
        e0, e1 = max(i0 - 1, 0), min(i1 + 1, n)  # extended by the neighbours the differences need
        R = _rotation(heading[e0:e1], pitch, roll[e0:e1])
        dR = [[_gradient(R[i][j], t[e0:e1], uniform_dx, e0 == 0, e1 == n) for j in range(3)] for i in range(3)]
        lo, hi = i0 - e0, i1 - e0
        R = [[c[lo:hi] for c in row] for row in R]
        dR = [[c[lo:hi] for c in row] for row in dR]
        hd = heading[i0:i1]
        a_world = (a_fwd[i0:i1] * np.sin(hd), a_fwd[i0:i1] * np.cos(hd), a_vert[i0:i1] + G)
        # omega_world = (W[2,1], W[0,2], W[1,0]) with W = dR @ R^T
        w_world = tuple(sum(dR[a][k] * R[b][k] for k in range(3)) for a, b in ((2, 1), (0, 2), (1, 0)))
        for i in range(3):
            acc[i0:i1, i] = R[0][i] * a_world[0] + R[1][i] * a_world[1] + R[2][i] * a_world[2]
            gyro[i0:i1, i] = R[0][i] * w_world[0] + R[1][i] * w_world[1] + R[2][i] * w_world[2]
            mag[i0:i1, i] = R[0][i] * b_world[0] + R[1][i] * b_world[1] + R[2][i] * b_world[2]
    return acc, gyro, mag


def _gradient(f, t, uniform_dx, at_start: bool, at_end: bool):
    """:func:`numpy.gradient` ``(f, t_full)`` evaluated on a window ``f = f_full[e0:e1]`` of the full
    series (same formulas, so the same values); ``uniform_dx`` is the full series' constant step or
    None, ``at_start``/``at_end`` say whether the window touches the series' ends."""
    out = np.empty_like(f)
    if uniform_dx is not None:
        out[1:-1] = (f[2:] - f[:-2]) / (2.0 * uniform_dx)
        d0 = dn = uniform_dx
    else:
        dx = np.diff(t)
        dx1, dx2 = dx[:-1], dx[1:]
        a = -(dx2) / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        out[1:-1] = a * f[:-2] + b * f[1:-1] + c * f[2:]
        d0, dn = dx[0], dx[-1]
    if at_start:
        out[0] = (f[1] - f[0]) / d0
    if at_end:
        out[-1] = (f[-1] - f[-2]) / dn
    return out


def _gps(t, step_t, east, north, s: WalkSettings, rng) -> dict:
    import pymap3d

    gt = np.arange(np.ceil(t[0]), t[-1], 1.0)
    pos_t = np.concatenate([[0.0], step_t])
    e = np.interp(gt, pos_t, east)
    nn = np.interp(gt, pos_t, north)
    de, dn = np.gradient(e, gt), np.gradient(nn, gt)
    speed = np.hypot(de, dn)
    course = np.mod(np.rad2deg(np.arctan2(de, dn)), 360)
    en = rng.standard_normal((gt.size, 2)) * s.gps_noise_m
    lat, lon, alt = pymap3d.enu2geodetic(e + en[:, 0], nn + en[:, 1], 0.0 * gt, s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)
    return {"t_s": gt, "lat_deg": lat, "lon_deg": lon, "alt_m": alt, "speed_mps": speed, "course_deg": course,
            "accuracy_m": np.full(gt.size, 2.0 * s.gps_noise_m), "east_m": e, "north_m": nn}


#: Columns of the simulated CSV: time, then the IMU rows' cells, then the GPS rows' cells.
_IMU_COLUMNS = ("t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps",
                "mag_x_uT", "mag_y_uT", "mag_z_uT", "azimuth_rad", "pitch_rad", "roll_rad")
_GPS_COLUMNS = ("lat_deg", "lon_deg", "alt_m", "speed_mps", "course_deg", "accuracy_m")


def _write_table(path: Path, walk: SimulatedWalk) -> None:
    """The IMU samples and the GPS fixes in one table sorted by time (IMU row first at equal times),
    cells ``'%.6f'``, the other kind's cells empty: the bytes ``pandas.concat([imu, fixes])
    .sort_values('t_s', kind='stable').to_csv(index=False, float_format='%.6f')`` gives, written
    in blocks by :func:`pdrkit._fastcsv.write_csv`."""
    g = walk.gps
    n, ng = walk.t_s.shape[0], g["t_s"].shape[0]
    imu = (walk.t_s[:, None], walk.acc_mps2, walk.gyro_radps, walk.mag_uT, walk.orientation_rad)
    fixes = np.column_stack([g["t_s"]] + [g[k] for k in _GPS_COLUMNS])
    order = np.argsort(np.concatenate([walk.t_s, g["t_s"]]), kind="stable")
    ncol = len(_IMU_COLUMNS) + len(_GPS_COLUMNS)

    def block(r0, r1):
        idx = order[r0:r1]
        rows = np.full((idx.shape[0], ncol), np.nan)
        is_fix = idx >= n
        ii = idx[~is_fix]
        c = 0
        for part in imu:
            rows[~is_fix, c : c + part.shape[1]] = part[ii]
            c += part.shape[1]
        fi = idx[is_fix] - n
        rows[is_fix, 0] = fixes[fi, 0]
        rows[is_fix, c:] = fixes[fi, 1:]
        return rows

    write_csv(path, _IMU_COLUMNS + _GPS_COLUMNS, n + ng, block, decimals=6)


def write_simulation(walk: SimulatedWalk, out_dir, *, name: str = "walk.csv") -> Path:
    """Write the walk as a generic CSV (see :mod:`pdrkit.io.generic_csv`) with a truth sidecar.

    Returns the recording's path; its truth is ``<path>.truth.json`` (schema ``pdr-truth/1``).

    The truth holds the step count, distance (m), turns (degrees), step times (s) and about 50
    waypoints of the true path (latitude and longitude about the settings' origin, and local east and
    north metres).

    Parameters
    ----------
    walk : SimulatedWalk
        A walk from :func:`simulate_walk`.
    out_dir : str or path-like
        Directory to write into; created (with its parents) when missing.  Existing files of the same
        names are overwritten.
    name : str
        File name of the recording inside ``out_dir``.

    Returns
    -------
    pathlib.Path
        ``out_dir / name``.
    """
    import pymap3d

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    s = walk.settings
    _write_table(path, walk)
    wp_t = np.concatenate([[0.0], walk.step_t_s])
    lat, lon, _ = pymap3d.enu2geodetic(walk.east_m, walk.north_m, 0 * walk.east_m, s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)
    every = max(1, len(wp_t) // 50)
    keep = np.unique(np.r_[np.arange(0, len(wp_t), every), len(wp_t) - 1])
    truth = {
        "schema": "pdr-truth/1",
        "recording": name,
        "format": "generic-csv",
        "steps": int(walk.step_t_s.size),
        "distance_m": round(walk.distance_m, 4),
        "turns_deg": [round(x, 3) for x in walk.turns_deg],
        "waypoints": [
            {"t_s": round(float(wp_t[i]), 4), "lat": float(lat[i]), "lon": float(lon[i]),
             "east_m": round(float(walk.east_m[i]), 4), "north_m": round(float(walk.north_m[i]), 4)}
            for i in keep
        ],
        "activity": "walk",
        "placement": "hand",
        "reference": "simulation",
        "notes": "pdrkit simulate: exact truth. Heading reference true north; declination "
        f"{s.declination_deg} deg; step times in 'step_t_s'.",
        "step_t_s": [round(float(x), 4) for x in walk.step_t_s],
        "source": {"generator": "pdrkit simulate", "seed": s.seed, "rate_hz": s.rate_hz, "duration_s": s.duration_s},
    }
    (out / (name + ".truth.json")).write_text(json.dumps(truth, indent=1) + "\n")
    return path
