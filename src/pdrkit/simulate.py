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
  plus a hard-iron offset and white noise;
* orientation: the phone's own azimuth (magnetic north) with a slowly varying error;
* GPS at 1 Hz: true position plus noise, with accuracy, speed and course.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PdrkitError

__all__ = ["WalkSettings", "SimulatedWalk", "simulate_walk", "write_simulation"]

G = 9.80665


@dataclass(frozen=True)
class WalkSettings:
    """Parameters of a simulated walk (SI units; angles in degrees where named ``_deg``).

    ``leg_s`` is the walking time of each straight leg, s; legs are joined by turns of
    ``turn_deg`` (positive clockwise) taken over ``turn_duration_s``.
    """

    duration_s: float = 60.0
    rate_hz: float = 100.0
    still_s: float = 4.0
    cadence_hz: float = 1.85
    step_length_m: float = 0.70
    step_length_jitter_m: float = 0.04
    weinberg_k: float = 0.45
    leg_s: float = 15.0
    turn_deg: float = 90.0
    turn_duration_s: float = 1.6
    initial_heading_deg: float = 30.0
    pause_s: float = 3.0
    pitch_deg: float = 25.0
    declination_deg: float = 11.5
    inclination_deg: float = -66.0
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


@dataclass(frozen=True)
class SimulatedWalk:
    """Signals and truth of a simulated walk (see :func:`simulate_walk`)."""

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
    h = np.full_like(t, np.deg2rad(s.initial_heading_deg))
    turns = []
    n_turns = int(walking_time[-1] // s.leg_s) if s.leg_s > 0 else 0
    for k in range(1, n_turns + 1):
        w0 = k * s.leg_s
        if w0 + s.leg_s * 0.3 > walking_time[-1]:
            break
        sign = 1.0 if k % 4 != 0 else -1.0
        angle = np.deg2rad(s.turn_deg) * sign
        prog = np.clip((walking_time - w0) / s.turn_duration_s, 0, 1)
        h = h + angle * (0.5 - 0.5 * np.cos(np.pi * prog))
        turns.append(float(np.rad2deg(angle)))
    return h, turns


def simulate_walk(settings: WalkSettings | None = None, **overrides) -> SimulatedWalk:
    """Simulate a walk; keyword overrides replace fields of ``settings``."""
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
    phase_w = np.interp(walking_time, np.concatenate([[step_w[0] - periods[0]], step_w]),
                        np.arange(len(step_w) + 1, dtype=float), left=np.nan, right=np.nan)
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
    R = _device_to_world(heading, pitch, roll)  # (n, 3, 3)
    a_world = np.column_stack([a_fwd * np.sin(heading), a_fwd * np.cos(heading), a_vert + G])
    acc = np.einsum("nji,nj->ni", R, a_world) + s.acc_noise_mps2 * rng.standard_normal((n, 3))
    # Body rates from the attitude's time derivative (exact for the simulated motion).
    omega_world = _world_rates(R, t)
    gyro = np.einsum("nji,nj->ni", R, omega_world) + np.asarray(s.gyro_bias_radps) + s.gyro_noise_radps * rng.standard_normal((n, 3))
    dec, inc = np.deg2rad(s.declination_deg), np.deg2rad(s.inclination_deg)
    b_world = s.field_uT * np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), np.sin(inc)])
    mag = np.einsum("nji,j->ni", R, b_world) + np.asarray(s.hard_iron_uT) + s.mag_noise_uT * rng.standard_normal((n, 3))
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


def _device_to_world(heading, pitch, roll):
    """Rotation matrices device->ENU: yaw by -heading about up, then pitch about x, roll about y."""
    ch, sh = np.cos(heading), np.sin(heading)
    n = heading.shape[0]
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1] = ch, sh
    Rz[:, 1, 0], Rz[:, 1, 1] = -sh, ch
    Rz[:, 2, 2] = 1
    cp, sp = np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    cr, sr = np.cos(roll), np.sin(roll)
    Ry = np.zeros((n, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2] = cr, sr
    Ry[:, 1, 1] = 1
    Ry[:, 2, 0], Ry[:, 2, 2] = -sr, cr
    return Rz @ Rx @ Ry


def _world_rates(R, t):
    """World-frame angular velocity from dR/dt R^T (central differences)."""
    dR = np.gradient(R, t, axis=0)
    W = dR @ np.transpose(R, (0, 2, 1))
    return np.column_stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])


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


def write_simulation(walk: SimulatedWalk, out_dir, *, name: str = "walk.csv") -> Path:
    """Write the walk as a generic CSV (see :mod:`pdrkit.io.generic_csv`) with a truth sidecar.

    Returns the recording's path; its truth is ``<path>.truth.json`` (schema ``pdr-truth/1``).
    """
    import pandas as pd
    import pymap3d

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    s = walk.settings
    imu = pd.DataFrame({
        "t_s": walk.t_s,
        "acc_x_mps2": walk.acc_mps2[:, 0], "acc_y_mps2": walk.acc_mps2[:, 1], "acc_z_mps2": walk.acc_mps2[:, 2],
        "gyro_x_radps": walk.gyro_radps[:, 0], "gyro_y_radps": walk.gyro_radps[:, 1], "gyro_z_radps": walk.gyro_radps[:, 2],
        "mag_x_uT": walk.mag_uT[:, 0], "mag_y_uT": walk.mag_uT[:, 1], "mag_z_uT": walk.mag_uT[:, 2],
        "azimuth_rad": walk.orientation_rad[:, 0], "pitch_rad": walk.orientation_rad[:, 1], "roll_rad": walk.orientation_rad[:, 2],
    })
    g = walk.gps
    fixes = pd.DataFrame({"t_s": g["t_s"], "lat_deg": g["lat_deg"], "lon_deg": g["lon_deg"], "alt_m": g["alt_m"],
                          "speed_mps": g["speed_mps"], "course_deg": g["course_deg"], "accuracy_m": g["accuracy_m"]})
    table = pd.concat([imu, fixes], ignore_index=True).sort_values("t_s", kind="stable")
    table.to_csv(path, index=False, float_format="%.6f")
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
