"""The gyroscope heading of an upright, swinging phone (trouser pocket, hanging hand).

A synthetic pocket walk with exact truth: the walker's heading, the thigh's swing about the lateral
axis with a small twist about the thigh, the pocket's acceleration on a 0.45 m pendulum below the
hip, and a gyroscope that integrates back exactly to the attitude.  The rate about the low-passed
vertical (the default for a phone held in front) misses much of each turn there; the swing axis'
azimuth from the 3-D attitude (``HeadingSettings.upright_swing_heading``) reads it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import corpus_path, truth
from pdrkit import read
from pdrkit.attitude import axis_azimuth, tilt_from_gyro_and_gravity
from pdrkit.errors import PdrkitError
from pdrkit.evaluation import evaluate_recording
from pdrkit.heading import HeadingSettings, estimate_heading
from pdrkit.heading.gyro import swing_axis, upright_stretches
from pdrkit.recording import build_recording

G = 9.80665


def _rot(axis, angle):
    """Rotation matrices (n, 3, 3) about a fixed unit axis by angles (n,)."""
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angle, float)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def _log(R):
    """Rotation vectors of rotation matrices (n, 3, 3)."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)
    th = np.arccos(c)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.where(th > 1e-9, th / (2 * np.sin(np.maximum(th, 1e-12))), 0.5)
    return v * s[:, None]


def pocket_walk(rate_hz=100.0, *, swing_deg=30.0, twist_deg=8.0, turns_deg=(-90.0, -90.0, -90.0), leg_s=25.0,
                still_s=5.0, cadence_hz=1.8, seed=0):
    """``(recording, t, heading_true_rad, turn_times_s, up_device)`` of a walk with the phone in a trouser pocket.

    The phone's y axis points down the thigh, its z axis out of the leg (the walker's left), x
    forward; the thigh swings about the lateral axis by ``swing_deg`` at the stride frequency (half
    the cadence) and twists about itself by ``twist_deg`` a quarter cycle later (so the rotation is
    not planar).  The walker stands still for ``still_s`` (the gyroscope bias is seen there), then
    walks legs of ``leg_s`` joined by 2 s turns.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n_turn = len(turns_deg)
    duration = still_s + leg_s * (n_turn + 1) + 2.0 * n_turn
    t = np.arange(int(round(duration * rate_hz)) + 1) * dt
    walking = t >= still_s
    # heading: clockwise from north, raised-cosine turns of 2 s in the middle of the walk's joints
    psi = np.zeros_like(t)
    turn_t = []
    for i, turn in enumerate(turns_deg):
        t0 = still_s + leg_s * (i + 1) + 2.0 * i
        turn_t.append(t0 + 1.0)
        x = np.clip((t - t0) / 2.0, 0, 1)
        psi += math.radians(turn) * (0.5 - 0.5 * np.cos(np.pi * x))
    fs = cadence_hz / 2.0
    ramp = np.clip((t - still_s) / 1.0, 0, 1) * walking
    phase = 2 * np.pi * fs * np.clip(t - still_s, 0, None)
    theta = math.radians(swing_deg) * ramp * np.sin(phase)
    twist = math.radians(twist_deg) * ramp * np.sin(phase + np.pi / 2)
    # device -> body (forward, left, up): x forward, y down, z left
    M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    # world (east, north, up) <- body (forward, left, up) at the clockwise heading psi
    c, sn = np.cos(psi), np.sin(psi)
    Rwb = np.zeros((t.size, 3, 3))
    Rwb[:, :, 0] = np.column_stack([sn, c, 0 * c])
    Rwb[:, :, 1] = np.column_stack([-c, sn, 0 * c])
    Rwb[:, 2, 2] = 1.0
    Rleg = Rwb @ _rot([0, 1, 0], theta)  # the thigh swings about the walker's left axis
    R = Rleg @ M @ _rot([0, 1, 0], twist)  # and twists about itself (the device y axis)
    # gyroscope: the rotation from each sample to the next, exactly, at the sample it ends on
    w = np.zeros((t.size, 3))
    w[1:] = _log(np.transpose(R[:-1], (0, 2, 1)) @ R[1:]) / dt
    # the pocket's position: hip moving forward at 1.3 m/s with a 3 cm bounce, the pocket 0.45 m below
    speed = 1.3 * ramp
    fwd = Rwb[:, :, 0]
    hip = np.cumsum(fwd * (speed * dt)[:, None], axis=0)
    hip[:, 2] += 0.03 * ramp * np.cos(2 * phase)
    leg = Rleg @ np.array([0.0, 0.0, -0.45])
    pos = hip + leg
    acc_w = np.gradient(np.gradient(pos, dt, axis=0), dt, axis=0)
    f_world = acc_w + np.array([0.0, 0.0, G])
    acc = np.einsum("nji,nj->ni", R, f_world)
    acc += 0.02 * rng.standard_normal(acc.shape)
    w += 0.002 * rng.standard_normal(w.shape) + np.array([0.004, -0.003, 0.002])  # noise and a constant bias
    rec = build_recording({"accelerometer": (t, acc), "gyroscope": (t, w)}, format="synthetic", source="pocket")
    assert np.array_equal(rec.gyroscope.t_s, t)
    return rec, t, psi, np.array(turn_t), R[:, 2, :]


def _turns(t, heading, turn_t, half=6.0):
    """Heading change across each turn: mean over 4 s after minus 4 s before, deg (6 s off the middle)."""
    out = []
    for tc in turn_t:
        before = (t > tc - half - 4) & (t < tc - half)
        after = (t > tc + half) & (t < tc + half + 4)
        out.append(math.degrees(np.mean(heading[after]) - np.mean(heading[before])))
    return np.array(out)


@pytest.fixture(scope="module")
def walk():
    return pocket_walk()


def _gyro_heading(rec, **kw):
    h = estimate_heading(rec, settings=replace(HeadingSettings(), **kw))
    return h.t_s, np.unwrap(h.gyroscope_rad), h


def test_swing_axis_heading_reads_the_turns_of_a_pocket_walk(walk):
    rec, t, psi, turn_t, _ = walk
    true = _turns(t, psi, turn_t)
    assert np.allclose(true, -90.0, atol=0.01)
    tg, g, h = _gyro_heading(rec)
    new = _turns(tg, g, turn_t)
    # 2 deg: the bias left after the 5 s still estimate (noise 0.002 rad/s) over the 14 s between the
    # windows, and the 2 s tilt filter's lag through each turn
    assert np.all(np.abs(new - true) < 2.0), new
    assert any("phone upright for" in n for n in h.notes)
    # the rate about the low-passed vertical misses a large part of each turn on the same signals
    tg0, g0, h0 = _gyro_heading(rec, upright_swing_heading=False)
    old = _turns(tg0, g0, turn_t)
    assert np.all(np.abs(old - true) > 5.0), old  # 8-10 deg short here
    assert not any("phone upright for" in n for n in h0.notes)


def test_swing_axis_heading_holds_along_the_legs(walk):
    """Along each straight leg the heading, averaged over a stride, stays within 1.5 deg: the swing
    axis' azimuth adds no drift of its own (the rate about the vertical holds these legs too, 0.1 deg:
    this guards the new heading, not against the old one's error, which is at the turns); sample by
    sample it follows the thigh's 8 deg twist, which is the phone's."""
    rec, t, psi, turn_t, _ = walk
    tg, g, _ = _gyro_heading(rec)
    stride = int(round(2 / 1.8 / np.median(np.diff(tg))))
    err = np.degrees(g - np.interp(tg, t, psi))
    avg = np.convolve(err, np.ones(stride) / stride, mode="same")
    edges = np.r_[6.0, turn_t, t[-1]]
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (tg > a + 3) & (tg < b - 3)
        assert np.ptp(avg[sel]) < 1.5, (a, b, np.ptp(avg[sel]))
        assert 6.0 < np.ptp(err[sel]) < 20.0


@pytest.mark.parametrize("rate_hz", [50.0, 200.0])
def test_other_rates(rate_hz):
    rec, t, psi, turn_t, _ = pocket_walk(rate_hz, seed=2)
    tg, g, _ = _gyro_heading(rec)
    err = _turns(tg, g, turn_t) - _turns(t, psi, turn_t)
    assert np.all(np.abs(err) < 2.0), err


def test_a_phone_held_in_front_is_unchanged_bit_for_bit():
    """No upright stretch: the default heading is the rate about the vertical, the same numbers."""
    from pdrkit.simulate import simulate_walk

    w = simulate_walk(duration_s=40.0, seed=4)
    rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s, w.gyro_radps),
                           "magnetometer": (w.t_s, w.mag_uT)}, format="synthetic")
    a = estimate_heading(rec)
    b = estimate_heading(rec, settings=replace(HeadingSettings(), upright_swing_heading=False))
    assert np.array_equal(a.fused_rad, b.fused_rad)
    assert np.array_equal(a.gyroscope_rad, b.gyroscope_rad)


def test_short_upright_moments_are_left_alone():
    t = np.arange(0, 30, 0.01)
    up = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    up[(t > 10) & (t < 14)] = [0.0, 1.0, 0.0]  # 4 s upright
    up[(t > 20) & (t < 26.5)] = [0.0, -1.0, 0.0]  # 6.5 s upside down
    spans = upright_stretches(t, up, math.radians(70.0))
    assert [(round(t[s], 2), round(t[e - 1], 2)) for s, e in spans] == [(20.01, 26.49)]


def test_swing_axis_is_the_dominant_rotation_in_the_xz_plane():
    rng = np.random.default_rng(1)
    ax = np.array([math.cos(0.6), 0.0, math.sin(0.6)])
    w = np.outer(np.sin(np.linspace(0, 40, 2000)), ax) * 2.0 + 0.05 * rng.standard_normal((2000, 3))
    got = swing_axis(w)
    assert abs(abs(got @ ax) - 1.0) < 1e-3
    assert np.array_equal(swing_axis(np.zeros((10, 3))), [1.0, 0.0, 0.0])


def test_axis_azimuth_is_the_attitude_azimuth_without_tilt_correction():
    """With an exact up (no correction), the azimuth equals that of the axis under the integrated
    rotation, here a steady turn about the vertical with the phone tilted: 30 deg/s for 10 s."""
    t = np.arange(0, 10, 0.01)
    tilt = _rot([1, 0, 0], np.full(t.size, 0.4))[0]
    R = _rot([0, 0, 1], -math.radians(30) * t) @ tilt  # world <- device, turning clockwise
    w = np.zeros((t.size, 3))
    w[1:] = _log(np.transpose(R[:-1], (0, 2, 1)) @ R[1:]) / 0.01
    up = R[:, 2, :]  # world up in device axes
    az = axis_azimuth(t, w, up, np.array([1.0, 0.0, 0.0]))
    assert abs(math.degrees(az[-1] - az[0]) - 30 * t[-1]) < 1e-6
    with pytest.raises(PdrkitError, match="axis"):
        axis_azimuth(t, w, up, np.array([1.0, 0.0]))


def test_the_stretch_tilt_follows_the_swing(walk):
    """The stretch's up comes from the gyroscope and gravity, not the low-passed accelerometer: it
    follows the thigh's swing (truth: the world up in device axes), where the low-passed direction
    is off by the swing itself."""
    from pdrkit.heading.compass import gravity_directions

    rec, t, psi, turn_t, up = walk
    g, a = rec.gyroscope, rec.accelerometer
    w = g.values - np.array([0.004, -0.003, 0.002])
    u = tilt_from_gyro_and_gravity(t, w, a.values)
    lp = gravity_directions(a.t_s, a.values, [t], 0.5)[0]
    walking = t > 8.0

    def p95(x):
        err = np.degrees(np.arccos(np.clip(np.sum(x * up, axis=1), -1, 1)))
        return np.percentile(err[walking], 95)

    assert p95(u) < 5.0  # 3.8 deg: the 2 s correction's pull by the pocket's own acceleration
    assert p95(lp) > 20.0  # 31 deg


RECTANGLE = "ipin2019-xml/weixijia-1.xml"


def test_the_pocket_rectangle():
    """The ipin2019 rectangle: a phone upright in a pocket 85 % of the walk, four 90 deg corners.

    Measured: the corners, from the gyroscope heading's leg means (4 s inside each waypoint), are
    -97 to -99 deg with the swing axis (of which about 7 deg is the 0.15 deg/s bias left over the
    45 s between leg middles) against -63 to -67 deg with the rate about the vertical; the default
    track's landmark p75 is 1.6 m aligned and 3.4 m as is, against 26.8 and 50.1 m.  The bounds:
    within 12 deg of -90 (the bias), and aligned under 4 m (the gyroscope-only track's 4.8 m with
    the compass of the first 40 s).
    """
    path = corpus_path(RECTANGLE)
    rec = read(path)
    wp = [w["t_s"] for w in truth(RECTANGLE)["waypoints"]]
    h = estimate_heading(rec, settings=replace(HeadingSettings(), smoother=None))
    g = np.degrees(np.unwrap(h.gyroscope_rad))
    legs = [np.mean(g[(h.t_s > a + 4) & (h.t_s < b - 4)]) for a, b in zip(wp[:-1], wp[1:])]
    corners = np.diff(legs)
    assert np.all(np.abs(corners + 90.0) < 12.0), corners
    old = estimate_heading(rec, settings=replace(HeadingSettings(), smoother=None, upright_swing_heading=False))
    g0 = np.degrees(np.unwrap(old.gyroscope_rad))
    legs0 = [np.mean(g0[(old.t_s > a + 4) & (old.t_s < b - 4)]) for a, b in zip(wp[:-1], wp[1:])]
    assert np.all(np.abs(np.diff(legs0) + 90.0) > 20.0)
    row = evaluate_recording(path).row
    assert row["aligned_p75_m"] < 4.0
    assert row["aligned_p75_gyroscope_m"] < 6.0


@pytest.mark.parametrize("gap_s", [0.2, 1.0])
def test_a_gyroscope_gap_inside_a_stretch_costs_no_more_than_before(walk, gap_s):
    """The step across a gap is the rate about the vertical's, as without the swing axis: one rate
    sample times the gap is a swing the phone did not make in one piece (before the split, a 1 s gap
    put 118 deg median error across it, against 35 deg for the rate about the vertical)."""
    rec, t, psi, turn_t, _ = walk
    g, a = rec.gyroscope, rec.accelerometer
    for c in (40.3, 44.7):  # inside the second leg (32-57 s)
        keep = (g.t_s < c) | (g.t_s > c + gap_s)
        r = build_recording({"accelerometer": (a.t_s, a.values), "gyroscope": (g.t_s[keep], g.values[keep])})
        errs = {}
        for on in (True, False):
            h = estimate_heading(r, settings=replace(HeadingSettings(), smoother=None, upright_swing_heading=on))
            gg = np.degrees(np.unwrap(h.gyroscope_rad))
            errs[on] = np.mean(gg[(h.t_s > c + 4) & (h.t_s < c + 8)]) - np.mean(gg[(h.t_s > c - 7) & (h.t_s < c - 3)])
            if on:
                assert any("1 gyroscope gap(s) stepped over" in n for n in h.notes)
        # 1 deg: the tilt restarts after the gap from the accelerometer mid-swing (on and off agree
        # within 0.1 deg in the median over 12 gap positions)
        assert abs(errs[True]) <= abs(errs[False]) + 1.0, errs


def test_long_inputs_are_scanned_in_blocks_with_the_same_result(monkeypatch):
    """Tilt and reference are scanned a block at a time (memory independent of length): the same
    numbers as one scan, to rounding."""
    import pdrkit.attitude as att

    rec, t, psi, turn_t, _ = pocket_walk(50.0, leg_s=10.0, turns_deg=(-90.0,))
    g, a = rec.gyroscope, rec.accelerometer
    w = g.values - np.array([0.004, -0.003, 0.002])
    u1 = tilt_from_gyro_and_gravity(g.t_s, w, a.values)
    az1 = axis_azimuth(g.t_s, w, u1, np.array([0.0, 0.0, 1.0]))
    monkeypatch.setattr(att, "SCAN_BLOCK", 97)
    u2 = tilt_from_gyro_and_gravity(g.t_s, w, a.values)
    az2 = axis_azimuth(g.t_s, w, u2, np.array([0.0, 0.0, 1.0]))
    assert g.t_s.size > 10 * 97
    assert np.max(np.abs(u1 - u2)) < 1e-9
    assert np.max(np.abs(az1 - az2)) < 1e-9


def _refit_jumps(rec):
    """Replayed in 1 s batches: how far each refit moves the newest sample's live heading, deg."""
    import pdrkit.live.stream as st
    from pdrkit.live.replay import push_messages

    p = st.StreamingPipeline()
    prev = fit = None
    jumps = []
    for m in push_messages(rec, batch_s=1.0, end=False):
        p.add_payload(m["payload"])
        if prev is not None and fit is not None and p._fit is not fit:
            d = float(p.heading_at(np.array([prev[0]]))[0]) - prev[1]
            jumps.append((prev[0], math.degrees((d + math.pi) % (2 * math.pi) - math.pi)))
        fit = p._fit
        prev = (p.newest_s, float(p.heading_at(np.array([p.newest_s]))[0]))
    return jumps


def test_live_prediction_while_upright_agrees_with_the_refits(monkeypatch):
    """``pdrkit live`` between refits: the streaming prediction follows the swing axis too, so a refit
    does not have to turn the newest heading by the part of each corner the rate about the vertical
    misses.  Measured on the rectangle after the phone is pocketed (refits at 61-197 s): 11.7, 5.5,
    5.1, 0.7, 16.4 deg; with the refits' swing axis but the old prediction 4.4, 3.7, 20.3, 23.2, 50.2.
    Bounds: each under 25 deg and their sum under 60 (the old prediction: 50 and 102)."""
    import pdrkit.live.stream as st

    rec = read(corpus_path(RECTANGLE))
    jumps = [abs(j) for t, j in _refit_jumps(rec) if t > 50]
    assert len(jumps) >= 4
    assert max(jumps) < 25.0 and sum(jumps) < 60.0, jumps
    monkeypatch.setattr(st.StreamingPipeline, "_upright_rates", lambda self, t, w, rates: rates)
    old = [abs(j) for t, j in _refit_jumps(rec) if t > 50]
    assert max(old) > 40.0, old


def test_a_gyroscope_that_slows_down_is_not_all_gaps():
    """200 Hz for the first 60 s, then 20 Hz (a screen turned off in a pocket): gaps are judged
    against the intervals around them, so the 20 Hz part still follows the swing axis (turn errors
    1.2, -0.9, 1.0 deg measured; judged against the recording's median interval, every 20 Hz
    interval was a gap and the third turn was 10.3 deg off, as with the rate about the vertical)."""
    rec, t, psi, turn_t, _ = pocket_walk(200.0)
    g, a = rec.gyroscope, rec.accelerometer
    keep = (g.t_s < 60.0) | (np.arange(g.t_s.size) % 10 == 0)
    r = build_recording({"accelerometer": (a.t_s, a.values), "gyroscope": (g.t_s[keep], g.values[keep])})
    h = estimate_heading(r, settings=replace(HeadingSettings(), smoother=None))
    err = _turns(h.t_s, np.unwrap(h.gyroscope_rad), turn_t) - _turns(t, psi, turn_t)
    assert np.all(np.abs(err) < 2.0), err
    assert not any("gap(s) stepped over" in n for n in h.notes)


def test_gyro_gaps_are_judged_locally():
    from pdrkit.heading.gyro import gyro_gaps

    t = np.r_[np.arange(0, 1, 0.01), 1.29 + np.arange(0, 1, 0.05), 3.0, 3.05, 3.1]
    gaps = gyro_gaps(t)
    dt = np.diff(t)
    # the 0.3 s jump from 100 Hz (10 times the 0.03 s mean around it) and the 0.76 s one (over
    # UPRIGHT_MAX_STEP_S) are gaps; the change of rate itself is not
    assert np.flatnonzero(gaps).tolist() == [int(np.argmax(np.isclose(dt, 0.30))), int(np.argmax(dt))]
    # samples delivered in bursts (1 ms and 39 ms apart, as batched Android sensors do) are not gaps
    burst = np.cumsum(np.tile([0.001, 0.039], 200))
    assert not gyro_gaps(burst).any()
    assert gyro_gaps(np.array([0.0])).size == 0


def test_the_live_carry_is_the_offline_recursion_fed_in_batches(walk):
    """``carry_tilt_and_reference`` in batches of 37 samples gives the offline tilt and reference
    (and so the azimuth), to rounding."""
    from pdrkit.attitude import carry_tilt_and_reference

    rec, t, psi, turn_t, _ = walk
    g, a = rec.gyroscope, rec.accelerometer
    w = g.values
    acc_dir = a.values / np.linalg.norm(a.values, axis=1, keepdims=True)
    e = np.array([0.6, 0.0, 0.8])
    u_off = tilt_from_gyro_and_gravity(t, w, a.values)
    az_off = axis_azimuth(t, w, u_off, e)
    tilt = [acc_dir[0]]
    n0 = e - (e @ acc_dir[0]) * acc_dir[0]
    ref = [n0 / np.linalg.norm(n0)]
    dt = np.diff(t)
    for i in range(1, t.size, 37):
        j = min(i + 37, t.size)
        tt, nn = carry_tilt_and_reference(dt[i - 1:j - 1], w[i:j], acc_dir[i:j], tilt[-1], ref[-1])
        tilt.extend(tt)
        ref.extend(nn)
    u = np.array(tilt) / np.linalg.norm(np.array(tilt), axis=1, keepdims=True)
    n = np.array(ref)
    az = np.unwrap(np.arctan2(np.cross(n, u) @ e, n @ e))
    assert np.max(np.abs(u - u_off)) < 1e-9
    assert np.max(np.abs(az - az_off)) < 1e-9
    with pytest.raises(PdrkitError, match="dt_s"):
        carry_tilt_and_reference([-0.01], w[:1], acc_dir[:1], tilt[0], ref[0])
    with pytest.raises(PdrkitError, match="gyro_radps"):
        carry_tilt_and_reference([0.01], w[:2], acc_dir[:1], tilt[0], ref[0])
