"""Pedometer robustness: properties over a sweep of simulated walks with exact step truth.

Each case simulates a walk (:func:`pdrkit.simulate.simulate_walk`), optionally degrades its
timestamps the way real loggers do (jitter, irregular sampling, dropped samples, a still phone
appended), runs :func:`pdrkit.steps.detect_steps` and compares with the true step times.

Tolerances.  Every case keeps the simulator's default 3 s pause half-way, where the gait stops and
restarts abruptly at whatever phase it has reached (no real walker does); the band-pass filter rings
at that edge and the pedometer can take the ringing for the gentle last step of the bout, one period
after the true last step (+1).  Without the pause, 196 of the 200 count cases below are exact and the
other four (the gentlest and noisiest walks) are off by one.  Hence the count must be within
``max(1, 1 %)`` of the truth.  Where the pause is longer, one step's true time can also fall
inside it; those cases allow ``max(2, 2 %)``, the failure line of the sweep.  Timing: the
detector reports each step at a sample of its grid (the recording's rate, at most 100 Hz), so a
matched step is off by the grid's rounding (uniform, RMS ``1 / (sqrt(12) rate)``) plus the filter's
own shift of the peak, which the sweep measured at under 8 ms RMS at 100 Hz; 15 ms of allowance
above the rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from pdrkit.simulate import simulate_walk
from pdrkit.steps import detect_steps


def _perturb(t, a, kind, rate, rng):
    """Timestamps as real loggers deliver them."""
    if kind == "jitter":  # each stamp off by up to 30 % of a period (batched delivery), kept sorted
        tt = t + rng.uniform(-0.3, 0.3, t.size) / rate
        order = np.argsort(tt)
        return tt[order], a[order]
    if kind == "irregular":  # sampled at irregular times, periods 0.5-1.5 of nominal
        tt = np.cumsum(rng.uniform(0.5, 1.5, int(t.size * 1.2)) / rate)
        tt = tt[tt < t[-1]]
        return tt, np.column_stack([np.interp(tt, t, a[:, i]) for i in range(3)])
    if kind == "drop5":  # 5 % of the samples lost at random
        keep = rng.random(t.size) >= 0.05
        return t[keep], a[keep]
    if kind == "drop5jit":
        t, a = _perturb(t, a, "jitter", rate, rng)
        return _perturb(t, a, "drop5", rate, rng)
    if kind.startswith("still_end"):  # the phone left still for a while before the recording stops
        n = int(float(kind.split(":")[1]) * rate)
        g = np.median(a[: int(2 * rate)], axis=0)  # attitude from the still start
        tt = t[-1] + (1 + np.arange(n)) / rate
        return np.r_[t, tt], np.r_[a, g + 0.08 * rng.standard_normal((n, 3))]
    assert kind == "none"
    return t, a


def _run(cfg, seed, kind="none"):
    w = simulate_walk(seed=seed, **cfg)
    rate = cfg.get("rate_hz", 100.0)
    t, a = _perturb(w.t_s, w.acc_mps2, kind, rate, np.random.default_rng(1000 + seed))
    return w, detect_steps(t, a), min(rate, 100.0)


def _matched_offsets(truth, est, period):
    """Offset (s) of the nearest detected step of each true step that has one within 0.4 periods."""
    if est.size == 0:
        return np.array([])
    j = np.clip(np.searchsorted(est, truth), 1, max(est.size - 1, 1))
    lo = est[np.maximum(j - 1, 0)]
    hi = est[np.minimum(j, est.size - 1)]
    d = np.where(np.abs(lo - truth) <= np.abs(hi - truth), lo - truth, hi - truth)
    return d[np.abs(d) < 0.4 * period]


def _tol(n, pause):
    return max(2, 0.02 * n) if pause else max(1, 0.01 * n)


# (case, settings overrides, timestamp degradation); every case runs seeds 0-9, as the sweep did.
CASES = [
    ("10 Hz", dict(rate_hz=10.0), "none"),
    ("13 Hz", dict(rate_hz=13.0), "none"),
    ("25 Hz", dict(rate_hz=25.0), "none"),
    ("200 Hz", dict(rate_hz=200.0), "none"),
    ("slow 1.2 Hz short steps", dict(cadence_hz=1.2, step_length_m=0.5), "none"),
    ("run 2.8 Hz", dict(cadence_hz=2.8, step_length_m=1.1), "none"),
    ("run 2.8 Hz at 10 Hz", dict(cadence_hz=2.8, step_length_m=1.0, rate_hz=10.0), "none"),
    ("gentle L=0.45", dict(step_length_m=0.45), "none"),
    ("pitch 0", dict(pitch_deg=0.0), "none"),
    ("pitch 80", dict(pitch_deg=80.0, step_length_m=0.5), "none"),
    ("noise x4", dict(acc_noise_mps2=0.32), "none"),
    ("noise x4 gentle", dict(acc_noise_mps2=0.32, step_length_m=0.5), "none"),
    ("300 s", dict(duration_s=300.0, rate_hz=50.0), "none"),
    ("jitter 20 Hz", dict(rate_hz=20.0), "jitter"),
    ("irregular 10 Hz", dict(rate_hz=10.0), "irregular"),
    ("irregular 100 Hz", dict(), "irregular"),
    ("drop 5 % 50 Hz", dict(rate_hz=50.0), "drop5"),
    ("drop 5 % + jitter 13 Hz run", dict(rate_hz=13.0, cadence_hz=2.5, step_length_m=0.9), "drop5jit"),
    ("still 60 s at start", dict(still_s=60.0, duration_s=120.0), "none"),
    ("still 60 s at end", dict(), "still_end:60"),
]


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("name,cfg,kind", CASES, ids=[c[0] for c in CASES])
def test_count_and_timing(name, cfg, kind, seed):
    cfg = {"pause_s": 0.0, **cfg}
    w, det, grid_rate = _run(cfg, seed, kind)
    n = w.step_t_s.size
    assert abs(det.count - n) <= _tol(n, pause=False), (det.count, n)
    d = _matched_offsets(w.step_t_s, det.t_s, 1.0 / w.settings.cadence_hz)
    assert d.size >= n - _tol(n, pause=False)  # steps found where they are, not merely as many
    assert np.sqrt(np.mean(d ** 2)) <= 1.0 / (np.sqrt(12) * grid_rate) + 0.015
    assert abs(np.median(d)) <= 0.5 / grid_rate + 0.01  # no systematic lag


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("pause_s", [3.0, 10.0, 30.0])
def test_pauses(pause_s, seed):
    w, det, _ = _run(dict(duration_s=90.0, pause_s=pause_s), seed)
    n = w.step_t_s.size
    assert abs(det.count - n) <= _tol(n, pause=True), (det.count, n)


@pytest.mark.parametrize("seed", range(10))
def test_few_steps_after_a_pause_count(seed):
    # 15 s: 4 s still, 5.5 s walking, a 3 s pause, then 4 steps: fewer than the 5 a bout needs
    # alone, counted because they go on from the walk before.
    w, det, _ = _run(dict(duration_s=15.0), seed)
    n = w.step_t_s.size
    after = int(np.sum(w.step_t_s > 9.5))
    assert after == 4
    assert abs(det.count - n) <= 1, (det.count, n)


@pytest.mark.parametrize("seed", range(3))
def test_few_steps_long_after_a_walk_do_not_count(seed):
    # The same few steps 20 s after the walk (beyond short_bout_max_pause_s) are not told from
    # handling the phone: only the walk before the pause counts (its own edge step may be lost).
    w, det, _ = _run(dict(duration_s=49.0, pause_s=20.0), seed)  # pause 26.5-46.5 s
    before = int(np.sum(w.step_t_s < 26.5))
    after = int(np.sum(w.step_t_s > 46.5))
    assert 3 <= after < 5
    assert before - 1 <= det.count <= before


@pytest.mark.parametrize("cfg", [dict(), dict(rate_hz=10.0), dict(cadence_hz=2.8, step_length_m=1.1),
                                 dict(rate_hz=13.0, duration_s=120.0)])
@pytest.mark.parametrize("seed", range(10))
def test_walks_without_pause_are_counted_exactly(cfg, seed):
    # No pause: nothing stops the gait abruptly, and the simulator's last step is a full cycle, so
    # the count is exact (a tolerance here would hide a lost first or last step).
    w, det, _ = _run(dict(cfg, pause_s=0.0), seed)
    assert det.count == w.step_t_s.size
