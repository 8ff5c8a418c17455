"""How a gap in the gyroscope is stepped over: pdrkit's rule against the alternatives, on real walks.

``python benchmarks/gyro_gaps.py [CORPUS_DIR]`` (default ``../shared/data``).  For each walk, the
gyroscope is cut for 0.5, 1, 1.5 and 3 s at points 1.7 s apart; the yaw rate about the vertical (the
accelerometer's 1 s mean as up) is integrated across each gap by every rule, and the heading change
from 0.5 s before the gap to 3 s after it is compared with the gap-free walk's.  Printed: the mean
absolute error, its 90th percentile, and the means over gaps on straight stretches and over gaps
holding a turn of more than 15 degrees.  The gap-free walk is the reference, so no truth is needed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import pdrkit
from pdrkit._dsp import cumulative_trapezoid
from pdrkit.heading.gyro import GAP_RATE_WINDOW_S, _across_gaps, gyro_gaps

WALKS = ["hcu-hamburg/EightExperiment", "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial04_repetition01.txt",
         "ms-indoor-2020/site1-F1/5dd9e7aac5b77e0006b1732b.txt", "tyrex/android/Thibaud_Nexus5_NoDist_Texting",
         "seed/fieldwalk3.mat", "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial21_repetition03.txt",
         "sensorlogger/inhand-30-steps-Zyf"]
LENGTHS_S = (0.5, 1.0, 1.5, 3.0)


def _side_rates(h, t, k, window_s):
    """Mean rates over ``window_s`` before gap ``k`` (between samples k and k+1) and after it."""
    lo = np.searchsorted(t, t[k] - window_s)
    hi = np.searchsorted(t, t[k + 1] + window_s, side="right") - 1
    before = (h[k] - h[lo]) / (t[k] - t[lo]) if k > lo else 0.0
    after = (h[hi] - h[k + 1]) / (t[hi] - t[k + 1]) if hi > k + 1 else 0.0
    return before, after


def _alternative(name, t, rate):
    h = cumulative_trapezoid(rate, t)
    if name == "trapezoid (edge samples)":
        return h
    change = np.zeros(h.size)
    for k in np.flatnonzero(gyro_gaps(t, max_step_s=np.inf)):
        before, after = _side_rates(h, t, k, GAP_RATE_WINDOW_S)
        r = 0.5 * (before + after) if name == "mean of the two sides" else 0.0
        change[k + 1] = r * (t[k + 1] - t[k]) - (h[k + 1] - h[k])
    return h + np.cumsum(change)


RULES = {
    "pdrkit (smaller side rate)": lambda t, rate: _across_gaps(cumulative_trapezoid(rate, t), t),
    "trapezoid (edge samples)": lambda t, rate: _alternative("trapezoid (edge samples)", t, rate),
    "mean of the two sides": lambda t, rate: _alternative("mean of the two sides", t, rate),
    "no turn": lambda t, rate: _alternative("no turn", t, rate),
}


def main(corpus: Path) -> None:
    errors = {name: ([], []) for name in RULES}  # (straight, turning)
    for rel in WALKS:
        rec = pdrkit.read(corpus / rel)
        g, a = rec.gyroscope, rec.accelerometer
        k = max(1, int(round(a.rate_hz)))
        mean = np.column_stack([np.convolve(a.values[:, j], np.ones(k) / k, mode="same") for j in range(3)])
        up = np.column_stack([np.interp(g.t_s, a.t_s, mean[:, j]) for j in range(3)])
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        rate = -np.einsum("ij,ij->i", g.values, up)
        base = cumulative_trapezoid(rate, g.t_s)
        for length in LENGTHS_S:
            for s in np.arange(g.t_s[0] + 5.0, g.t_s[-1] - 8.0, 1.7):
                keep = (g.t_s < s) | (g.t_s > s + length)
                t2, r2 = g.t_s[keep], rate[keep]
                truth = np.degrees(np.interp(s + length + 3, g.t_s, base) - np.interp(s - 0.5, g.t_s, base))
                in_gap = np.degrees(np.interp(s + length, g.t_s, base) - np.interp(s, g.t_s, base))
                for name, rule in RULES.items():
                    h = rule(t2, r2)
                    est = np.degrees(np.interp(s + length + 3, t2, h) - np.interp(s - 0.5, t2, h))
                    errors[name][int(abs(in_gap) > 15.0)].append(abs(est - truth))
        print(f"{rel}: done", flush=True)
    n_straight, n_turn = (len(x) for x in errors["no turn"])
    print(f"\n{n_straight + n_turn} gaps ({n_turn} holding a turn over 15 deg), mean absolute error of the heading change, deg:")
    for name, (straight, turning) in errors.items():
        both = straight + turning
        print(f"  {name:28s} all {np.mean(both):5.1f} (p90 {np.percentile(both, 90):5.1f})  "
              f"straight {np.mean(straight):5.1f}  turning {np.mean(turning):5.1f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
